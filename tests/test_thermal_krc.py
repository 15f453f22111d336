"""The thermal model against every KRC reference file: seasons, CO2 frost, polar night and day,
seasonal pressure, and the frost flags of the fits (issue 17).

The reference files are in the repository (tests/data/krc, see SOURCE.md there).
"""

from __future__ import annotations

import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from gisslip.errors import FitWarning, FrostWarning, InputError
from gisslip.thermal import ThermalConfig, diurnal_temperature, fit_ti, orbit, solve_diurnal
from gisslip.thermal import atmosphere as atm
from gisslip.thermal.frost import FrostConfig, atmosphere_saturation_k, frost_point_k
from gisslip.thermal.model import krc_season_pressure
from gisslip.thermal.validation import (
    _at_krc_hours,
    krc_comparison,
    krc_frost_comparison,
    load_krc_frost,
    write_krc_report,
)

# its module fixtures are costly: one worker makes them once
pytestmark = pytest.mark.xdist_group("krc_gale")

DATA = Path(__file__).resolve().parent / "data"
KRC = DATA / "krc"
FROST = KRC / "frost"
RESULTS = Path(__file__).resolve().parents[1] / "benchmarks" / "results"
KRC_SOL = replace(ThermalConfig(), period_s=88_776.0)
SEASONAL = replace(KRC_SOL, spinup="seasonal")


@pytest.fixture(scope="module")
def seasonal():
    return krc_comparison(KRC, curves="primary", config=SEASONAL)


@pytest.fixture(scope="module")
def frost():
    return krc_frost_comparison(FROST)


# --- the data are in the repository -----------------------------------------------------------

def test_reference_data_are_in_the_repository_and_small():
    names = ["krc_gale_cases", "krc_gale_curves", "krc_gale_curves_fine", "krc_gale_curves_fixedls",
             "krc_gale_atm_fluxes", "frost/krc_frost_cases", "frost/krc_frost_curves",
             "frost/krc_frost_amount"]
    for n in names:
        assert (KRC / f"{n}.csv.xz").is_file(), n
    assert (KRC / "SOURCE.md").is_file() and (FROST / "README.md").is_file()
    total = sum(p.stat().st_size for p in DATA.rglob("*") if p.is_file())
    assert total <= 20e6, total


# --- seasonal mode ------------------------------------------------------------------------------

def test_seasonal_mode_matches_krc_seasonal_curves_on_all_720_cases(seasonal):
    c = seasonal.cases
    write_krc_report(seasonal, RESULTS, name="krc_seasonal_comparison", what="Gale cases, seasonal mode")
    assert len(c) == 720 and c.converged.all()
    assert c.rms_k.max() <= 0.5, c.loc[c.rms_k.idxmax()].to_dict()
    assert c.window_max_abs_k.max() <= 0.75, c.loc[c.window_max_abs_k.idxmax()].to_dict()
    # Measured: worst RMS 0.24 K, worst window |diff| 0.23 K (fixed-Ls mode: 2.7 K RMS at TI 1000).
    assert c.rms_k.max() < 0.3 and c.window_max_abs_k.max() < 0.3


def test_seasonal_memory_is_the_offset_between_krc_seasonal_and_fixed_ls(seasonal):
    fixed = krc_comparison(KRC, curves="primary", config=KRC_SOL).cases
    high = (seasonal.cases.ti >= 700).to_numpy()
    # The fixed-Ls periodic state misses KRC's seasonal memory by up to 2.7 K RMS at TI >= 700.
    assert fixed.rms_k[high].max() > 2.0
    assert seasonal.cases.rms_k[high].max() < 0.3


def test_seasonal_mode_is_within_krc_numerics_of_its_converged_run():
    comp = krc_comparison(KRC, curves="fine", config=SEASONAL)
    # KRC's own primary run differs from this converged one by up to 0.38 K RMS at TI 25.
    assert comp.cases.rms_k.max() < 0.5
    assert comp.cases.window_max_abs_k.max() < 0.35


