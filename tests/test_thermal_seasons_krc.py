"""Seasonal spin-up against the repository's own KRC set away from Gale (issue 25, item 1):
``tests/data/krc/seasons`` (made with tools/krc, see its README), latitudes -60..+60, flat
and 15-30 degree slopes facing the pole, the equator, east and west, TI 30-2500, six seasons."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from gisslip.thermal.model import ThermalConfig
from gisslip.thermal.validation import krc_set_comparison, load_krc_set, write_krc_report

# its module fixtures are costly: one worker makes them once
pytestmark = pytest.mark.xdist_group("krc_seasons")

SET = Path(__file__).parent / "data" / "krc" / "seasons"
RESULTS = Path(__file__).resolve().parents[1] / "benchmarks" / "results"
SEASONAL = replace(ThermalConfig(), period_s=88_776.0, spinup="seasonal")


@pytest.fixture(scope="module")
def seasons():
    return krc_set_comparison(SET, "seasons", config=SEASONAL)


def test_the_set_is_what_its_readme_says():
    cases, cur = load_krc_set(SET, "seasons")
    assert len(cases) == 2268 and len(cur) == 2268 * 96
    assert sorted(cases.lat_deg.unique()) == [-60, -45, -30, -15, 0, 15, 30, 45, 60]
    assert sorted(cases.ti.unique()) == [30, 50, 100, 200, 400, 1000, 2500]
    assert sorted(cases.ls_deg.unique()) == [30, 90, 150, 200, 270, 330]
    assert set(cases.slope_deg.unique()) == {0, 15, 20, 30}
    assert (cases.frost_variant == "soil").all() and (cases.t_frost == 146).all()


def test_krcs_first_season_starts_at_krcs_own_tequil():
    # KRC's first season starts isothermal at TEQUIL (tlats8.f 623-647). Its test for the
    # small-opacity limit, TAUD.LT .01D0, reads in fixed form as TAUD < 1.0, so every case of the
    # set (TAUD 0.3-0.9) takes QS = TAUD SOLR / pi (641); with AVEH / BETA instead the start
    # was 2.8 K (median) to 35 K under KRC's. KRC reports TEQUIL for the case's own date.
    from gisslip.thermal.model import krc_first_season_start
    from gisslip.thermal.validation import krc_frost_config

    cases = load_krc_set(SET, "seasons")[0]
    one = cases.drop_duplicates(["lat_deg", "ls_deg", "slope_deg", "slope_az_deg"])
    col = {k: one[k].to_numpy() for k in ("albedo", "lat_deg", "ls_deg", "tau", "p_surf_pa", "emissivity",
                                          "slope_deg", "slope_az_deg", "sun_dist_au", "subsolar_lat_deg")}
    t, ta = krc_first_season_start(col["albedo"], lat_deg=col["lat_deg"], ls_deg=col["ls_deg"], tau=col["tau"],
                                   pressure_pa=col["p_surf_pa"], emissivity=col["emissivity"],
                                   slope_deg=col["slope_deg"], slope_azimuth_deg=col["slope_az_deg"],
                                   sun_dist_au=col["sun_dist_au"], subsolar_lat_deg=col["subsolar_lat_deg"],
                                   config=krc_frost_config("soil", SEASONAL))
    diff = t - one.t_equil_start.to_numpy()
    assert len(diff) == 324 and np.abs(diff).max() < 0.002  # KRC's print has 3 decimals
    # at least the frost point (polar night: 10 of these) and most far above it
    assert (t >= 146.0).all() and (t > 146.5).sum() > 300 and np.isfinite(ta).all()


def test_seasonal_mode_matches_krc_on_every_frost_free_case_to_45_degrees(seasons):
    c = seasons.cases
    write_krc_report(seasons, RESULTS, name="krc_seasons_comparison", what="cases, -60..+60, seasonal mode")
    sel = ((c.frost_flag == 0) & (c.lat_deg.abs() <= 45)).to_numpy()
    assert sel.sum() >= 1400
    assert c.rms_k[sel].max() < 0.5
    assert c.window_max_abs_k[sel].max() < 0.75
    # no seasonal bias left: the mean offset per latitude and season stays within 0.25 K
    assert c[sel].groupby(["lat_deg", "ls_deg"]).mean_k.mean().abs().max() < 0.25


def test_a_seasonal_cap_is_carried_into_the_output_sol(seasons):
    # KRC carries its CO2 cap from season to season: under it Ts is 146 K all sol. Cases whose
    # seasons meet frost run KRC's own season loop on the diurnal kernel (model._frost_seasons);
    # before, the periodic diurnal solve lost the cap (up to 69 K RMS: ss60, Ls 200, TI 30-400,
    # flat), and the sol-mean seasons' cap ended too early (21 caps over 0.5 K, up to 60 K).
    c = seasons.cases
    cases = load_krc_set(SET, "seasons")[0]
    capped = (cases.ts_max <= 146.0 + 1e-6).to_numpy()
    assert capped.sum() == 230
    assert c.rms_k[capped].max() < 0.01
    flat = capped & (cases.case_id.str.startswith("ss60_ls200") & (cases.slope_deg == 0) & (cases.ti <= 400)).to_numpy()
    assert flat.sum() == 5 and c.rms_k[flat].max() < 0.01


def test_seasons_that_meet_frost_follow_krcs_season_loop(seasons):
    # Frost that forms by night and goes by day (its latent heat, the surface held at the
    # frost point each night) sets the seasonal memory where the seasons meet frost; the
    # sol-mean seasons cannot hold it. With KRC's loop on the diurnal kernel: frost-free +-60
    # 33 -> 4 cases over 0.5 K (worst 6.0 -> 0.91 K), frost within the sol 148 -> 24; with KRC's
    # own first season and its frost-step heat losses (issue 25): 3 (0.81 K) and 16; with KRC's
    # first-season QS, its frosted midnight surface, its scale height and its CO2 partial
    # pressure: 1 (0.52 K) and 12; with the deck's elevation behind the seasons' pressures and
    # the 22 K margin: 0 (0.22 K) and 11.
    c = seasons.cases
    cases = load_krc_set(SET, "seasons")[0]
    capped = (cases.ts_max <= 146.0 + 1e-6).to_numpy()
    free60 = ((c.frost_flag == 0) & (c.lat_deg.abs() == 60)).to_numpy()
    assert free60.sum() == 261 and c.rms_k[free60].max() < 0.3
    part = (c.frost_flag != 0).to_numpy() & ~capped
    assert part.sum() == 195 and (c.rms_k[part] > 0.5).sum() <= 11 and c.rms_k[part].median() < 0.11
    ti2500 = part & (c.ti == 2500).to_numpy()
    # was 11, 2.40 K; now 2, 0.60-0.72 K (docs/thermal.md: a season test that stops at another sol)
    assert (c.rms_k[ti2500] > 0.5).sum() <= 2 and c.rms_k[ti2500].max() < 0.75
    assert (c.rms_k > 0.5).sum() <= 11 and c.rms_k.max() < 3.5


def _ti_errors(tmp_path, keep=lambda lat, ls: True):
    """|fitted / KRC TI - 1| and the latitude of each flat frost-free solstice case of the set
    whose (latitude, Ls) ``keep`` takes: TI 30-2500 from KRC's own curves (all 96 samples, TI and
    albedo free, the default table grid; the pipeline's 32 x 12 is 10 % off at TI 30 at +-45).
    The profile estimate (fit._profile_estimate) follows the misfit valley that the joint 3x3
    quadratic fell off (it returned a grid node, up to 26 % off at TI 30-100 in polar summer)."""
    from gisslip.thermal.fit import fit_table
    from gisslip.thermal.table import SiteConditions, build_table
    from gisslip.thermal.validation import krc_frost_config

    cases, cur = load_krc_set(SET, "seasons")
    ts = cur.ts_k.to_numpy().reshape(-1, 96)
    hours = cur.hour_ltst.to_numpy()[:96]
    cfg = krc_frost_config("soil", SEASONAL)
    sel = ((cases.slope_deg == 0) & (cases.frost_flag == 0) & cases.ls_deg.isin([90, 270])).to_numpy()
    errs, lats = [], []
    for (lat, ls), idx in cases[sel].groupby(["lat_deg", "ls_deg"]).groups.items():
        if not keep(lat, ls):
            continue
        c = cases.loc[idx[0]]
        site = SiteConditions(lat_deg=c.lat_deg, ls_deg=c.ls_deg, tau=c.tau, pressure_pa=c.p_surf_pa,
                              emissivity=c.emissivity, sun_dist_au=c.sun_dist_au,
                              subsolar_lat_deg=c.subsolar_lat_deg)
        table = build_table(site, config=cfg, cache_dir=tmp_path)
        fit = fit_table(table, hours, ts[np.asarray(idx)], warn=False)
        errs.append(fit.ti / cases.ti[idx].to_numpy() - 1.0)
        lats.append(np.full(len(idx), lat))
    return np.abs(np.concatenate(errs)), np.concatenate(lats)


@pytest.mark.slow
def test_ti_recovered_from_krc_seasonal_curves_at_low_latitudes(tmp_path):
    # Issue 25 item 3 in the suite: the tables of |lat| <= 30 (1-8 s each; a table of a frosty
    # site runs KRC's season loop on most of its 1,920 curves, 20-60 s each: every latitude is
    # the krc_full test below)
    err, lat = _ti_errors(tmp_path, keep=lambda lat, ls: abs(lat) <= 30)
    assert err.size >= 50 and set(lat) == {-30, -15, 0, 15, 30}
    assert err.max() < 0.05


@pytest.mark.krc_full
@pytest.mark.timeout(1800)
def test_ti_recovered_from_krc_seasonal_curves_at_every_latitude(tmp_path):
    # Issue 25 item 3 whole: ``pytest -m krc_full tests/test_thermal_seasons_krc.py`` (about
    # 5 minutes of CPU; not in ``make test``, whose budget it would take a third of)
    err, lat = _ti_errors(tmp_path)
    assert err.size >= 90 and set(lat) == {-60, -45, -30, -15, 0, 15, 30, 45, 60}
    assert err[np.abs(lat) <= 45].max() < 0.05
    # at +-60 in polar summer the TI 30 curves are within 0.04 K of KRC's, yet TI is 6.6 % off:
    # the diurnal curve there hardly depends on TI
    assert err.max() < 0.07


def _frost_winters(sel=lambda c: c.ti == 2500):
    """KRC's TI-2500 frost winters at +-60 (+60 Ls 270 and 330, -60 Ls 90-200: snow at the end
    of every sol) against gisslip's seasonal mode; the per-case table."""
    from gisslip.thermal.validation import _compare, krc_frost_config

    cases, cur = load_krc_set(SET, "seasons")
    keep = (sel(cases) & (cases.lat_deg.abs() == 60) & (cases.frost_flag != 0)).to_numpy()
    c = cases[keep].reset_index(drop=True)
    return _compare(c, cur[np.repeat(keep, 96)].reset_index(drop=True), krc_frost_config("soil", SEASONAL)).cases


