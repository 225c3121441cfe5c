"""
The control cycle in a process of its own, and the memory it shares with its parent (no rclpy).

In one Python process, every other thread that runs Python (the one that
publishes, the executor's callbacks) holds the interpreter's lock while the
operating system preempts it, and the cycle waits for the lock: beside a
publishing thread 1.5-6.5 % of the cycles at 1 kHz ran over budget, against
0.005-0.27 % alone (docs/benchmarks.md, "control_node").
So ``CycleProcess`` starts the cycle as a child process
(``python -m flma_ros.loop.runner``: a fresh interpreter that imports the
pure core only), whose one other thread sleeps until its parent sends a
command. The child builds what it runs from the settings it is sent
(``flma_ros.loop.setup.control_setup``), runs the cycle on its main thread
at SCHED_FIFO ``realtime_priority``, writes the records into a ring in the
shared memory (an anonymous ``memfd``) and wakes its parent through a pipe
it never waits on (a full pipe has woken the parent already). Its counters,
histograms, state and the text of what went wrong lie in the same memory.
The parent sends ``go``, new settings (``switch``: built beside the cycle,
picked up at the start of a cycle) and ``stop``; in lockstep it writes the
monitor's progress where the child's ``MonitorGate`` reads it. The child
runs in a session of its own and ignores SIGINT (its parent decides when
to stop), and dies with its parent (PR_SET_PDEATHSIG).
"""

import ctypes
import gc
import mmap
import os
import pickle
import select
import signal
import subprocess
import sys
import threading
import time
from typing import NamedTuple, Optional

from flma_ros.loop.cycle import ControlCycle, CycleCounters, MonitorGate, N_COUNTERS
from flma_ros.loop.hardware import SimulatedHardware
from flma_ros.loop.records import Records
from flma_ros.loop.setup import control_setup
from flma_ros.loop.timing import Histogram
import numpy as np

#: slots of the child's status (int64)
STATE, PRIORITY, PRIORITY_ERRNO, WAITS, ABANDONED, MONITOR_STAMP, MONITOR_SEEN_NS, \
    PROBLEM_LENGTH = range(8)
N_STATUS = 16
#: the child's states
STARTING, READY, RUNNING, ENDED, FAILED = range(5)
PROBLEM_BYTES = 1024
#: the child's switch interval [s]: how long its command thread, building new settings,
#: may hold the interpreter before the cycle gets it (Python's default: 5 ms)
SWITCH_INTERVAL = 0.0001
PR_SET_PDEATHSIG = 1


class CycleMemory:
    """The memory the cycle's process and its parent share: status, counters, histograms, ring."""

    def __init__(self, buffer, capacity: int, n_joints: int):
        words = np.frombuffer(buffer, dtype=np.int64, count=self.header_words())
        self.status = words[:N_STATUS]
        self.counters = words[N_STATUS:N_STATUS + N_COUNTERS]
        start = N_STATUS + N_COUNTERS
        self.cycle_time = words[start:start + Histogram.STORAGE]
        self.lateness = words[start + Histogram.STORAGE:start + 2 * Histogram.STORAGE]
        offset = 8 * self.header_words()
        self._problem = np.frombuffer(buffer, dtype=np.uint8, count=PROBLEM_BYTES, offset=offset)
        self.records = memoryview(buffer)[offset + PROBLEM_BYTES:]
        self.capacity, self.n_joints = capacity, n_joints

    @staticmethod
    def header_words() -> int:
        """Return the int64 words before the problem's text."""
        return N_STATUS + N_COUNTERS + 2 * Histogram.STORAGE

    @classmethod
    def nbytes(cls, capacity: int, n_joints: int) -> int:
        """Return the size of the shared memory [bytes]."""
        return 8 * cls.header_words() + PROBLEM_BYTES + Records.nbytes(capacity, n_joints)

    @property
    def problem(self) -> str:
        """Return the text of what ended the run or failed (empty: nothing)."""
        return bytes(self._problem[:int(self.status[PROBLEM_LENGTH])]).decode(errors='replace')

    @problem.setter
    def problem(self, text: str) -> None:
        data = text.encode()[:PROBLEM_BYTES]
        self._problem[:len(data)] = np.frombuffer(data, dtype=np.uint8)
        self.status[PROBLEM_LENGTH] = len(data)


class Setup(NamedTuple):
    """The first message to the child: what to run and how."""

    settings: object                        # ControlNodeSettings
    capacity: int                           # records in the ring
    n_joints: int
    lead: int                               # lockstep: MonitorGate's lead [states]
    patience: float                         # and its patience [s]