def test_seasonal_atmosphere_matches_krc_seasonal_fluxes(seasonal):
    f = pd.read_csv(KRC / "krc_gale_atm_fluxes.csv.xz")
    ta = f.tatm_k.to_numpy().reshape(-1, 96)
    ir = f.down_ir_wm2.to_numpy().reshape(-1, 96)
    sun = f.down_solar_wm2.to_numpy().reshape(-1, 96)
    assert np.abs(_at_krc_hours(seasonal.solution.ta_k) - ta).max() < 0.3
    assert np.abs(_at_krc_hours(seasonal.solution.down_ir_wm2) - ir).max() < 0.4
    assert np.abs(_at_krc_hours(seasonal.solution.solar_surface_wm2) - sun).max() < 0.02


def test_seasonal_flag_and_config_give_the_same_curves():
    kw = dict(lat_deg=-4.6, ls_deg=240.0, tau=0.5, pressure_pa=800.0, hours=[5.0, 13.0])
    a = diurnal_temperature([300.0, 1200.0], 0.2, seasonal=True, **kw)
    b = diurnal_temperature([300.0, 1200.0], 0.2, config=replace(ThermalConfig(), spinup="seasonal"), **kw)
    c = diurnal_temperature([300.0, 1200.0], 0.2, **kw)
    assert np.array_equal(a, b)
    assert np.abs(a - c).max() > 0.5  # the ground remembers the southern summer


def test_config_rejects_unknown_spinup():
    with pytest.raises(InputError, match="spinup"):
        ThermalConfig(spinup="annual")


# --- CO2 frost ----------------------------------------------------------------------------------

def test_frost_soil_variant_matches_krc(frost):
    c = frost.cases
    write_krc_report(frost, RESULTS, name="krc_frost_comparison", what="frost cases (both variants)")
    soil = c[c.frost_variant == "soil"]
    assert len(soil) == 144 and soil.converged.all()
    # 143 of 144 within 1.5 K RMS; the one above (s45 Ls 60 TI 80 A 0.25) has two periodic
    # states and the default spin-up reaches the one whose frost is gone a step before KRC's
    # (test_frost_periodic_state_depends_on_the_start below), so one sample at 11:45 is 19 K off.
    assert (soil.rms_k <= 1.5).sum() >= 143
    assert soil.rms_k.max() < 2.0
    assert soil.rms_k.median() < 0.05


@pytest.mark.parametrize("name, which", [("krc_seasonal_comparison", "seasonal"), ("krc_frost_comparison", "frost"),
                                         ("krc_frost_comparison_krc_spinup", "frost_krc_path")])
def test_the_docs_tables_are_this_runs(name, which, request):
    # docs/thermal.md quotes docs/results/<name>.csv (and its plots), copied from a run of
    # benchmarks/bench_thermal.py: they must be what the model gives now (to the CSV's 4 decimals).
    comp = request.getfixturevalue(which)
    docs = pd.read_csv(Path(__file__).resolve().parents[1] / "docs" / "results" / f"{name}.csv")
    now = comp.cases.reset_index(drop=True)
    assert list(docs.case_id) == list(now.case_id)
    for col in ("rms_k", "max_abs_k", "window_max_abs_k", "mean_k", "model_min_k", "model_max_k"):
        assert np.abs(docs[col].to_numpy() - now[col].to_numpy()).max() <= 1.5e-4, col


def test_frost_default_variant_matches_krc_where_frost_forms_after_the_season_starts(frost):
    c = frost.cases
    d = c[c.frost_variant == "def"]
    later = d[d.frost_at_start == 0]
    assert len(later) >= 2 and later.rms_k.max() <= 1.5
    # Where KRC's season began frosted and its bare ground keeps the 0.65 frost albedo all
    # season, gisslip (soil albedo once the frost is gone) is warmer by day, as documented.
    quirk = d[(d.frost_albedo_all_sol == 1) & (d.frost_all_sol == 0)]
    assert len(quirk) >= 20
    assert (quirk.model_max_k - quirk.krc_max_k).median() > 5.0
    plain = d[d.frost_albedo_all_sol == 0]
    assert plain.rms_k.max() < 0.5


