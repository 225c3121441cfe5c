"""The interface shared by every controller."""

from abc import ABC, abstractmethod

from flma_ros.control.reference import ReferenceSample
import numpy as np


class Controller(ABC):
    """
    Maps (t, q, q', reference) to joint torques tau.

    Keeps no state between calls, except feedback linearization's optional
    offset term (an integral, one run at a time) and its counts of limited
    torques (``report``).

    ``q`` and ``qd`` are shape (n,) or a batch (N, n) for an arm of n joints
    (4 for the FLMA); the reference sample broadcasts against them.
    """

    #: short name used in parameters, bags and reports
    method = ''

    @abstractmethod
    def torque(self, t: float, q: np.ndarray, qd: np.ndarray,
               reference: ReferenceSample) -> np.ndarray:
        """Return tau, the same shape as q."""

    @abstractmethod
    def describe(self) -> dict:
        """Return the controller's settings as plain data (for bags and reports)."""

    def delay_limit(self, period: float):
        """
        Return the largest delay, in whole periods of ``period``, the sampled law tolerates.

        From the law's linear error dynamics under zero-order hold (see
        ``flma_ros.control.sampling``); None where the law has no such
        criterion (sign switching, fuzzy rules) or is unstable without delay.
        """
        return None

    def report(self) -> dict:
        """Return what the law counted while running (for /diagnostics); nothing by default."""
        return {}


def matvec(matrix: np.ndarray, vector: np.ndarray) -> np.ndarray:
    """Return matrix @ vector for one (n, n) matrix or a batch (N, n, n)."""
    return np.einsum('...ij,...j->...i', matrix, vector)
