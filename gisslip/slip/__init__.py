"""Slip models: mixture of experts gated on thermal inertia (paper section IV-B, issue 4).

Public API::

    from gisslip.slip import MixtureOfExperts, leave_one_site_out
    from gisslip.slip.report import table2_report

See ``docs/slip.md`` for the model, its conventions and the report.
"""

from gisslip.slip.closed_form import ClosedForm, Prediction
from gisslip.slip.cv import best_fit, leave_one_site_out, weighted_rmse
from gisslip.slip.data import (
    constraint_points,
    read_training_table,
    resample_rows,
    resample_weights,
    validate_training_table,
    with_constraint_points,
)
from gisslip.slip.model import MixtureOfExperts

__all__ = [
    "MixtureOfExperts", "ClosedForm", "Prediction", "leave_one_site_out", "best_fit", "weighted_rmse",
    "validate_training_table", "read_training_table", "resample_weights", "resample_rows",
    "constraint_points", "with_constraint_points", "table2_report",
]


def __getattr__(name: str):
    # The report pulls in pandas and matplotlib; load it only when asked for.
    if name == "table2_report":
        from gisslip.slip.report import table2_report

        return table2_report
    raise AttributeError(f"module 'gisslip.slip' has no attribute {name!r}")