def test_frost_periodic_state_depends_on_the_start(frost):
    # KRC's rule (copied; tday8.f, the frost branch: EFROST <= 0 resets to bare ground with
    # Ts left at the frost point): the step in which the last frost sublimates stays at the
    # frost point and the rest of that step's energy is lost. A case whose frost runs out near
    # a step boundary then has two periodic states, one step apart in frost-out time. Which one
    # a spin-up reaches depends on where it starts; KRC's own (80 extrapolated seasons, the
    # pressure moving with the date) picks either. From the frost point gisslip reaches the
    # other state of the same model.
    cold = krc_frost_comparison(FROST, config=replace(KRC_SOL, max_sols=300,
                                                      frost=replace(KRC_SOL.frost, start="frost-point")))
    c, k = frost.cases, cold.cases
    assert c.converged.all() and k.converged.all()
    assert np.array_equal(frost.frost_kg_m2[~c.model_frosted], cold.frost_kg_m2[~c.model_frosted])
    rms = dict(zip(c.case_id, zip(c.rms_k, k.rms_k, strict=True), strict=True))
    s45, n50 = ("fr_s45_ls060_ti0080_a0.25_tau0.30_s00az000_e1.00_afsoil",
                "fr_n50_ls300_ti0080_a0.15_tau0.30_s00az000_e1.00_afsoil")
    assert rms[s45][0] > 1.5 and rms[s45][1] < 0.1  # KRC is in the state reached from the cold side
    assert rms[n50][0] < 0.3 and rms[n50][1] > 1.5  # and here in the one reached from the warm side
    i = int(np.flatnonzero(c.case_id == s45)[0])
    noon = 46  # 11:30, the last KRC sample with frost before it runs out at 11:45
    assert frost.frost_kg_m2[i, noon] < 0.115 < cold.frost_kg_m2[i, noon]
    soil = (c.frost_variant == "soil").to_numpy()
    assert (c.rms_k[soil] <= 1.5).sum() == (k.rms_k[soil] <= 1.5).sum() == 143


S45 = "fr_s45_ls060_ti0080_a0.25_tau0.30_s00az000_e1.00_afsoil"
N50 = "fr_n50_ls300_ti0080_a0.15_tau0.30_s00az000_e1.00_afsoil"


@pytest.fixture(scope="module")
def frost_krc_path():
    return krc_frost_comparison(FROST, config=replace(KRC_SOL, frost=replace(KRC_SOL.frost, start="krc")))


def test_frost_krc_spinup_follows_krcs_season_loop(frost, frost_krc_path):
    # FrostConfig(start="krc") runs KRC's own fixed-Ls path (tseas8.f, tlats8.f, epred8.f):
    # 80 seasons of 17.17 days whose pressure follows the Viking-Lander curve of each
    # season's date, each to KRC's season test (3 sols when nothing moves) and extrapolated to
    # the season's end, the last season's last sol the output. It fits the frost set better
    # than the default start, except for the one soil case, which it also leaves in the
    # warm-side state (next test).
    write_krc_report(frost_krc_path, RESULTS, name="krc_frost_comparison_krc_spinup",
                     what="frost cases, KRC's fixed-Ls path")
    c, k = frost.cases, frost_krc_path.cases
    soil = (k.frost_variant == "soil").to_numpy()
    rms = dict(zip(k.case_id, k.rms_k, strict=True))
    assert rms[N50] < 0.3 and rms[S45] > 1.5
    others = soil & (k.case_id != S45).to_numpy()
    assert k.rms_k[others].max() < 0.6 < 1.0 < c.rms_k[others].max()
    assert k.rms_k[soil].mean() < c.rms_k[soil].mean()
    assert (k.rms_k[soil] <= 1.5).sum() == 143 and k.rms_k[soil].median() < 0.05
    later = k[(k.frost_variant == "def") & (k.frost_at_start == 0)]
    assert later.rms_k.max() <= 1.5
    assert frost_krc_path.model.min() >= 146.0 - 1e-9
    # Like KRC's, the output sol is the third of a season whose pressure moved: frost-free
    # cases are near, not at, the periodic state of the default spin-up.
    free = ~c.model_frosted.to_numpy()
    assert np.abs(c.rms_k[free].to_numpy() - k.rms_k[free].to_numpy()).max() < 0.2


