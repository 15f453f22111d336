"""Figures for the click panel: a footprint's TI fit (the paper's Fig. 2), as an RGB array."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from gisslip.errors import GisslipError

__all__ = ["footprint_fit_image", "figure_to_array"]


def figure_to_array(fig: Any) -> np.ndarray:
    """(H, W, 3) uint8 pixels of a matplotlib Figure drawn on an Agg canvas."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = fig.canvas if isinstance(fig.canvas, FigureCanvasAgg) else FigureCanvasAgg(fig)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()


def _num(row: Any, key: str, default: float = float("nan")) -> float:
    try:
        v = float(row.get(key, default))
    except (TypeError, ValueError):
        return default
    return v


def _thermal_plot(row: Any, series: Any, lat_deg: float, elevation_m: float):
    """Fig. 2 through gisslip.thermal's own binning, fit record and plot (needs Ls and a fit)."""
    from gisslip.thermal.fit import TIFit
    from gisslip.thermal.gts import plot_fit, prepare_bins
    from gisslip.thermal.table import SiteConditions

    binned = prepare_bins(series)
    fit = TIFit(ti=_num(row, "ti"), albedo=_num(row, "albedo"), ti_low=_num(row, "ti_low"),
                ti_high=_num(row, "ti_high"), rms_k=_num(row, "rms_k"), n_bins=int(_num(row, "n_bins", 0) or 0),
                n_windows=int(_num(row, "n_windows", 0) or 0), chi2=float("nan"),
                flags=str(row.get("fit_flags", "") or ""))
    lat = _num(row, "lat_deg", lat_deg)
    pressure = _num(row, "pressure_pa")
    site = SiteConditions(lat_deg=lat, ls_deg=_num(row, "ls_deg"), tau=_num(row, "tau", 0.5) if math.isfinite(
        _num(row, "tau", 0.5)) else 0.5, pressure_pa=pressure if math.isfinite(pressure) else None,
        elevation_m=None if math.isfinite(pressure) else (_num(row, "elevation_m", elevation_m)))
    fid = row.get("footprint_id")
    title = f"footprint {fid}: GTS fit, RMS {fit.rms_k:.2f} K" + (f" [{fit.flags}]" if fit.flags else "")
    return plot_fit(binned, fit, site, title=title)


def _fallback_plot(row: Any, series: Any, reason: str):
    """The footprint's series in 5-minute bins, with the fitted TI in the title (no model curve)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.0, 4.2))
    ax = fig.add_subplot(1, 1, 1)
    h = np.asarray(series["ltst_h"], float)
    t = np.asarray(series["brightness_temp_k"], float)
    ok = np.isfinite(h) & np.isfinite(t)
    ax.plot(h[ok], t[ok], ".", ms=2, color="0.75", label="GTS samples")
    b = np.floor(h[ok] * 12).astype(int)
    if b.size:
        ub, inv = np.unique(b, return_inverse=True)
        mean = np.bincount(inv, weights=t[ok]) / np.bincount(inv)
        ax.plot((ub + 0.5) / 12, mean, "o", ms=3, color="0.3", label="5-min bins")
    ti = _num(row, "ti")
    ax.set_xlim(0, 24)
    ax.set_xticks(range(0, 25, 3))
    ax.set_xlabel("local true solar time (h)")
    ax.set_ylabel("ground temperature (K)")
    fit = f"TI {ti:.0f} J m-2 K-1 s-1/2" if math.isfinite(ti) else "no TI fit"
    ax.set_title(f"footprint {row.get('footprint_id')}: {fit}", fontsize=10)
    ax.text(0.01, 0.01, f"no model curve: {reason}"[:110], transform=ax.transAxes, fontsize=7, color="0.4")
    ax.legend(loc="upper left", fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def footprint_fit_image(row: Any, series: Any, *, lat_deg: float = float("nan"),
                        elevation_m: float = float("nan"), dpi: int = 80) -> tuple[np.ndarray, str]:
    """The Fig. 2 plot of one footprint as an image, and which plot was drawn.

    Uses :func:`gisslip.thermal.gts.plot_fit` (binned series, bins used, model curve of the
    fitted TI and albedo) when the thermal package and the footprint's site conditions
    (``ls_deg``; latitude from the footprint) are there; otherwise the binned series alone.
    """
    kind = "thermal.plot_fit"
    try:
        fig = _thermal_plot(row, series, lat_deg, elevation_m)
    except (ImportError, KeyError, ValueError, GisslipError) as exc:  # no module, columns or fit: the data alone
        fig = _fallback_plot(row, series, f"{type(exc).__name__}: {exc}")
        kind = "series only"
    fig.set_dpi(dpi)
    return figure_to_array(fig), kind
