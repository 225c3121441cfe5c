"""
The one error of ``flma_ros.bag``: a bag that cannot be created, read or analysed.

``BagError`` is a ``ValueError``: the monitor refuses to start on it (it
turns ``ValueError`` and ``OSError`` into a configuration error) and
``analyze`` prints it as one line. The modules raise subclasses where the
kind of problem changes what the caller does (``MetadataError``: read the
storage files without metadata.yaml; ``StorageError``: the storage files
cannot be read at all; ``CdrError``: decode that message the slow way).
"""


class BagError(ValueError):
    """A bag that cannot be created, read or analysed; the message says why."""
