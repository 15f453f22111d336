"""The TI interval: its stated level, the shared errors it carries, ti_sigma, and its coverage
of KRC's TI on KRC-made GTS-like series away from Gale (tests/data/krc/tiv, README there)."""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from gisslip.errors import InputError
from gisslip.thermal import ThermalConfig, diurnal_temperature
from gisslip.thermal.fit import CI_LEVEL, fit_table, model_offset_sd, ti_sigma
from gisslip.thermal.gts import fit_footprints, prepare_bins
from gisslip.thermal.table import SiteConditions, TableGrid, build_table
from gisslip.thermal.ti_coverage import GTSNoise, GTSSampling, gts_like_series, krc_set_coverage

sys.path.insert(0, str(Path(__file__).parent))  # the fit tests' site, grid and hours
from test_thermal_fit import GALE, HOURS, SMALL  # noqa: E402

# its module fixtures are costly: one worker makes them once
pytestmark = pytest.mark.xdist_group("krc_ti_interval")

TIV = Path(__file__).resolve().parent / "data" / "krc" / "tiv"


@pytest.fixture(scope="module")
def table(tmp_path_factory):
    return build_table(SiteConditions(**GALE), grid=SMALL, cache_dir=tmp_path_factory.mktemp("cache"))


def test_ti_sigma_is_the_half_width_over_the_normal_quantile():
    assert ti_sigma(180.0, 220.0, 0.90) == pytest.approx(20.0 / 1.6448536, rel=1e-6)
    assert ti_sigma(90.0, 110.0, 0.6826895) == pytest.approx(10.0, rel=1e-6)
    out = ti_sigma(np.array([100.0, np.nan]), np.array([140.0, 150.0]))
    assert out[0] == pytest.approx(40.0 / (2 * 1.6448536), rel=1e-6) and np.isnan(out[1])
    with pytest.raises(InputError, match="ti_high"):
        ti_sigma(200.0, 100.0, 0.9)
    with pytest.raises(InputError, match="level"):
        ti_sigma(100.0, 200.0, 90)


def test_without_shared_errors_the_fit_is_the_old_one(table):
    """model_error_k = model_offset_k = 0 and no systematic part: the values the fit gave
    before the shared errors (recorded from that code on these seeded data; the TI estimate
    since issue 25's profile estimate, which leaves the interval as it was)."""
    rng = np.random.default_rng(5)
    ti = np.exp(rng.uniform(np.log(60), np.log(900), 300))
    alb = rng.uniform(0.12, 0.4, 300)
    t = diurnal_temperature(ti, alb, hours=HOURS, **GALE) + rng.normal(0.0, 0.5, (300, HOURS.size))
    fit = fit_table(table, HOURS, t, 0.5, warn=False, ci_level=0.9, model_error_k=0.0, model_offset_k=0.0)
    np.testing.assert_allclose(fit.ti[:3], [531.78779707, 529.05526145, 247.31826397], rtol=1e-9)
    np.testing.assert_allclose(fit.ti_low[:3], [523.36737711, 520.4143463, 242.50297359], rtol=1e-9)
    np.testing.assert_allclose(fit.ti_high[:3], [542.2808964, 537.86509833, 251.51666209], rtol=1e-9)
    cover = np.mean((fit.ti_low <= ti) & (ti <= fit.ti_high))
    assert 0.85 <= cover <= 0.95 and fit.ci_level == 0.9  # white noise of the stated size: the level


def test_an_offset_the_systematic_error_explains_moves_the_fit_less(table):
    """A 2 K pre-dawn calibration offset: fitted as white 0.3 K bins it drags TI away and the
    interval misses the truth; declared as a 2 K systematic error of the window, the fit
    (offset marginalised) covers the truth with a wider interval."""
    t = diurnal_temperature(250.0, 0.21, hours=HOURS, **GALE) + np.where(HOURS < 7, 2.0, 0.0)
    kw = dict(warn=False, model_error_k=0.0, model_offset_k=0.0)
    naive = fit_table(table, HOURS, t, 0.3, **kw)
    shared = fit_table(table, HOURS, t, 0.3, systematic_k=2.0, **kw)
    assert not naive.ti_low <= 250.0 <= naive.ti_high
    assert shared.ti_low <= 250.0 <= shared.ti_high
    assert shared.ti_high - shared.ti_low > 2 * (naive.ti_high - naive.ti_low)


def test_the_model_offset_grows_with_ti_and_with_a_fixed_ls_table():
    s = model_offset_sd([40.0, 200.0, 1000.0], "seasonal")
    f = model_offset_sd([40.0, 200.0, 1000.0], "fixed-ls")
    assert np.all(np.diff(s) > 0) and np.all(f > s) and f[-1] == pytest.approx(5.3)
    gale = model_offset_sd([40.0, 200.0, 1000.0], "fixed-ls", lat_deg=-4.6)
    assert np.all(gale < f) and np.all(gale > s)


