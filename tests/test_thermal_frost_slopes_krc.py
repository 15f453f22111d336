"""CO2 frost on slopes against the repository's own KRC set (issue 25, item 2):
``tests/data/krc/frost_slopes`` (made with tools/krc, see its README): latitudes +-30..+-70,
flat and 15-30 degree slopes facing the pole, the equator, east and west, both frost-albedo
variants, winter and its shoulders; and KRC's slope rules for frost (docs/thermal.md,
*CO2 frost on slopes*)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from gisslip.thermal.frost import FrostConfig
from gisslip.thermal.model import SIGMA, ThermalConfig, solve_diurnal
from gisslip.thermal.validation import krc_set_comparison, load_krc_set, write_krc_report

# its module fixtures are costly: one worker makes them once
pytestmark = pytest.mark.xdist_group("krc_frost_slopes")

SET = Path(__file__).parent / "data" / "krc" / "frost_slopes"
RESULTS = Path(__file__).resolve().parents[1] / "benchmarks" / "results"
KRC_SOL = replace(ThermalConfig(), period_s=88_776.0)
# What a KRC fixed-Ls run does: its path through the seasons, its season-long frost albedo.
KRC_RUN = replace(KRC_SOL, frost=FrostConfig(start="krc", bare_albedo="krc"))
LIMIT_K = 1.5


@pytest.fixture(scope="module")
def krc_run():
    return krc_set_comparison(SET, "frost_slopes", config=KRC_RUN)


@pytest.fixture(scope="module")
def periodic():
    """The default (equilibrium) start with KRC's season albedo."""
    return krc_set_comparison(SET, "frost_slopes", config=replace(KRC_SOL, frost=FrostConfig(bare_albedo="krc")))


@pytest.fixture(scope="module")
def cold():
    """Started at the frost point, KRC's season albedo."""
    cfg = replace(KRC_SOL, max_sols=300, frost=FrostConfig(start="frost-point", bare_albedo="krc"))
    return krc_set_comparison(SET, "frost_slopes", config=cfg)


def test_the_set_is_what_its_readme_says():
    cases, cur = load_krc_set(SET, "frost_slopes")
    assert len(cases) == 2356 and len(cur) == 2356 * 96
    assert sorted(cases.lat_deg.unique()) == [-70, -60, -45, -35, -30, 30, 45, 60, 65, 70]
    assert set(cases.slope_deg.unique()) == {0, 15, 25, 30}
    assert set(cases.slope_az_deg.unique()) == {0, 90, 180, 270}
    assert (cases.frost_variant == "soil").sum() == (cases.frost_variant == "def").sum() == 1178
    assert (cases.t_frost == 146).all()
    # frost in the output sol in most cases, and frost that comes and goes within the sol in many
    ts = cur.ts_k.to_numpy().reshape(-1, 96)
    diurnal = (ts.min(axis=1) <= 146.0 + 1e-6) & (ts.max(axis=1) > 146.0 + 1e-6)
    assert diurnal.sum() >= 550


def test_the_issues_slope_and_flat_cases_are_within_the_limit(krc_run, periodic):
    # issue 25: a 25 degree pole-facing slope at -35 (Ls 120-150, TI 50-120, frost that comes
    # and goes within the sol) was 2.2-4.65 K RMS from KRC whichever start; flat +65 at Ls 350,
    # TI 50 was 2.23 K with the default start. The cause was the frost's emission on the slope
    # (KRC: over the whole hemisphere, tday8.f FEMIT) and KRC's season-long frost albedo.
    for comp in (krc_run, periodic):
        c = comp.cases
        s35 = c.case_id.str.startswith("s35_").to_numpy()
        n65 = c.case_id.str.startswith("n65_").to_numpy()
        assert s35.sum() == 36 and n65.sum() == 16
        assert c.rms_k[s35 | n65].max() <= LIMIT_K


def test_krcs_own_path_matches_krc_on_the_set(krc_run):
    c = krc_run.cases
    write_krc_report(krc_run, RESULTS, name="krc_frost_slopes_comparison",
                     what="sloped frost cases, KRC's fixed-Ls path and season albedo")
    over = (c.rms_k > LIMIT_K).to_numpy()
    assert over.sum() <= 10, c[over][["case_id", "rms_k"]]
    assert c.rms_k.median() < 0.05
    assert krc_run.model.min() >= 146.0 - 1e-9


def test_every_case_over_the_limit_is_a_choice_of_periodic_state_or_a_frost_out_step(krc_run, periodic, cold):
    # Where KRC's own path and gisslip's differ, the case has more than one periodic state
    # (frost at midnight keeps the season's frost albedo and the frost; a bare midnight keeps
    # the soil's): then one of the other starts reaches KRC's state. Otherwise the two codes
    # agree but for the 15-minute sample at which the morning's frost runs out (the last step
    # of frost stays at the frost point, KRC's rule): the rest of the sol is within 1 K.
    over = np.flatnonzero((krc_run.cases.rms_k > LIMIT_K).to_numpy())
    for i in over:
        best = min(periodic.cases.rms_k.iloc[i], cold.cases.rms_k.iloc[i])
        d = np.sort(np.abs(krc_run.diff[i]))
        assert best <= LIMIT_K or np.sqrt(np.mean(d[:-2] ** 2)) <= 1.0, krc_run.cases.case_id.iloc[i]