def test_frost_winters_at_ti_2500_follow_krcs_frost_step_losses(monkeypatch):
    # KRC's explicit step loses ground heat at a frost jump: snow at the end of a sol sets bare
    # ground to the frost point and the next step draws the first layer's heat across the
    # jump, heat no surface balance receives (at TI 2500 and a 12 K jump 0.46 MJ m^-2 a sol),
    # and the energy beyond the frost at frost-out is dropped (tday8.f 668-711, 775, 879).
    # gisslip's seasonal KRC loop copies both for KRC's step (docs/thermal.md, *Seasons*).
    from gisslip.thermal import model

    t = _frost_winters()
    assert len(t) == 16
    # measured 15 of 16 <= 0.58 K, median 0.15 K; was 2.40 K. The one over (+60 Ls 270, 30 deg
    # pole-facing, 0.71 K) ends its last season after other sols than KRC's 15: KRC's season
    # test stops on a 0.2 % change of the midnight RMS change, which the two codes cross apart
    assert (t.rms_k < 0.65).sum() >= 15 and t.rms_k.max() < 0.75 and t.rms_k.median() < 0.2
    monkeypatch.setattr(model, "KRC_FROST_STEP_LOSSES", False)
    assert _frost_winters().mean_k.max() > 2.0  # gisslip conserves energy: warm by up to 3.3 K


