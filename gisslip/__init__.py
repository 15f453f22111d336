"""gisslip: predict where a Mars rover will slip in sand, from thermal inertia."""

from __future__ import annotations

__version__ = "0.1.0"

from gisslip import errors

__all__ = ["__version__", "errors"]
