"""
rosbag2 bags, written and read in one place (no rclpy, no rosbag2).

``writer``: the monitor's recorder (``BagRecorder``); ``reader``: a bag as
one run of arrays, and ``ros2 bag info``, for ``analyze``; ``storage``: a
bag folder's storage files, read whichever way rosbag2 wrote them;
``storage_mcap`` and ``storage_sqlite3``: each storage, written and read
(the ``mcap`` package, Python's sqlite3); ``contents``: what the readers
return; ``metadata``: metadata.yaml, written and read, and the package's
custom data; ``cdr``: fast decoding of the loop's messages; ``trajectory``:
a trajectory controller's points as one timeline; ``typestore``:
the one message type store; ``errors``: ``BagError``, the one error.
"""