def test_frost_s45_case_flips_only_below_the_lowest_pressure_of_krcs_last_year():
    # Along KRC's path the s45 Ls 60 case's pressure runs 468-619 Pa (KRC's VLPRES by date).
    # gisslip's warm-side state at 11:30 holds 0.115 kg m-2 of frost or less and goes over
    # to the cold side (frost into the 11:45 step) only below ~548 Pa, which the last Mars
    # year of the path (after the 619 Pa maximum that ends the cold state) does not reach:
    # its minimum is 553.8 Pa, where the warm state is 0.002 kg m-2 (0.14 % of the night's
    # frost) short of the flip. KRC ends on the cold side, so its path crosses that margin.
    p = krc_season_pressure(60.0, 569.396)
    assert p[-1] == pytest.approx(569.396) and p.min() == pytest.approx(468.2, abs=0.1)
    last_year = p[-40:]
    after_max = last_year[int(last_year.argmax()) + 1:]
    assert last_year.max() == pytest.approx(618.6, abs=0.1)
    assert after_max.min() == pytest.approx(553.8, abs=0.1)
    assert after_max[int(after_max.argmin()):].max() < 575.0  # and back up to 571 Pa only
    cases, _ = load_krc_frost(FROST)
    c = cases[cases.case_id == S45].iloc[0]
    pressures = np.array([545.0, 553.8, 569.396])
    sol = solve_diurnal(c.ti, c.albedo, lat_deg=c.lat_deg, ls_deg=c.ls_deg, tau=c.tau, pressure_pa=pressures,
                        sun_dist_au=c.sun_dist_au, subsolar_lat_deg=c.subsolar_lat_deg,
                        config=replace(KRC_SOL, frost=replace(KRC_SOL.frost, frost_point_k=146.0, albedo=None,
                                                              emissivity=None)))
    at_1130 = _at_krc_hours(sol.frost_kg_m2)[:, 46]
    at_1145 = _at_krc_hours(sol.ts_k)[:, 47]
    assert at_1145[0] == 146.0 and at_1145[1] > 160.0 and at_1145[2] > 160.0
    assert 0.110 < at_1130[1] < 0.115 and at_1130[2] < at_1130[1]


def test_krc_season_loop_in_seasonal_mode_moves_the_sun():
    # FrostConfig(start="krc") in seasonal mode: KRC's loop with the Sun moving through the
    # 80 seasons (what cases whose seasons meet frost take, model._frost_seasons). At Gale
    # (no frost) it agrees with the sol-mean seasons to 0.1 K, and both carry the memory a
    # fixed-Sun run does not (autumn, TI 1000: the ground gives up summer's heat).
    kw = dict(lat_deg=-4.6, ls_deg=30.0, hours=np.arange(0.0, 24.0, 1.0), tau=0.5, pressure_pa=750.0)
    ti = np.array([100.0, 1000.0])
    sol_mean = diurnal_temperature(ti, 0.25, config=SEASONAL, **kw)
    loop = diurnal_temperature(ti, 0.25, config=replace(SEASONAL, frost=FrostConfig(start="krc")), **kw)
    with pytest.warns(FitWarning, match="periodic state"):  # a fixed-Ls KRC season's sol is not periodic
        fixed_sun = diurnal_temperature(ti, 0.25, config=replace(KRC_SOL, frost=FrostConfig(start="krc")), **kw)
    rms = lambda a, b: np.sqrt(np.mean((a - b) ** 2, axis=-1))  # noqa: E731
    assert rms(loop, sol_mean).max() < 0.1  # measured 0.012 and 0.040 K
    assert rms(loop, fixed_sun)[1] > 1.0


def test_frost_config_rejects_an_unknown_start():
    with pytest.raises(InputError, match="start"):
        FrostConfig(start="warm")


def test_surface_never_goes_below_the_frost_point_and_frost_agrees_with_krc(frost):
    cases, _ = load_krc_frost(FROST)
    assert frost.model.min() >= 146.0 - 1e-9
    # Frost on the ground in the output sol: gisslip and KRC agree on all but the near-flip cases.
    agree = frost.cases.model_frosted.to_numpy() == (cases.frost_any.to_numpy() == 1)
    assert agree.mean() > 0.97


