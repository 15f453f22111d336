"""The gisslip exception and warning family.

Every error gisslip raises derives from :class:`GisslipError`. Errors about bad input
name the input (a file path or an argument), the field at fault, and what was expected,
so that a one-line message is enough to fix the input::

    InputError("poses.csv: column 'yaw': expected finite degrees, found NaN in row 3")
"""

from __future__ import annotations

__all__ = [
    "GisslipError",
    "InputError",
    "CRSError",
    "SchemaError",
    "PluginError",
    "FitError",
    "DiskFullError",
    "GisslipWarning",
    "FootprintClippedWarning",
    "FitWarning",
]


class GisslipError(Exception):
    """Base class of every gisslip exception."""


class InputError(GisslipError, ValueError):
    """Bad input: a value, file or argument that is not what was expected.

    Parameters
    ----------
    message : str
        What was expected and what was found.
    source : str, optional
        The input at fault: a file path, a layer name or an argument name.
    field : str, optional
        The column, band, attribute or key within ``source``.
    """

    def __init__(self, message: str, *, source: object = None, field: str | None = None):
        message = " ".join(str(message).strip().splitlines())  # one line, whatever a library's text held
        self.source = None if source is None else str(source)
        self.field = field
        self.reason = message
        parts = [p for p in (self.source, None if field is None else f"field {field!r}") if p]
        super().__init__(": ".join([*parts, message]))


class CRSError(InputError):
    """A missing, Earth, or otherwise unusable coordinate reference system."""


class SchemaError(InputError):
    """Missing or malformed columns, bands or keys in a table or file."""


class PluginError(GisslipError, LookupError):
    """An unknown layer plugin, or one that failed to load."""


class FitError(GisslipError, RuntimeError):
    """A fit or solve that could not produce a trustworthy answer."""


class DiskFullError(GisslipError, OSError):
    """The file system of an output filled up while it was written; the earlier output is
    untouched and the temporaries are removed.

    Parameters
    ----------
    target : str
        The output being written.
    """

    def __init__(self, target: object):
        self.target = str(target)
        super().__init__(f"{self.target}: disk full (no space left on the file system) while writing it; "
                         "the earlier file, if any, is unchanged: free some space and run again")


class GisslipWarning(UserWarning):
    """Base class of gisslip warnings."""


class FootprintClippedWarning(GisslipWarning):
    """A GTS viewing cone reached the horizon and was clipped at a maximum range."""


class FitWarning(GisslipWarning):
    """A fit produced a number that should be read with care (edge of table, few bins)."""


class FrostWarning(FitWarning):
    """A fit used data, or gave a best-fit curve, at the CO2 frost point: the temperature
    there is set by frost, not by thermal inertia, so the TI is not a clean measurement."""
