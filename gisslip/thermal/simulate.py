"""Synthetic GTS sample series with the artefacts the pipeline's filters must catch.

:func:`simulate_gts_series` runs the thermal model for every footprint (one batch), samples
it the way Curiosity's Ground Temperature Sensor does in its baseline mode (1 Hz for about
6 minutes at the start of every hour), adds noise and three kinds of bad samples, and
returns one long table in the GTS series schema of :mod:`gisslip.thermal.gts`:

* rover shadow on the footprint: whole blocks (or their second half) in daylight read
  several kelvin cold, flagged ``shadowed``;
* out of calibration range: isolated wild samples, flagged ``out_of_calibration``;
* power supply out of range: whole blocks offset and noisier, flagged ``power_anomaly``.

The flags are also packed into the ``confidence`` bitfield (bit 0 shadow, bit 1 calibration,
bit 2 power), so a reader can use either. ``model_temp_k`` holds the noise-free model value.

Examples
--------
>>> import numpy as np
>>> df = simulate_gts_series([200.0, 400.0], 0.25, lat_deg=-4.6, ls_deg=150.0, tau=0.5,
...                          pressure_pa=750.0, rng=np.random.default_rng(0))
>>> sorted(df.footprint_id.unique().tolist()), len(df) == 2 * 24 * 360
([0, 1], True)
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike

from gisslip.errors import InputError
from gisslip.thermal.model import ThermalConfig, sample_curves, solve_diurnal

__all__ = ["simulate_gts_series", "format_ltst"]

BIT_SHADOW, BIT_CALIBRATION, BIT_POWER = 1, 2, 4


def format_ltst(hours: ArrayLike) -> np.ndarray:
    """LTST hours as ``"HH:MM:SS"`` strings (the REMS RDR LTST form)."""
    s = np.round(np.mod(np.asarray(hours, dtype=float), 24.0) * 3600.0).astype(np.int64).ravel() % 86400
    return np.array([f"{v // 3600:02d}:{v // 60 % 60:02d}:{v % 60:02d}" for v in s.tolist()])


def simulate_gts_series(ti: ArrayLike, albedo: ArrayLike, *, lat_deg: ArrayLike, ls_deg: ArrayLike,
                        tau: ArrayLike = 0.5, pressure_pa: ArrayLike | None = None,
                        elevation_m: ArrayLike | None = None,
                        emissivity: ArrayLike = 1.0, slope_deg: ArrayLike = 0.0, slope_azimuth_deg: ArrayLike = 0.0,
                        rng: np.random.Generator, footprint_id: Sequence | None = None, sol: ArrayLike = 0,
                        cadence_h: float = 1.0, block_s: float = 360.0, rate_hz: float = 1.0,
                        start_offset_h: float = 0.0, noise_k: float = 0.5, uncertainty_k: float = 1.5,
                        shadow_prob: float = 0.1, out_of_calibration_prob: float = 0.005,
                        power_anomaly_prob: float = 0.03, config: ThermalConfig | None = None) -> pd.DataFrame:
    """Synthesise GTS sample series for footprints of known TI and albedo.

    Parameters
    ----------
    ti, albedo : array_like
        True thermal inertia (J m^-2 K^-1 s^-1/2) and albedo, broadcast against each other and
        the site arguments: one footprint per element.
    lat_deg, ls_deg, tau, pressure_pa, elevation_m, emissivity, slope_deg, slope_azimuth_deg
        Site conditions (see :func:`~gisslip.thermal.model.diurnal_temperature`), scalars or
        one per footprint.
    rng : numpy.random.Generator
        Source of every random number (noise and artefacts), for reproducible series.
    footprint_id : sequence, optional
        One id per footprint (default 0..n-1).
    sol : array_like of int, default 0
        Sol number written in the ``sol`` column (scalar or one per footprint).
    cadence_h, block_s, rate_hz : float, default 1.0, 360, 1.0
        Hours between the starts of sampling blocks, length of a block (s; GTS baseline: about
        6 minutes), and the sampling rate within a block (Hz).
    start_offset_h : float, default 0
        LTST of the first block start, hours.
    noise_k : float, default 0.5
        Gaussian noise of a sample, K.
    uncertainty_k : float, default 1.5
        Stated long-term uncertainty of a sample (the ``uncertainty_k`` column), K; it grows
        by up to 1.5x toward cold night temperatures, as the GTS's does.
    shadow_prob : float, default 0.1
        Probability that a daylight block (08:00-17:00) is shadowed by the rover.
    out_of_calibration_prob : float, default 0.005
        Probability that a sample is out of calibration range.
    power_anomaly_prob : float, default 0.03
        Probability that a block has the power supply out of range.
    config : ThermalConfig, optional
        Model settings.

    Returns
    -------
    pandas.DataFrame
        Columns ``footprint_id, sol, ltst_h, ltst, brightness_temp_k, uncertainty_k,
        confidence, shadowed, out_of_calibration, power_anomaly, model_temp_k``; one row per
        sample, footprint by footprint, in time order.
    """
    _check_sampling(rng, cadence_h=cadence_h, block_s=block_s, rate_hz=rate_hz)
    ts = solve_diurnal(ti, albedo, lat_deg=lat_deg, ls_deg=ls_deg, tau=tau, pressure_pa=pressure_pa,
                       elevation_m=elevation_m, emissivity=emissivity, slope_deg=slope_deg,
                       slope_azimuth_deg=slope_azimuth_deg, config=config).ts_k
    curves = ts.reshape(-1, ts.shape[-1])
    n_fp = curves.shape[0]
    ids = _footprint_ids(footprint_id, n_fp)
    starts, n_per, hours = _sample_hours(start_offset_h, cadence_h, block_s, rate_hz,
                                         (config or ThermalConfig()).period_s)
    truth = sample_curves(curves, hours)  # (n_fp, n_samples)
    temp, shadowed, outcal, power = _with_artefacts(truth, starts, n_per, rng, noise_k=noise_k,
                                                    shadow_prob=shadow_prob, power_anomaly_prob=power_anomaly_prob,
                                                    out_of_calibration_prob=out_of_calibration_prob)
    return _series_table(ids, sol, hours, truth, temp, shadowed, outcal, power, uncertainty_k)


def _series_table(ids: np.ndarray, sol: ArrayLike, hours: np.ndarray, truth: np.ndarray, temp: np.ndarray,
                  shadowed: np.ndarray, outcal: np.ndarray, power: np.ndarray, uncertainty_k: float) -> pd.DataFrame:
    """The samples (footprint, sample) as one table in the GTS series schema, footprint by
    footprint; the stated uncertainty grows by up to 1.5x toward cold night temperatures."""
    n_fp, n_s = truth.shape
    return pd.DataFrame({
        "footprint_id": np.repeat(ids, n_s),
        "sol": np.repeat(np.broadcast_to(np.asarray(sol), (n_fp,)), n_s),
        "ltst_h": np.tile(hours, n_fp),
        "ltst": np.tile(format_ltst(hours), n_fp),
        "brightness_temp_k": temp.ravel(),
        "uncertainty_k": (uncertainty_k * (1.0 + 0.5 * np.clip((250.0 - truth) / 80.0, 0.0, 1.0))).ravel(),
        "confidence": (shadowed * BIT_SHADOW + outcal * BIT_CALIBRATION + power * BIT_POWER).ravel().astype(np.int64),
        "shadowed": shadowed.ravel(),
        "out_of_calibration": outcal.ravel(),
        "power_anomaly": power.ravel(),
        "model_temp_k": truth.ravel(),
    })


def _footprint_ids(footprint_id: Sequence | None, n_fp: int) -> np.ndarray:
    ids = np.arange(n_fp) if footprint_id is None else np.asarray(footprint_id)
    if ids.shape != (n_fp,):
        raise InputError(f"expected {n_fp} footprint ids, found {ids.shape}", source="footprint_id")
    return ids


def _check_sampling(rng: np.random.Generator, **positive: float) -> None:
    if not isinstance(rng, np.random.Generator):
        raise InputError("expected a numpy.random.Generator (np.random.default_rng(seed))", source="rng")
    for name, val in positive.items():
        if not val > 0:
            raise InputError(f"expected a positive number, found {val!r}", source=name)


def _sample_hours(start_offset_h: float, cadence_h: float, block_s: float, rate_hz: float,
                  period_s: float) -> tuple[np.ndarray, int, np.ndarray]:
    """Block start hours, samples per block, and the LTST of every sample (blocks in order)."""
    starts = np.arange(start_offset_h, 24.0, cadence_h)
    n_per = int(round(block_s * rate_hz))
    offs_h = np.arange(n_per) / rate_hz / (period_s / 24.0)  # Mars seconds to LTST hours
    return starts, n_per, np.mod((starts[:, None] + offs_h[None, :]).ravel(), 24.0)


def _with_artefacts(truth: np.ndarray, starts: np.ndarray, n_per: int, rng: np.random.Generator, *,
                    noise_k: float, shadow_prob: float, power_anomaly_prob: float,
                    out_of_calibration_prob: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Noisy samples of ``truth`` (footprint, sample) with rover shadow over daylight blocks,
    power-supply anomalies per block and out-of-calibration samples; returns the
    temperatures and the three artefact masks."""
    n_fp, n_blk = truth.shape[0], starts.size
    temp = truth + rng.normal(0.0, noise_k, truth.shape)
    day = (starts >= 8.0) & (starts <= 17.0)
    shadow_blk = (rng.random((n_fp, n_blk)) < shadow_prob) & day[None, :]
    half = rng.random((n_fp, n_blk)) < 0.5  # shadow over the whole block or its second half
    within = np.arange(n_per)[None, None, :] >= np.where(half, n_per // 2, 0)[..., None]
    shadowed = (shadow_blk[..., None] & within).reshape(n_fp, -1)
    temp = temp - shadowed * rng.uniform(4.0, 15.0, (n_fp, 1))
    power_blk = rng.random((n_fp, n_blk)) < power_anomaly_prob
    power = np.repeat(power_blk, n_per, axis=1)
    temp = temp + power * (rng.choice([-1.0, 1.0], (n_fp, n_blk)).repeat(n_per, axis=1)
                           * rng.uniform(3.0, 8.0, (n_fp, n_blk)).repeat(n_per, axis=1)
                           + rng.normal(0.0, 2.0, truth.shape))
    outcal = rng.random(truth.shape) < out_of_calibration_prob
    temp = np.where(outcal, temp + rng.uniform(-60.0, 60.0, truth.shape), temp)
    return temp, shadowed, outcal, power