def test_diurnal_frost_amount_matches_krc(frost):
    cases, _ = load_krc_frost(FROST)
    amount = pd.read_csv(FROST / "krc_frost_amount.csv.xz").frost_kg_m2.to_numpy().reshape(-1, 96)
    # Frost that comes and goes within the sol (a periodic amount; lasting frost grows with
    # the length of any fixed-Ls spin-up and has no periodic value).
    ours_all_sol = (frost.frost_kg_m2 > 0).all(axis=1)
    # KRC's season-long frost albedo (default variant, season begun frosted) makes more frost
    # by day than gisslip's convention; those cases are compared in the docs, not here.
    sel = ((cases.frost_any == 1) & (cases.frost_all_sol == 0)
           & (cases.frost_albedo_all_sol == 0)).to_numpy() & ~ours_all_sol
    # Near-flip cases: KRC's frost leaves for under 2 h of the sol, gisslip's stays (8 of 288).
    flip = ours_all_sol & (cases.frost_all_sol == 0).to_numpy()
    assert flip.sum() <= 8 and (cases.frost_hours[flip] >= 22.0).all()
    model_max = frost.frost_kg_m2[sel].max(axis=1)
    krc_max = amount[sel].max(axis=1)
    assert sel.sum() >= 30
    # Peak night frost (0.1-2 kg m-2) within 10 % or 0.06 kg m-2 (median 1 %).
    err = np.abs(model_max - krc_max)
    assert np.all(err <= np.maximum(0.10 * krc_max, 0.06)), (err.max(), krc_max[err.argmax()])
    assert np.median(err / krc_max) < 0.02


@pytest.mark.parametrize("lat, ls", [(-70.0, 105.0), (-90.0, 90.0), (85.0, 270.0), (90.0, 90.0),
                                     (-85.0, 270.0), (60.0, 300.0)])
@pytest.mark.parametrize("seasonal_mode", [False, True])
def test_polar_night_and_day_give_finite_converged_temperatures(lat, ls, seasonal_mode):
    sol = solve_diurnal([30.0, 300.0, 2000.0], 0.25, lat_deg=lat, ls_deg=ls, tau=0.5, elevation_m=0.0,
                        seasonal=seasonal_mode)
    assert np.isfinite(sol.ts_k).all() and sol.converged.all()
    t_frost = float(frost_point_k(atm.seasonal_pressure(0.0, ls)))
    assert sol.ts_k.min() >= t_frost - 1e-9
    dec = float(orbit.subsolar_latitude_deg(ls))
    if abs(lat) > 90.0 - abs(dec) and np.sign(lat) != np.sign(dec):
        # Polar night: held at the frost point all sol, frost growing.
        assert np.allclose(sol.ts_k, t_frost) and np.all(sol.frost_kg_m2[:, -1] > sol.frost_kg_m2[:, 0])


@pytest.mark.parametrize("seasonal_mode", [False, True])
def test_every_latitude_and_season_is_finite_and_converged(seasonal_mode):
    lat = np.arange(-90.0, 91.0, 15.0)[:, None, None]
    ls = np.arange(0.0, 360.0, 30.0)[None, :, None]
    sol = solve_diurnal(np.array([25.0, 400.0, 2500.0]), 0.2, lat_deg=lat, ls_deg=ls, tau=0.5,
                        elevation_m=-2000.0, slope_deg=20.0, slope_azimuth_deg=180.0, seasonal=seasonal_mode)
    assert sol.ts_k.shape == (13, 12, 3, 384)
    assert np.isfinite(sol.ts_k).all() and sol.converged.all()
    assert (sol.ts_k >= sol.frost_point_k[..., None] - 1e-9).all() and sol.ts_k.max() < 350.0


def test_polar_day_without_frost_is_warmer_than_the_frost_point():
    sol = solve_diurnal(200.0, 0.25, lat_deg=89.0, ls_deg=90.0, tau=0.3, pressure_pa=600.0)
    assert sol.converged and not sol.frosted and sol.ts_k.min() > 200.0


def test_frost_off_gives_exactly_the_same_gale_curves():
    # No Gale case reaches the frost point: switching frost off must not change one bit.
    cfg = replace(KRC_SOL, frost=FrostConfig(enabled=False))
    a = krc_comparison(KRC, config=cfg).model
    b = krc_comparison(KRC).model
    assert np.array_equal(a, b)