def test_frost_free_cases_match_krc(krc_run):
    cases, _ = load_krc_set(SET, "frost_slopes")
    free = (cases.frost_flag == 0).to_numpy()
    assert free.sum() >= 200
    assert krc_run.cases.rms_k[free].max() < 0.5


def _frosted_slope(slope_deg: float, **frost: object):
    """A slope frosted all sol (polar night at -80, Ls 90), one sol from the frost point."""
    cfg = replace(KRC_SOL, max_sols=2, frost=replace(FrostConfig(frost_point_k=146.0), **frost))
    return solve_diurnal(100.0, 0.25, lat_deg=-80.0, ls_deg=90.0, tau=0.3, pressure_pa=500.0,
                         slope_deg=slope_deg, slope_azimuth_deg=180.0, config=cfg)


def test_frost_on_a_slope_emits_over_the_whole_hemisphere():
    # KRC (tday8.f 625, 768): frost emits femis sigma Tf^4 over the whole hemisphere and absorbs
    # the sky's share f_sky of the sky IR. So a 30 degree frosted slope in polar night gains
    # less frost than a flat one by exactly the sky's share of the sky IR, not more by the
    # terrain's share of its emission: d(frost)/dt = -(f_sky femis beta sigma Ta^4 + G - femis sigma Tf^4)/L.
    flat, tilted = _frosted_slope(0.0), _frosted_slope(30.0)
    assert (flat.ts_k == 146.0).all() and (tilted.ts_k == 146.0).all()
    gain = lambda s: float(s.frost_kg_m2[..., -1] - s.frost_kg_m2[..., 0])  # noqa: E731
    sky = (1.0 + np.cos(np.radians(30.0))) / 2.0
    lost_ir = (1.0 - sky) * 0.95 * float(np.mean(flat.down_ir_wm2))  # sky IR the slope does not see
    period = KRC_SOL.period_s * (383.0 / 384.0)  # first to last step
    assert gain(tilted) - gain(flat) == pytest.approx(lost_ir * period / 589_944.0, rel=0.02)
    # the former rule (emission scaled by f_sky too) would have made the slope gain less, not more
    extra_emission = (1.0 - sky) * 0.95 * SIGMA * 146.0 ** 4 * period / 589_944.0
    assert gain(tilted) - gain(flat) > 0.0 and extra_emission > 0.1


def test_the_atmosphere_takes_the_soils_emissivity_under_frost():
    # KRC heats its atmosphere with EMIS sigma Ts^4 whether the ground is frosted or not
    # (tday8.f 826): with the frost emissivity changed the atmosphere over frost stays the same.
    a = _frosted_slope(0.0, emissivity=0.95)
    b = _frosted_slope(0.0, emissivity=0.6)
    assert np.array_equal(a.ta_k, b.ta_k)
    assert not np.array_equal(a.frost_kg_m2, b.frost_kg_m2)


def test_krcs_season_albedo_is_a_rule_of_the_sols_that_begin_frosted(periodic):
    # KRC gives bare ground the frost albedo all season when the season begins frosted
    # (tlats8.f 403-406); bare_albedo="krc" does so for a sol that begins frosted. Where KRC
    # began its last season frosted and the frost sublimates by day (default variant), the
    # soil albedo leaves gisslip far warmer by day; the rule brings it to KRC's curve.
    # (KRC's last sol ends frosted, so in a fixed-Ls run its season began so, and bare by day)
    cases, _ = load_krc_set(SET, "frost_slopes")
    began_frosted = (cases.frost_kg_m2_end_sol > 0) & (cases.ts_max > 146.0 + 1e-6)
    sel = ((cases.frost_variant == "def") & began_frosted).to_numpy()
    assert sel.sum() >= 200
    soil_rule = krc_set_comparison(SET, "frost_slopes", config=KRC_SOL)
    assert np.median(soil_rule.cases.rms_k[sel]) > 5.0
    assert np.median(periodic.cases.rms_k[sel]) < 0.2
    # the rule changes nothing where no sol begins frosted, nor in the soil variant
    same = (cases.frost_variant == "soil").to_numpy()
    assert np.abs(soil_rule.cases.rms_k[same] - periodic.cases.rms_k[same]).max() < 1e-9


def test_bare_albedo_is_checked():
    from gisslip.errors import InputError

    with pytest.raises(InputError, match="bare_albedo"):
        FrostConfig(bare_albedo="frost")  # type: ignore[arg-type]


def test_krcs_run_on_the_frost_set():
    # The repository's frost set (-45, -60, +50; flat and 20 degree pole-facing) with KRC's run
    # too: the default variant's season-begun-frosted cases (17.8 K with the soil albedo for
    # bare ground) come within 1.54 K; the soil variant keeps its one two-state case (1.97 K).
    from gisslip.thermal.validation import krc_frost_comparison

    c = krc_frost_comparison(SET.parent / "frost", config=KRC_RUN).cases
    for variant in ("def", "soil"):
        rms = c.rms_k[c.frost_variant == variant]
        assert (rms <= LIMIT_K).sum() == 143 and rms.max() < 2.0