class CycleProcess:
    """
    The parent's side: start the child, command it, read what it shares.

    Parameters
    ----------
    setup : Setup
        What the child runs.

    """

    def __init__(self, setup: Setup):
        size = CycleMemory.nbytes(setup.capacity, setup.n_joints)
        memory_fd = os.memfd_create('flma_control_cycle')
        wake_read, wake_write = os.pipe()
        commands_read, commands_write = os.pipe()
        try:
            os.ftruncate(memory_fd, size)
            self._map = mmap.mmap(memory_fd, size)
            self.memory = CycleMemory(self._map, setup.capacity, setup.n_joints)
            self.memory.status[MONITOR_STAMP] = -1
            fds = (memory_fd, wake_write, commands_read)
            # a session of its own: a Ctrl-C to the terminal's process group reaches the
            # parent alone, which stops the cycle when it chooses
            self._process = subprocess.Popen(
                [sys.executable, '-m', 'flma_ros.loop.runner', *map(str, fds), str(os.getpid())],
                pass_fds=fds, stdin=subprocess.DEVNULL, start_new_session=True)
        finally:
            for fd in (memory_fd, wake_write, commands_read):
                os.close(fd)
        self._wake = wake_read
        self._commands = os.fdopen(commands_write, 'wb')
        self.records = Records(setup.capacity, setup.n_joints, self.memory.records)
        self.counters = CycleCounters(self.memory.counters)
        self.cycle_time = Histogram(storage=self.memory.cycle_time)
        self.lateness = Histogram(storage=self.memory.lateness)
        self.send(setup)

    def send(self, message) -> bool:
        """Send a message to the child; return False when it is gone."""
        try:
            pickle.dump(message, self._commands)
            self._commands.flush()
            return True
        except (BrokenPipeError, ValueError, OSError):
            return False

    def start(self) -> None:
        """Start the cycle (the child is ``ready``)."""
        self.send(('go',))

    def switch(self, settings) -> None:
        """Run ``settings`` from a coming cycle on."""
        self.send(('switch', settings))

    def stop(self, timeout: float = 5.0) -> None:
        """Stop the cycle after its current period; wait for the child to end."""
        self.send(('stop',))
        try:
            self._process.wait(timeout)
        except subprocess.TimeoutExpired:
            self._process.kill()
            self._process.wait()

    def progress(self, stamp: int) -> None:
        """Tell the child's gate the newest state the monitor has received (lockstep)."""
        status = self.memory.status
        status[MONITOR_SEEN_NS] = time.monotonic_ns()       # before the stamp: read after it
        status[MONITOR_STAMP] = stamp

    def wait(self, timeout: float) -> None:
        """Wait until the child has put records (or ``timeout`` seconds)."""
        if select.select([self._wake], [], [], timeout)[0]:
            os.read(self._wake, 65536)

    @property
    def monitor_waits(self) -> int:
        """Return how often lockstep held a state for the monitor."""
        return int(self.memory.status[WAITS])

    @property
    def monitor_waits_abandoned(self) -> int:
        """Return how often lockstep stopped waiting for a monitor that made no progress."""
        return int(self.memory.status[ABANDONED])

    @property
    def monitor_stamp(self) -> Optional[int]:
        """Return the newest stamp the monitor said it received [ns], or None."""
        stamp = int(self.memory.status[MONITOR_STAMP])
        return None if stamp < 0 else stamp

    @property
    def priority(self):
        """Return (the cycle's SCHED_FIFO priority, the errno of a refusal or 0)."""
        return int(self.memory.status[PRIORITY]), int(self.memory.status[PRIORITY_ERRNO])

    @property
    def state(self) -> int:
        """Return what the child is doing; FAILED also when it is gone without saying why."""
        state = int(self.memory.status[STATE])
        if state in (ENDED, FAILED) or self._process.poll() is None:
            return state
        return FAILED

    @property
    def ended(self) -> bool:
        """Return whether the child's run is over (its records may still be in the ring)."""
        return self.state in (ENDED, FAILED)

    @property
    def problem(self) -> str:
        """Return what ended the run or failed, in one line."""
        if self.state == FAILED and not self.memory.problem:
            return f'the cycle process ended with code {self._process.poll()}'
        return self.memory.problem

    def close(self) -> None:
        """Stop the child if it still runs; close the pipes (the memory goes with this object)."""
        if self._process.poll() is None:
            self._process.kill()
            self._process.wait()
        for close in (self._commands.close, lambda: os.close(self._wake)):
            try:
                close()
            except OSError:
                pass


# -- the child -------------------------------------------------------------------------

def _die_with_parent(parent: int) -> None:
    """
    Have the kernel end this process when its parent ends.

    Strictly: when the parent's thread that started it ends (the node starts it
    from its main thread, which lives as long as its process).
    """
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent:          # the parent ended before the call
        os._exit(1)