def test_frost_point_and_atmosphere_saturation_follow_krc():
    cases, _ = load_krc_frost(FROST)
    assert np.abs(atmosphere_saturation_k(cases.p_surf_pa) - cases.t_atm_sat).max() < 0.1
    # README section 6: s60 at 422-495 Pa gives 144.8-146.0 K.
    assert frost_point_k(422.0) == pytest.approx(144.85, abs=0.1)
    assert frost_point_k(495.0) == pytest.approx(145.95, abs=0.1)


def test_frost_config_rejects_bad_values():
    with pytest.raises(InputError, match="emissivity"):
        FrostConfig(emissivity=0.0)
    with pytest.raises(InputError, match="frost_point_k"):
        FrostConfig(frost_point_k=10.0)


# --- seasonal pressure --------------------------------------------------------------------------

def test_viking_pressure_curve_matches_krc_at_every_reference_date():
    c = pd.concat([pd.read_csv(KRC / "krc_gale_cases.csv.xz"), pd.read_csv(FROST / "krc_frost_cases.csv.xz")])
    c = c.drop_duplicates("ls_deg")
    assert len(c) >= 9
    assert np.abs(546.0 * atm.viking_pressure_factor(c.ls_deg) - c.p0_ref_pa).max() < 0.3


def test_elevation_without_pressure_follows_the_seasons():
    p = atm.seasonal_pressure(-2000.0, np.array([30.0, 200.0, 280.0]))
    assert p.min() < 645 < 700 < p.max()  # the annual mean would give 664 Pa every season
    kw = dict(lat_deg=-30.0, hours=[5.0], elevation_m=-2000.0)
    t = [diurnal_temperature(300.0, 0.2, ls_deg=ls, **kw) for ls in (200.0, 280.0)]
    t_p = [diurnal_temperature(300.0, 0.2, ls_deg=ls, pressure_pa=float(atm.seasonal_pressure(-2000.0, ls)),
                               lat_deg=-30.0, hours=[5.0]) for ls in (200.0, 280.0)]
    assert np.allclose(t, t_p)


# --- fits say so --------------------------------------------------------------------------------

def _krc_frost_curve(case_id):
    cases, cur = load_krc_frost(FROST)
    c = cases[cases.case_id == case_id].iloc[0]
    r = cur[cur.case_id == case_id]
    return c, r.hour_ltst.to_numpy(), r.ts_k.to_numpy()


def test_fit_ti_on_a_frosted_krc_curve_is_flagged_frost():
    c, h, t = _krc_frost_curve("fr_s45_ls090_ti0030_a0.15_tau0.30_s00az000_e1.00_afsoil")
    win = ((h >= 4) & (h <= 6)) | ((h >= 11) & (h <= 14))
    with pytest.warns(FrostWarning, match="frost point"):
        fit = fit_ti(h[win], t[win], lat_deg=c.lat_deg, ls_deg=c.ls_deg, tau=c.tau, pressure_pa=c.p_surf_pa,
                     cache_dir=False)
    assert "frost" in fit.flags.split(",")
    assert issubclass(FrostWarning, FitWarning)


def test_fit_ti_on_a_frost_free_curve_has_no_frost_flag():
    h = np.arange(16, 57) / 4.0
    kw = dict(lat_deg=-4.6, ls_deg=150.0, tau=0.5, pressure_pa=750.0)
    t = diurnal_temperature(300.0, 0.2, hours=h, **kw)
    with warnings.catch_warnings():
        warnings.simplefilter("error", FrostWarning)
        fit = fit_ti(h, t, cache_dir=False, **kw)
    assert "frost" not in fit.flags


def test_gts_pipeline_flags_the_frosted_footprint_only():
    from gisslip.thermal.gts import fit_footprints
    from gisslip.thermal.simulate import simulate_gts_series

    rng = np.random.default_rng(3)
    sites = pd.DataFrame({"footprint_id": [1, 2], "lat_deg": [-45.0, -4.6], "ls_deg": [90.0, 150.0],
                          "tau": [0.3, 0.5], "pressure_pa": [536.0, 750.0]})
    parts = [simulate_gts_series(40.0, 0.15, lat_deg=-45.0, ls_deg=90.0, tau=0.3, pressure_pa=536.0, rng=rng,
                                 footprint_id=[1], cadence_h=0.25),
             simulate_gts_series(300.0, 0.2, lat_deg=-4.6, ls_deg=150.0, tau=0.5, pressure_pa=750.0, rng=rng,
                                 footprint_id=[2], cadence_h=0.25)]
    series = pd.concat(parts, ignore_index=True)
    with pytest.warns(FrostWarning):
        out = fit_footprints(sites, series)
    flags = dict(zip(out.footprint_id, out.fit_flags, strict=True))
    assert "frost" in str(flags[1]).split(",") and "frost" not in str(flags[2])


