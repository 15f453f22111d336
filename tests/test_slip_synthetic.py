"""A Table-I-like training table from a known two-class truth, shared by the slip tests.

Truth: sand with GTS TI below ``THRESHOLD`` is loose (slip rises steeply with slope), above
it compact (slip stays low until steep slopes); slip = curve + Gaussian noise, clipped to
[-100, 100]. Site row counts, maximum slopes and mean TI follow the paper's Table I.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

THRESHOLD = 70.0  # J m^-2 K^-1 s^-1/2, GTS
SITES = [  # name, first sol, rows, max slope (deg), GTS TI, THEMIS TI (Table I)
    ("Moosilauke Valley", 672, 4, 3.5, 20, 451),
    ("Hidden Valley", 709, 50, 7.4, 31, 413),
    ("Logans Pass 983", 983, 4, 9.6, 47, 438),
    ("Logans Pass 978", 978, 4, 8.2, 51, 400),
    ("Jubilee Pass", 747, 5, 8.4, 88, 467),
    ("Ripple Crossing 683", 683, 11, 8.4, 107, 456),
    ("Dingo Gap", 528, 13, 13.9, 108, 478),
    ("Ripple Crossing 606", 606, 23, 8.1, 109, 483),
    ("Artists Drive", 923, 21, 16.4, 143, 456),
]


def loose_curve(slope_deg):
    return 6.0 + 8.0 * np.maximum(slope_deg, 0.0) + 1.0 * np.minimum(slope_deg, 0.0)


def compact_curve(slope_deg):
    return 1.0 + 0.6 * slope_deg + 0.2 * np.maximum(slope_deg, 0.0) ** 2


def make_table(seed: int = 0, noise_pct: float = 6.0, ti_spread: float = 0.08,
               scale_counts: int = 1, themis_noise: float = 12.0) -> pd.DataFrame:
    """Rows per site as Table I (times ``scale_counts``); per-row TI = site TI x lognormal."""
    rng = np.random.default_rng(seed)
    frames = []
    for name, sol, n, xmax, ti_gts, ti_themis in SITES:
        n = n * scale_counts
        slope = rng.uniform(-1.0, xmax, n)
        gts = ti_gts * np.exp(rng.normal(0.0, ti_spread, n))
        themis = ti_themis + rng.normal(0.0, themis_noise, n)
        loose = gts < THRESHOLD
        slip = np.where(loose, loose_curve(slope), compact_curve(slope)) + rng.normal(0.0, noise_pct, n)
        frames.append(pd.DataFrame({
            "site": name, "sol": sol, "slope_deg": slope, "slip_pct": np.clip(slip, -100, 100),
            "ti_gts": gts, "ti_themis": themis, "truth_loose": loose,
        }))
    return pd.concat(frames, ignore_index=True)


def test_synthetic_table_follows_table_one():
    table = make_table()
    counts = table.groupby("site", sort=False).size()
    assert counts.tolist() == [s[2] for s in SITES]
    assert len(table) == 135
    assert table["slip_pct"].between(-100, 100).all()