def _receive(commands) -> tuple:
    """Return the parent's next message; ``stop`` when the parent is gone."""
    try:
        return pickle.load(commands)
    except (EOFError, OSError, pickle.UnpicklingError):
        return ('stop',)


def _take(message: tuple, cycle: ControlCycle, hardware: SimulatedHardware, setup):
    """Act on a message of the parent's; return the setup it leaves (None: stop)."""
    if message[0] == 'stop':
        cycle.stopping = True
        return None
    if message[0] == 'switch':
        try:
            setup = control_setup(message[1], setup)
        except ValueError:              # the parent checked the settings: nothing to do
            return setup
        engine = setup.plant.engine
        cycle.switch(setup.law, lambda engine=engine: hardware.use_engine(engine))
    return setup


def _listen(commands, cycle: ControlCycle, hardware: SimulatedHardware, setup) -> None:
    """Take the parent's commands while the cycle runs: new settings, stop."""
    while setup is not None:
        setup = _take(_receive(commands), cycle, hardware, setup)


def _realtime(memory: CycleMemory, scheduling) -> None:
    """Put this thread (the cycle's) on SCHED_FIFO and the CPUs asked for; note what took."""
    if scheduling.cpu_affinity:
        try:
            os.sched_setaffinity(0, scheduling.cpu_affinity)
        except OSError:
            pass                        # the parent's own attempt says so
    if scheduling.realtime_priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO,
                                  os.sched_param(scheduling.realtime_priority))
            memory.status[PRIORITY] = scheduling.realtime_priority
        except OSError as err:
            memory.status[PRIORITY_ERRNO] = err.errno or -1


def _run(memory: CycleMemory, setup_message: Setup, wake: int, commands) -> None:
    """Build the cycle, wait for ``go``, run it until it ends; say how it ended."""
    settings = setup_message.settings
    setup = control_setup(settings)
    plant = setup.plant
    period_ns = int(round(plant.period * 1e9))
    os.set_blocking(wake, False)

    def notify():
        try:
            os.write(wake, b'\0')
        except BlockingIOError:         # the parent has plenty to wake up for already
            pass

    records = Records(memory.capacity, memory.n_joints, memory.records, notify)
    hardware = SimulatedHardware(plant.engine, plant.period, plant.initial_position,
                                 plant.initial_velocity)
    cycle = ControlCycle(hardware, setup.law, records, period_ns, CycleCounters(memory.counters),
                         Histogram(storage=memory.cycle_time), Histogram(storage=memory.lateness))
    gate = MonitorGate(setup_message.lead, setup_message.patience, period_ns)
    status = memory.status

    def refresh():
        stamp = int(status[MONITOR_STAMP])
        if stamp >= 0:
            gate.progress(stamp, int(status[MONITOR_SEEN_NS]) * 1e-9)

    def hold(stamp, stopping):
        gate.hold(stamp, stopping, refresh)
        status[WAITS], status[ABANDONED] = gate.waits, gate.abandoned

    status[STATE] = READY
    message = _receive(commands)
    while message[0] != 'go':           # settings changed before the start are taken too
        setup = _take(message, cycle, hardware, setup)
        if setup is None:
            return
        message = _receive(commands)
    threading.Thread(target=_listen, args=(commands, cycle, hardware, setup), daemon=True,
                     name='cycle_commands').start()
    _realtime(memory, settings.scheduling)
    gc.collect()
    gc.freeze()                         # what start-up allocated stays out of any collection
    gc.disable()                        # the cycle makes no reference cycles
    status[STATE] = RUNNING
    if settings.plant.mode == 'lockstep':
        cycle.run_lockstep(hold)
    else:
        cycle.run_realtime()
    memory.problem = cycle.problem
    notify()


def main(argv=None) -> int:
    """Run the cycle for the parent that started this process (arguments: 3 fds, its pid)."""
    memory_fd, wake, commands_fd, parent = (int(a) for a in
                                            (sys.argv[1:] if argv is None else argv))
    _die_with_parent(parent)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    sys.setswitchinterval(SWITCH_INTERVAL)
    commands = os.fdopen(commands_fd, 'rb')
    setup = pickle.load(commands)
    buffer = mmap.mmap(memory_fd, CycleMemory.nbytes(setup.capacity, setup.n_joints))
    memory = CycleMemory(buffer, setup.capacity, setup.n_joints)
    try:
        _run(memory, setup, wake, commands)
    except Exception as err:  # noqa: B902 - the child prints nothing: its parent says it
        memory.problem = f'the cycle failed: {err!r}'
        memory.status[STATE] = FAILED
        return 1
    memory.status[STATE] = ENDED
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