def test_fits_table_states_its_level_and_bins_keep_their_error_parts(tmp_path):
    hours = np.arange(1, 385) * 24.0 / 384
    curves = diurnal_temperature([150.0, 400.0], 0.25, hours=hours, **GALE)
    series = gts_like_series(curves, rng=np.random.default_rng(3),
                             sampling=GTSSampling(stay_prob=1.0, drop_prob=0.0))
    bins = prepare_bins(series)
    assert {"sem_k", "short_term_k", "block_bins", "systematic_k"} <= set(bins.columns)
    # 5-minute sessions fill one bin, the 1-hour ones twelve: their shared short-term error
    # enters each bin as short * sqrt(bins of the session).
    assert set(bins.block_bins.unique()) >= {1, 12}
    one = bins[bins.block_bins == 1].iloc[0]
    assert one.sigma_k == pytest.approx(np.hypot(one.sem_k, 0.5), rel=1e-9)
    assert one.sem_k == pytest.approx(1.5 / np.sqrt(one.n_samples), rel=0.3)  # the raw scatter, not the low-passed one
    fps = pd.DataFrame({"footprint_id": [0, 1], **{k: [v, v] for k, v in GALE.items()}})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        out = fit_footprints(fps, series, binned=bins, grid=SMALL, cache_dir=tmp_path)
        wide = fit_footprints(fps, series, binned=bins, grid=SMALL, cache_dir=tmp_path, absolute=True)
    assert (out.ti_ci_level == CI_LEVEL).all() and CI_LEVEL == 0.9
    assert np.all(np.abs(out.ti / [150.0, 400.0] - 1) < 0.1)
    # The long-term (absolute) uncertainty, 3.6 K by day and by night, widens it several times.
    assert np.all((wide.ti_high - wide.ti_low) > 3 * (out.ti_high - out.ti_low))


@pytest.fixture(scope="module")
def krc_coverage(tmp_path_factory):
    """The pipeline's interval on every case of the independent KRC set, seeded GTS noise."""
    cases = pd.read_csv(TIV / "krc_tivcheck_cases.csv.xz")
    curves = pd.read_csv(TIV / "krc_tivcheck_curves.csv.xz")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return krc_set_coverage(cases, curves, rng=np.random.default_rng(2024), noise=GTSNoise(),
                                grid=TableGrid(n_ti=32, n_albedo=12), config=ThermalConfig(spinup="seasonal"),
                                cache_dir=tmp_path_factory.mktemp("tiv_cache"))


def test_interval_covers_krc_ti_at_its_level_away_from_gale(krc_coverage):
    table, fitted = krc_coverage
    print("\n" + table.to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    total = table[table.by == "all"].iloc[0]
    assert total.n >= 200  # footprints fitted and not frosted, of 336 KRC cases
    assert 0.85 <= total.coverage <= 0.95, total.coverage
    groups = table[table.by != "all"]
    assert set(groups.by) == {"lat_deg", "ls_deg", "ti_band"} and len(groups) == 4 + 4 + 3
    assert groups.coverage.between(0.80, 1.0).all(), groups
    # As narrow as the data allow: the width is a few times the typical error, not tens.
    assert total.median_width_pct < 12.0
    assert total.median_width_pct < 8 * total.median_abs_error_pct
    assert set(fitted.ti_ci_level) == {0.9}


def test_gts_like_series_follows_the_sampling_and_is_seeded():
    hours = np.arange(1, 97) * 0.25
    curve = 200.0 + 40.0 * np.sin((hours - 8.0) / 24.0 * 2 * np.pi)
    a = gts_like_series(np.repeat(curve[None], 4, 0), rng=np.random.default_rng(7))
    b = gts_like_series(np.repeat(curve[None], 4, 0), rng=np.random.default_rng(7))
    pd.testing.assert_frame_equal(a, b)
    kept = a.ltst_h.between(3.9, 6.2) | a.ltst_h.between(9.9, 15.2)
    assert kept.all()  # only sessions the fit windows reach
    first_sol = a[a.sol == 0]
    assert (first_sol.groupby("footprint_id").ltst_h.min() >= 11.0).all()  # nothing before the arrival
    resid = a.brightness_temp_k - a.model_temp_k
    assert 1.3 < resid.std() < 1.9 and (a.uncertainty_short_k == 0.5).all() and (a.uncertainty_long_k == 3.6).all()
    with pytest.raises(InputError, match="rng"):
        gts_like_series(curve[None], rng=7)
