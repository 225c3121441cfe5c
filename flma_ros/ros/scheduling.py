"""
Scheduling like a control system: SCHED_FIFO, CPU affinity, the collector out of the cycle.

ros2_control's controller_manager runs its read-update-write loop on a
SCHED_FIFO thread (priority 50). A Python node's loop is its executor's
thread, and Fast DDS's receive threads feed it: ``apply_scheduling`` gives
every thread of the process the priority and the CPUs asked for. Where the
operating system refuses (not root, no RLIMIT_RTPRIO), the node says so in
one warning line and goes on.
"""

import gc
import os
import time

from flma_ros.params import SchedulingSettings


def _threads():
    try:
        return [int(tid) for tid in os.listdir('/proc/self/task')]
    except OSError:
        return [0]


def apply_scheduling(node, settings: SchedulingSettings) -> dict:
    """Apply the priority and affinity to every thread of the process; return what took."""
    applied = {'realtime_priority': 0, 'cpu_affinity': None}
    if settings.cpu_affinity:
        try:
            for tid in _threads():
                os.sched_setaffinity(tid, settings.cpu_affinity)
            applied['cpu_affinity'] = sorted(os.sched_getaffinity(0))
        except (OSError, AttributeError) as err:
            node.get_logger().warning(f'cpu_affinity {list(settings.cpu_affinity)} refused by the '
                                      f'operating system ({err}); running on any CPU')
    if settings.realtime_priority > 0:
        try:
            param = os.sched_param(settings.realtime_priority)
            for tid in _threads():
                os.sched_setscheduler(tid, os.SCHED_FIFO, param)
            applied['realtime_priority'] = settings.realtime_priority
        except (OSError, AttributeError) as err:
            node.get_logger().warning(f'realtime_priority {settings.realtime_priority} refused by '
                                      f'the operating system ({err}); running with the default '
                                      'scheduler')
    return applied


def lower_priority(node, nice: int) -> None:
    """Raise every thread's nice value by ``nice`` (Linux keeps one per thread)."""
    if nice <= 0:
        return
    try:
        for tid in _threads():
            os.setpriority(os.PRIO_PROCESS, tid, os.getpriority(os.PRIO_PROCESS, tid) + nice)
    except (OSError, AttributeError) as err:
        node.get_logger().warning(f'nice {nice} refused by the operating system ({err})')


class CollectorSchedule:
    """
    Run the garbage collector at moments the loop chooses, never on its own.

    ``flma_ros.ros.runtime.run`` froze what start-up allocated and switched
    automatic collection off (a process-wide choice, made in ``main``); the
    loop calls ``tick()`` where it has slack, right after its output: the
    young generations are collected every ``every`` ticks, everything once
    every ``full_every_s`` seconds, so that cyclic garbage never accumulates.
    """

    def __init__(self, every: int = 100, full_every_s: float = 60.0):
        self.every = int(every)
        self.full_every_s = float(full_every_s)
        self._count = 0
        self._full_at = time.monotonic()

    def tick(self):
        """Count one cycle; collect when it is time."""
        self._count += 1
        if self._count % self.every:
            return
        now = time.monotonic()
        if now - self._full_at >= self.full_every_s:
            self._full_at = now
            gc.collect()
        else:
            gc.collect(1)
