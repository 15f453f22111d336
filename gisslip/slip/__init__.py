"""Slip models: mixture of experts gated on thermal inertia (paper section IV-B, issue 4)."""

from gisslip.slip.closed_form import ClosedForm, Prediction
from gisslip.slip.model import MixtureOfExperts

__all__ = ["MixtureOfExperts", "ClosedForm", "Prediction"]
