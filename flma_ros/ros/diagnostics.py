"""
/diagnostics as the nodes use it: levels, the plant's status name, and what a plant's status says.

The plant announces the end of its run with the status messages of
``PLANT_ENDED`` and its final count of states in ``states_published``; the
controller and the monitor read them to tell an ended run from a fault.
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
    """Return the states a plant that announces its end in ``msg`` published (else previous)."""
    for status in msg.status:
        if status.name == PLANT_STATUS and status.message in PLANT_ENDED:
            for kv in status.values:
                if kv.key == 'states_published' and kv.value.isdigit():
                    previous = int(kv.value)
    return previous


def plant_value(msg: DiagnosticArray, key: str):
    """Return the value (a string) of ``key`` in the plant's newest status in ``msg``, or None."""
    found = None
    for status in msg.status:
        if status.name == PLANT_STATUS:
            found = next((kv.value for kv in status.values if kv.key == key), found)
    return found
