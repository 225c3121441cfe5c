"""
The records of the control cycle: a fixed ring that one side writes and the other reads.

The cycle writes each period's record (state stamp, q, q', the torque applied
over the period that ended, the command, the reference y and y') into
preallocated arrays, which may lie in memory shared with another process: no
allocation that grows, no lock, never a wait in realtime. The reader (who
publishes) takes the records in order; when it falls more than the ring's
capacity behind, the oldest records are overwritten and counted as dropped,
and a record overwritten while it was being copied is detected and dropped
too, so that the reader never gets a torn one. In lockstep the writer waits
for room instead (``wait_for_room``: back-pressure), and nothing is dropped.

One writer and one reader: ``written`` has one owner (the writer), ``taken``
and ``dropped`` the other (the reader). The writer stores a record's data
before it counts the record, and the reader loads the data before it checks
the count again; across processes this relies on the CPU keeping the order of
stores and of loads, as x86-64 does (on a weakly ordered CPU a record torn
by an overwrite could go undetected; ``notify`` is a system call, which
orders what came before it).
"""

import time
from typing import Callable, Optional

import numpy as np

#: the per-joint fields of a record, in the order ``put`` takes them
FIELDS = ('position', 'velocity', 'effort', 'command', 'reference', 'reference_velocity')
#: the counters before the records: written, taken, dropped
COUNTERS = 3
WRITTEN, TAKEN, DROPPED = range(COUNTERS)
#: lockstep: seconds between two looks at a full ring
ROOM_POLL = 0.0002


class Record:
    """One record, copied out of the ring into arrays the reader owns."""

    def __init__(self, n_joints: int):
        self.stamp = 0                      # [ns]
        for name in FIELDS:
            setattr(self, name, np.zeros(n_joints))


class Records:
    """
    A ring of ``capacity`` records for an arm of ``n_joints`` joints.

    Parameters
    ----------
    capacity, n_joints : int
        The ring's size.
    buffer : writable buffer, optional
        ``nbytes(capacity, n_joints)`` bytes to lay the ring out in (shared
        memory); by default the ring allocates its own.
    notify : callable, optional
        Called after every ``put`` (to wake the reader).

    """

    def __init__(self, capacity: int, n_joints: int, buffer=None,
                 notify: Optional[Callable[[], None]] = None):
        if int(capacity) < 2:
            raise ValueError(f'a ring needs room for at least 2 records, got {capacity}')
        self.capacity, self.n_joints = int(capacity), int(n_joints)
        if buffer is None:
            buffer = bytearray(self.nbytes(self.capacity, self.n_joints))
        words = np.frombuffer(buffer, dtype=np.int64, count=self.nbytes(
            self.capacity, self.n_joints) // 8)
        self._counters = words[:COUNTERS]
        self.stamp = words[COUNTERS:COUNTERS + self.capacity]
        floats = words[COUNTERS + self.capacity:].view(np.float64)
        self._fields = tuple(floats[j * self.capacity * self.n_joints:(j + 1) * self.capacity
                                    * self.n_joints].reshape(self.capacity, self.n_joints)
                             for j in range(len(FIELDS)))
        self.notify = notify

    @staticmethod
    def nbytes(capacity: int, n_joints: int) -> int:
        """Return the bytes a ring of ``capacity`` records for ``n_joints`` joints takes."""
        return 8 * (COUNTERS + capacity + len(FIELDS) * capacity * n_joints)

    @property
    def written(self) -> int:
        """Return how many records the writer has put (the index of the next one)."""
        return int(self._counters[WRITTEN])

    @property
    def taken(self) -> int:
        """Return how many records the reader has taken or lost to drops."""
        return int(self._counters[TAKEN])

    @property
    def dropped(self) -> int:
        """Return how many records were overwritten before the reader took them."""
        return int(self._counters[DROPPED])

    # -- the writer ---------------------------------------------------------------

    def put(self, stamp: int, *values) -> None:
        """Write one record: ``stamp`` [ns] and one array per field of ``FIELDS``, in order."""
        written = int(self._counters[WRITTEN])
        i = written % self.capacity
        self.stamp[i] = stamp
        for field, value in zip(self._fields, values):
            field[i] = value
        self._counters[WRITTEN] = written + 1
        if self.notify is not None:
            self.notify()

    def wait_for_room(self, stopping: Callable[[], bool] = lambda: False,
                      sleep: Callable[[float], None] = time.sleep) -> None:
        """
        Wait until the next put leaves every record the reader has not taken (lockstep).

        The ring then holds ``capacity - 1`` records at most, the most a reader
        takes without dropping (it keeps clear of the slot a writer may be
        overwriting).
        """
        while self.written - self.taken >= self.capacity - 1 and not stopping():
            sleep(ROOM_POLL)

    # -- the reader ---------------------------------------------------------------

    @property
    def pending(self) -> int:
        """Return how many records wait for the reader (at most the capacity)."""
        return min(self.written - self.taken, self.capacity)

    def record(self) -> Record:
        """Return a record to copy into (allocate it once, reuse it for every take)."""
        return Record(self.n_joints)

    def take(self, out: Record) -> bool:
        """Copy the oldest record not taken into ``out``; return False when there is none."""
        counters = self._counters
        while True:
            written, taken = int(counters[WRITTEN]), int(counters[TAKEN])
            if taken >= written:
                return False
            # the writer may be overwriting the slot of record written - capacity
            oldest = written - self.capacity + 1
            if taken < oldest:
                counters[DROPPED] += oldest - taken
                counters[TAKEN] = taken = oldest
            i = taken % self.capacity
            out.stamp = int(self.stamp[i])
            for name, field in zip(FIELDS, self._fields):
                np.copyto(getattr(out, name), field[i])
            if int(counters[WRITTEN]) - taken < self.capacity:    # not overwritten meanwhile
                counters[TAKEN] = taken + 1
                return True