def test_the_krc_loop_does_not_depend_on_the_steps_of_its_memory_seasons(monkeypatch):
    # The seasons before the output carry only the memory, at 1/KRC_COARSE of the steps. Before
    # issue 25's fix these cases ran 2.5 K (COARSE 2) to -1.4 K (COARSE 8) from KRC: the energy
    # beyond the frost at frost-out grew with the step, and Crank-Nicolson rang at long steps.
    from gisslip.thermal import model

    sel = lambda c: (c.ti == 2500) & (c.ls_deg == 270) & (c.lat_deg == 60)  # noqa: E731
    runs = []
    for coarse in (2, 8):
        monkeypatch.setattr(model, "KRC_COARSE", coarse)
        runs.append(_frost_winters(sel))
    # where the last season runs as many sols (KRC's season test, a threshold) at both steps
    same = runs[0].n_sols.to_numpy() == runs[1].n_sols.to_numpy()
    diff = np.abs(runs[0].mean_k.to_numpy() - runs[1].mean_k.to_numpy())
    # measured: all six run as many sols at both and move by at most 0.20 K (0.09 K before KRC's
    # scale height and CO2 partial pressure); a case whose last season stops at another sol
    # (KRC's season test, a threshold) can be 1 K apart, as the 30 deg pole-facing one once was
    assert len(diff) == 6 and same.sum() >= 5 and diff[same].max() < 0.25


def test_a_first_season_longer_than_a_season_is_capped_at_its_sols(monkeypatch):
    # KRC's N3 is at most the sols of a season (tday8.f 120): 16 of 16.7. Asking for 40 once
    # extrapolated each season by a negative count of sols (EPRED8 then 1/r^24) to NaN.
    from gisslip.thermal import model

    sel = lambda c: (c.ti == 2500) & (c.ls_deg == 270) & (c.lat_deg == 60) & (c.slope_deg == 0)  # noqa: E731
    monkeypatch.setattr(model, "KRC_FIRST_SEASON_SOLS", 40)
    long = _frost_winters(sel)
    monkeypatch.setattr(model, "KRC_FIRST_SEASON_SOLS", 16)
    assert np.isfinite(long.model_max_k).all()
    assert np.allclose(long.mean_k, _frost_winters(sel).mean_k, atol=1e-9)