def test_rems_fit_flags_sols_at_the_frost_point():
    from gisslip.thermal.rems import fit_extremes

    p = np.array([750.0, 536.0])
    t_f = float(frost_point_k(536.0))
    with pytest.warns(FrostWarning):
        out = fit_extremes([270.0, 200.0], [185.0, t_f + 0.3], lat_deg=[-4.6, -45.0], ls_deg=[150.0, 90.0],
                           pressure_pa=p, max_iter=4)
    assert "frost" not in out.fit_flags[0] and "frost" in out.fit_flags[1].split(",")


def test_rems_ti_command_flags_frost_and_runs_seasonal(tmp_path, capsys):
    from gisslip.cli import main

    # Three sols in the REMS daily format: two ordinary ones and one whose minimum is at the
    # frost point of its pressure (146.5 K at 536 Pa).
    src = tmp_path / "rems.csv"
    src.write_text(
        "earth_date_time,mars_date_time,sol_number,max_ground_temp(°C),min_ground_temp(°C),"
        "max_air_temp(°C),min_air_temp(°C),mean_pressure(Pa),sunrise,sunset,UV_Radiation,weather\n"
        "Earth  2012-08-16 UTC,Mars  Month 6 - LS 155°,10,-2,-84,0,-75,739,05:30,17:22,4,Sunny\n"
        "Earth  2012-08-17 UTC,Mars  Month 6 - LS 155°,11,-4,-83,0,-75,740,05:30,17:22,4,Sunny\n"
        "Earth  2012-08-18 UTC,Mars  Month 6 - LS 156°,12,-30,-126.5,0,-75,536,05:30,17:22,4,Sunny\n",
        encoding="utf-8")
    assert main(["rems-ti", str(src), "-o", str(tmp_path / "out"), "--seasonal"]) == 0
    out = capsys.readouterr()
    assert "1 of them at the CO2 frost point" in out.out
    assert "warning: 1 of 3 daily fits touch the CO2 frost point" in out.err  # the FrostWarning
    res = pd.read_csv(tmp_path / "out" / "rems_ti.csv", keep_default_na=False)
    flags = dict(zip(res.sol, res.fit_flags, strict=True))
    assert "frost" in flags[12].split(",") and "frost" not in flags[10] and "frost" not in flags[11]


def test_seasonal_lookup_tables_recover_ti_from_krc_seasonal_curves():
    from gisslip.thermal import TableGrid
    from gisslip.thermal.validation import load_krc

    cases, cur = load_krc(KRC, "primary")
    pick = cases[(cases.tau == 0.3) & (cases.emissivity == 1.0) & (cases.albedo == 0.25)
                 & cases.ti.isin([450, 1000])]
    grid = TableGrid(n_ti=40, n_albedo=16, albedo_min=0.05, albedo_max=0.5)
    err = {"fixed-ls": [], "seasonal": []}
    for _, c in pick.iterrows():
        r = cur[cur.case_id == c.case_id]
        for mode in err:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", FitWarning)
                fit = fit_ti(r.hour_ltst.to_numpy(), r.ts_k.to_numpy(), lat_deg=c.lat_deg, ls_deg=c.ls_deg,
                             tau=c.tau, pressure_pa=c.p_surf_pa, sun_dist_au=c.sun_dist_au,
                             subsolar_lat_deg=c.subsolar_lat_deg, grid=grid, cache_dir=False,
                             config=replace(KRC_SOL, spinup=mode))
            err[mode].append(abs(fit.ti / c.ti - 1.0))
    assert len(err["seasonal"]) == 10
    # Measured: seasonal tables within 0.5 %, fixed-Ls tables up to 5.8 % off (the seasonal memory).
    assert max(err["seasonal"]) < 0.015 < max(err["fixed-ls"])
