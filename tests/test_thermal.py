"""The thermal model: orbit, atmosphere, conduction, KRC validation, input errors."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from gisslip.errors import InputError
from gisslip.thermal import ThermalConfig, diurnal_temperature, orbit, solve_diurnal
from gisslip.thermal import atmosphere as atm

KRC = Path(__file__).resolve().parent / "data" / "krc"  # in the repository (SOURCE.md)
REMS = Path(__file__).resolve().parents[1] / "sample_data" / "source" / "REMS_daily_weather.csv.gz"
RESULTS = Path(__file__).resolve().parents[1] / "benchmarks" / "results"

GALE = dict(lat_deg=-4.6, ls_deg=150.0, tau=0.5, pressure_pa=750.0)


@pytest.fixture(scope="module")
def krc():
    from gisslip.thermal.validation import krc_comparison
    return krc_comparison(KRC)


# --- orbit ------------------------------------------------------------------------------

def test_msl_landing_sol_is_at_ls_150_point_6_to_7():
    assert 150.5 <= float(orbit.ls_from_msl_sol(0.0, 15.0)) <= 150.8


def test_ls_from_sol_matches_rems_integer_ls_every_sol():
    d = pd.read_csv(REMS)
    ls = d["mars_date_time"].str.extract(r"LS\s*(\d+)")[0].astype(float).to_numpy()
    ours = orbit.ls_from_msl_sol(d["sol_number"].to_numpy(float))
    diff = (ours - ls + 180.0) % 360.0 - 180.0
    # REMS prints Ls truncated to whole degrees: ours must lie in [Ls - 0.5, Ls + 1.5).
    assert diff.min() > -0.5 and diff.max() < 1.5


def test_sun_distance_and_declination_match_krc_orbit_within_stated_tolerance():
    c = pd.read_csv(KRC / "krc_gale_cases.csv.xz").drop_duplicates("ls_deg")
    # Kepler ellipse vs KRC's full orbit: 0.0005 AU and 0.02 deg.
    assert np.abs(orbit.sun_distance_au(c.ls_deg) - c.sun_dist_au).max() < 5e-4
    assert np.abs(orbit.subsolar_latitude_deg(c.ls_deg) - c.subsolar_lat_deg).max() < 0.02


def test_incidence_on_slope_facing_the_sun_exceeds_flat():
    _, flat = orbit.cos_incidence(-4.6, 12.0, 9.0)
    _, east = orbit.cos_incidence(-4.6, 12.0, 9.0, slope_deg=20.0, slope_azimuth_deg=90.0)
    _, west = orbit.cos_incidence(-4.6, 12.0, 9.0, slope_deg=20.0, slope_azimuth_deg=270.0)
    assert east > flat > west


def test_sunrise_and_sunset_are_symmetric_about_noon_and_at_cos_zero():
    rise, sset = orbit.sunrise_sunset_ltst(-4.6, 12.3)
    assert rise + sset == pytest.approx(24.0)
    cz, _ = orbit.cos_incidence(-4.6, 12.3, rise)
    assert abs(cz) < 1e-9


# --- atmosphere and fluxes ----------------------------------------------------------------

def test_two_stream_conserves_energy_without_absorption():
    d, f, a = atm.delta_eddington(0.7, 1.0, 0.3, ssa=0.999999)
    assert a == pytest.approx(0.0, abs=1e-5)


def test_surface_solar_flux_matches_krc_every_case_and_time(krc):
    from gisslip.thermal.validation import _at_krc_hours
    f = pd.read_csv(KRC / "krc_gale_atm_fluxes.csv.xz")
    ref = f.down_solar_wm2.to_numpy().reshape(-1, 96)
    assert np.abs(_at_krc_hours(krc.solution.solar_surface_wm2) - ref).max() < 0.02  # W m-2


def test_downwelling_ir_and_atmosphere_temperature_match_krc(krc):
    from gisslip.thermal.validation import _at_krc_hours
    f = pd.read_csv(KRC / "krc_gale_atm_fluxes.csv.xz")
    ir = f.down_ir_wm2.to_numpy().reshape(-1, 96)
    ta = f.tatm_k.to_numpy().reshape(-1, 96)
    d_ir = _at_krc_hours(krc.solution.down_ir_wm2) - ir
    d_ta = _at_krc_hours(krc.solution.ta_k) - ta
    # The flux file comes from KRC's seasonal run: its subsurface memory warms Ta by up to
    # ~1.5 K at TI 1000; at low TI, where that memory is nil, the match is tight.
    low = (krc.cases.ti <= 50).to_numpy()
    assert np.abs(d_ta[low]).max() < 0.3
    assert np.abs(d_ir[low]).max() < 1.0
    assert np.abs(d_ir / ir).max() < 0.05
    assert np.abs(d_ta).max() < 2.0


def test_ir_absorptivity_uses_twice_the_zenith_opacity():
    # README sample case: P 741 Pa, tau 0.3 -> tau_IR 0.251, beta 0.395.
    tau_ir = atm.ir_zenith_opacity(0.3, 741.0)
    assert tau_ir == pytest.approx(0.2510, abs=2e-4)
    assert atm.ir_absorptivity(tau_ir) == pytest.approx(0.395, abs=1e-3)


# --- KRC validation ------------------------------------------------------------------------

def test_model_matches_krc_fixed_ls_curves_on_all_720_cases(krc):
    from gisslip.thermal.validation import write_krc_report
    cases = krc.cases
    write_krc_report(krc, RESULTS)
    assert len(cases) == 720 and cases.converged.all()
    assert cases.rms_k.max() <= 2.0, cases.loc[cases.rms_k.idxmax()].to_dict()
    assert cases.window_max_abs_k.max() <= 3.0, cases.loc[cases.window_max_abs_k.idxmax()].to_dict()
    # Measured: worst RMS 0.30 K, worst window |diff| 0.39 K; keep a margin for regressions.
    assert cases.rms_k.max() < 0.6 and cases.window_max_abs_k.max() < 0.8


def test_daily_extremes_match_krc_to_half_a_kelvin(krc):
    c = krc.cases
    assert (c.model_min_k - c.krc_min_k).abs().max() < 0.5
    assert (c.model_max_k - c.krc_max_k).abs().max() < 0.5


# --- numerics -------------------------------------------------------------------------------

def test_surface_flux_closes_over_converged_sol():
    sol = solve_diurnal([25.0, 200.0, 2000.0], 0.25, **GALE)
    assert sol.converged.all()
    # Sol-mean net radiative flux into the ground vs ~150 W m-2 of absorbed sunlight.
    assert np.abs(sol.net_surface_flux_wm2).max() < 0.05
    assert sol.absorbed_solar_wm2.mean() > 100


def test_geothermal_flux_is_what_the_surface_loses_on_average():
    cfg = ThermalConfig(geothermal_flux_wm2=0.5)
    sol = solve_diurnal(300.0, 0.25, config=cfg, **GALE)
    assert sol.converged and float(sol.net_surface_flux_wm2) == pytest.approx(-0.5, abs=0.05)


def test_curves_converge_under_grid_and_time_step_refinement():
    h = np.arange(96) / 4
    ti = np.array([25.0, 200.0, 1000.0])
    base = diurnal_temperature(ti, 0.25, hours=h, **GALE)
    fine = diurnal_temperature(ti, 0.25, hours=h, config=ThermalConfig(
        steps_per_sol=1536, first_layer_skin=0.05, layer_growth=1.1), **GALE)
    finer = diurnal_temperature(ti, 0.25, hours=h, config=ThermalConfig(
        steps_per_sol=3072, first_layer_skin=0.025, layer_growth=1.05), **GALE)
    d1 = np.abs(base - finer).max()
    d2 = np.abs(fine - finer).max()
    # Same size as KRC's own numerical error (<= 1.3 K at TI 25), and shrinking.
    assert d1 < 1.5 and d2 < 0.5 * d1


def test_periodic_state_is_independent_of_column_depth_and_tolerance():
    h = np.arange(24.0)
    a = diurnal_temperature([50.0, 2000.0], 0.2, hours=h, **GALE)
    b = diurnal_temperature([50.0, 2000.0], 0.2, hours=h,
                            config=ThermalConfig(bottom_skin=20.0, tol_k=0.001), **GALE)
    assert np.abs(a - b).max() < 0.05


def test_ti_and_albedo_broadcast_and_hours_are_the_last_axis():
    t = diurnal_temperature(np.array([100.0, 300.0, 900.0])[:, None], [0.1, 0.3], hours=[3.0, 13.0], **GALE)
    assert t.shape == (3, 2, 2)
    assert np.all(np.diff(t[:, 0, 0]) > 0)  # higher TI, warmer night
    assert np.all(t[:, 0, 1] > t[:, 1, 1])  # darker, warmer day


def test_elevation_gives_the_documented_pressure():
    # Without a measured pressure the model takes KRC's seasonal Viking-Lander curve (issue 17).
    a = diurnal_temperature(200.0, 0.2, lat_deg=-4.6, ls_deg=150.0, hours=[5.0], elevation_m=-4500.0)
    b = diurnal_temperature(200.0, 0.2, lat_deg=-4.6, ls_deg=150.0, hours=[5.0],
                            pressure_pa=float(atm.seasonal_pressure(-4500.0, 150.0)))
    assert a == pytest.approx(b)


# --- bad input ----------------------------------------------------------------------------

@pytest.mark.parametrize("kw, name", [
    (dict(ti=-5.0), "ti"), (dict(ti=0.0), "ti"), (dict(albedo=1.2), "albedo"),
    (dict(albedo=-0.1), "albedo"), (dict(hours=[25.0]), "hours"), (dict(hours=[-1.0]), "hours"),
    (dict(ls_deg=float("nan")), "ls_deg"), (dict(ls_deg=400.0), "ls_deg"),
    (dict(emissivity=1.5), "emissivity"),
])
def test_bad_model_input_names_the_argument(kw, name):
    args = dict(ti=200.0, albedo=0.2, hours=[5.0], lat_deg=-4.6, ls_deg=150.0, pressure_pa=750.0)
    args.update(kw)
    ti, alb = args.pop("ti"), args.pop("albedo")
    with pytest.raises(InputError, match=name):
        diurnal_temperature(ti, alb, **args)


def test_missing_pressure_and_elevation_is_an_error():
    with pytest.raises(InputError, match="pressure_pa"):
        diurnal_temperature(200.0, 0.2, lat_deg=0.0, ls_deg=10.0, hours=[1.0])


def test_config_rejects_unknown_scheme():
    with pytest.raises(InputError, match="scheme"):
        replace(ThermalConfig(), scheme="explicit")
