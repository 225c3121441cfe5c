"""
/diagnostics as the nodes use it: levels, the plant's status name, and what a plant's status says.

The plant announces the end of its run with the status messages of
``PLANT_ENDED`` and its final count of states in ``states_published``
(control_node also ``states_dropped``); the controller and the monitor read
them to tell an ended run from a fault, and the monitor to count what it lost.
"""

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

LEVELS = {'OK': DiagnosticStatus.OK, 'WARN': DiagnosticStatus.WARN,
          'ERROR': DiagnosticStatus.ERROR}
#: the plant's /diagnostics status, and the messages with which it announces its end
PLANT_STATUS = 'flma_ros/plant'
PLANT_ENDED = ('finished', 'stopped')


def plant_ended(msg: DiagnosticArray, previous: bool) -> bool:
    """Return whether the plant's newest status in ``msg`` announces the end of its run."""
    for status in msg.status:
        if status.name == PLANT_STATUS:
            previous = status.message in PLANT_ENDED
    return previous


def plant_published(msg: DiagnosticArray, previous=None):
    """
    Return the states of a run whose plant announces its end in ``msg`` (else ``previous``).

    The states the plant published, and those control_node dropped before
    publishing them (``states_dropped``; a plant drops none): the run's states
    are numbered 0 .. that count - 1, and a reader that has fewer lost the rest.
    """
    for status in msg.status:
        if status.name == PLANT_STATUS and status.message in PLANT_ENDED:
            values = {kv.key: kv.value for kv in status.values}
            if values.get('states_published', '').isdigit():
                dropped = values.get('states_dropped', '0')
                previous = int(values['states_published']) + \
                    (int(dropped) if dropped.isdigit() else 0)
    return previous


def plant_value(msg: DiagnosticArray, key: str):
    """Return the value (a string) of ``key`` in the plant's newest status in ``msg``, or None."""
    found = None
    for status in msg.status:
        if status.name == PLANT_STATUS:
            found = next((kv.value for kv in status.values if kv.key == key), found)
    return found
