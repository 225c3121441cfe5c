"""
Controllers: the paper's feedback linearization and its baselines.

Every controller maps (t, q, q', reference sample) to joint torques with
``torque(t, q, qd, reference)`` and keeps no state between calls.
"""

from flma_ros.control.base import Controller
from flma_ros.control.factory import make_controller, METHODS
from flma_ros.control.feedback_linearization import FeedbackLinearization
from flma_ros.control.fuzzy import Fuzzy
from flma_ros.control.lqr import LQR
from flma_ros.control.pd import ComputedTorquePD
from flma_ros.control.reference import (ConstantReference, make_reference, reference_from_mapping,
                                        ReferenceSample, SampledReference, SinusoidReference)

__all__ = ['Controller', 'FeedbackLinearization', 'Fuzzy', 'LQR', 'ComputedTorquePD',
           'ConstantReference', 'SinusoidReference', 'SampledReference', 'ReferenceSample',
           'make_reference', 'reference_from_mapping', 'make_controller', 'METHODS']
