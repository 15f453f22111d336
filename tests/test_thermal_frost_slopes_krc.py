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
def krc_set():
    return load_krc_set(SET, "frost_slopes")


class Some:
    """A comparison of the cases ``rows`` (positions in the set) only: the set's rows of those
    cases written as a set of their own and run by :func:`krc_set_comparison`, as the whole set is
    (a case's run does not depend on the others')."""

    def __init__(self, krc_set, rows: np.ndarray, config: ThermalConfig, folder: Path) -> None:
        cases, cur = krc_set
        self.rows = np.unique(rows)
        keep = np.zeros(len(cases), dtype=bool)
        keep[self.rows] = True
        self.rms_k = np.empty(0)
        if not keep.any():
            return
        folder.mkdir(parents=True)
        cases[keep].to_csv(folder / "krc_frost_slopes_cases.csv", index=False)
        cur[np.repeat(keep, 96)].to_csv(folder / "krc_frost_slopes_curves.csv", index=False)
        comp = krc_set_comparison(folder, "frost_slopes", config=config)
        assert (comp.cases.case_id.to_numpy() == cases.case_id.to_numpy()[self.rows]).all()
        self.rms_k = comp.cases.rms_k.to_numpy()

    def rms(self, mask: np.ndarray) -> np.ndarray:
        """RMS (K) of the set's cases where ``mask`` holds (each must be among ``rows``)."""
        wanted = np.flatnonzero(mask)
        assert np.isin(wanted, self.rows).all(), "a case asked for was not run"
        return self.rms_k[np.searchsorted(self.rows, wanted)]


def _issue_cases(cases) -> np.ndarray:
    return cases.case_id.str.startswith(("s35_", "n65_")).to_numpy()


def _over(krc_run) -> np.ndarray:
    return (krc_run.cases.rms_k > LIMIT_K).to_numpy()


def _began_frosted(cases) -> np.ndarray:
    # KRC's last sol ends frosted, so in a fixed-Ls run its season began so, and bare by day
    return ((cases.frost_kg_m2_end_sol > 0) & (cases.ts_max > 146.0 + 1e-6)).to_numpy()


@pytest.fixture(scope="module")
def krc_run():
    """The whole set on KRC's own path (KRC's fixed-Ls start, its season albedo)."""
    return krc_set_comparison(SET, "frost_slopes", config=KRC_RUN)


@pytest.fixture(scope="module")
def periodic(krc_set, krc_run, tmp_path_factory):
    """The default (equilibrium) start with KRC's season albedo, on the cases the tests read:
    the issue's, those of KRC's path over the limit, and those that began their season frosted."""
    cases, _ = krc_set
    rows = np.flatnonzero(_issue_cases(cases) | _over(krc_run) | _began_frosted(cases))
    cfg = replace(KRC_SOL, frost=FrostConfig(bare_albedo="krc"))
    return Some(krc_set, rows, cfg, tmp_path_factory.mktemp("krc_periodic") / "set")


@pytest.fixture(scope="module")
def cold(krc_set, krc_run, tmp_path_factory):
    """Started at the frost point, KRC's season albedo, on the cases of KRC's path over the limit."""
    cfg = replace(KRC_SOL, max_sols=300, frost=FrostConfig(start="frost-point", bare_albedo="krc"))
    return Some(krc_set, np.flatnonzero(_over(krc_run)), cfg, tmp_path_factory.mktemp("krc_cold") / "set")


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
    c = krc_run.cases
    s35 = c.case_id.str.startswith("s35_").to_numpy()
    n65 = c.case_id.str.startswith("n65_").to_numpy()
    assert s35.sum() == 36 and n65.sum() == 16
    assert c.rms_k[s35 | n65].max() <= LIMIT_K
    assert periodic.rms(s35 | n65).max() <= LIMIT_K


def test_krcs_own_path_matches_krc_on_the_set(krc_run):
    c = krc_run.cases
    write_krc_report(krc_run, RESULTS, name="krc_frost_slopes_comparison",
                     what="sloped frost cases, KRC's fixed-Ls path and season albedo")
    over = (c.rms_k > LIMIT_K).to_numpy()
    assert over.sum() <= 4, c[over][["case_id", "rms_k"]]
    assert c.rms_k.median() < 0.05
    assert krc_run.model.min() >= 146.0 - 1e-9


def test_every_case_over_the_limit_is_a_choice_of_periodic_state_or_a_frost_out_step(krc_run, periodic, cold):
    # Where KRC's own path and gisslip's differ, the case has more than one periodic state
    # (frost at midnight keeps the season's frost albedo and the frost; a bare midnight keeps
    # the soil's): then one of the other starts reaches KRC's state. Otherwise the two codes
    # agree but for the 15-minute sample at which the morning's frost runs out (the last step
    # of frost stays at the frost point, KRC's rule): the rest of the sol is within 1 K.
    # Compared season by season with KRC's own run of each (docs/thermal.md, *Sloped frost
    # set*): the four soil cases left (s45 Ls 160 15 and 30 S, n60 Ls 230 and 310 TI 250 30 S)
    # stay on KRC's side and differ at the frost-out step only. (The two default-variant cases
    # that were over, s30 Ls 130 and n30 Ls 310, took their seasons' pressures from the wrong
    # elevation: the next test.)
    over = _over(krc_run)
    others = np.minimum(periodic.rms(over), cold.rms(over))
    for i, best in zip(np.flatnonzero(over), others, strict=True):
        d = np.sort(np.abs(krc_run.diff[i]))
        assert best <= LIMIT_K or np.sqrt(np.mean(d[:-2] ** 2)) <= 1.0, krc_run.cases.case_id.iloc[i]


def test_krcs_path_takes_its_seasons_pressures_from_the_decks_elevation(krc_set):
    # KRC's pressure in a season is PZREF exp(-z / H), H from the previous season's Ta
    # (tlats8.f 371-381). Given only the output sol's pressure, gisslip inferred z with the Ta
    # of its own default spin-up, 10 K warmer than KRC's season-79 Ta where KRC's path ends
    # frosted: every season's pressure came out 1.2 % high (692 against KRC's printed 684 Pa in
    # season 1 of n30 Ls 310), its nights 0.3 K warm, and the path stayed bare where KRC's
    # frosts. With the deck's elevation as well (validation passes the set's elev_m) the
    # seasons' pressures are KRC's to 0.01 % and both cases come to KRC's state.
    cases, cur = krc_set
    ids = ["s30_ls130_ti0050_a0.25_tau0.30_s30az090_e1.00_afdef", "n30_ls310_ti0050_a0.25_tau0.30_s15az000_e1.00_afdef"]
    sel = cases.case_id.isin(ids).to_numpy()
    c = cases[sel]
    ref = cur.ts_k.to_numpy().reshape(-1, 96)[sel]
    from gisslip.thermal.validation import krc_frost_config

    def rms(**where: np.ndarray) -> np.ndarray:
        sol = solve_diurnal(c.ti.to_numpy(), c.albedo.to_numpy(), lat_deg=c.lat_deg.to_numpy(),
                            ls_deg=c.ls_deg.to_numpy(), tau=c.tau.to_numpy(), pressure_pa=c.p_surf_pa.to_numpy(),
                            slope_deg=c.slope_deg.to_numpy(), slope_azimuth_deg=c.slope_az_deg.to_numpy(),
                            sun_dist_au=c.sun_dist_au.to_numpy(), subsolar_lat_deg=c.subsolar_lat_deg.to_numpy(),
                            config=krc_frost_config("def", KRC_RUN), **where)
        at_krc = np.roll(sol.ts_k[:, 3::4], 1, axis=1)  # KRC's 0.00 h is the end of the sol
        return np.sqrt(np.mean((at_krc - ref) ** 2, axis=1))

    assert (rms() > 20.0).all()  # the pressure alone: bare all sol where KRC is frosted
    assert (rms(elevation_m=c.elev_m.to_numpy()) < 0.1).all()


def test_frost_free_cases_match_krc(krc_set, krc_run):
    cases, _ = krc_set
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


def test_krcs_season_albedo_is_a_rule_of_the_sols_that_begin_frosted(krc_set, periodic, tmp_path):
    # KRC gives bare ground the frost albedo all season when the season begins frosted
    # (tlats8.f 403-406); bare_albedo="krc" does so for a sol that begins frosted. Where KRC
    # began its last season frosted and the frost sublimates by day (default variant), the
    # soil albedo leaves gisslip far warmer by day; the rule brings it to KRC's curve.
    # (KRC's last sol ends frosted, so in a fixed-Ls run its season began so, and bare by day)
    cases, _ = krc_set
    began_frosted = _began_frosted(cases)
    sel = (cases.frost_variant == "def").to_numpy() & began_frosted
    assert sel.sum() >= 200
    # the rule changes nothing in the soil variant (whose frost has the soil's albedo), checked
    # on its cases where the rule would act, those that began frosted (a sol that does not
    # begin frosted is not the rule's, in either variant)
    same = (cases.frost_variant == "soil").to_numpy() & began_frosted
    assert same.sum() >= 150
    soil_rule = Some(krc_set, np.flatnonzero(sel | same), KRC_SOL, tmp_path / "set")
    assert np.median(soil_rule.rms(sel)) > 5.0
    assert np.median(periodic.rms(sel)) < 0.2
    assert np.abs(soil_rule.rms(same) - periodic.rms(same)).max() < 1e-9


def test_bare_albedo_is_checked():
    from gisslip.errors import InputError

    with pytest.raises(InputError, match="bare_albedo"):
        FrostConfig(bare_albedo="frost")  # type: ignore[arg-type]


def test_krcs_run_on_the_frost_set():
    # The repository's frost set (-45, -60, +50; flat and 20 degree pole-facing) with KRC's run
    # too: the default variant's season-begun-frosted cases (17.8 K with the soil albedo for
    # bare ground) come within 0.13 K (1.54 K before KRC's deck elevation and CO2 partial
    # pressure in the fixed-Ls path); the soil variant keeps its one two-state case (1.97 K).
    from gisslip.thermal.validation import krc_frost_comparison

    c = krc_frost_comparison(SET.parent / "frost", config=KRC_RUN).cases
    rms = {variant: c.rms_k[c.frost_variant == variant] for variant in ("def", "soil")}
    assert (rms["def"] <= LIMIT_K).sum() == 144 and rms["def"].max() < 0.2
    assert (rms["soil"] <= LIMIT_K).sum() == 143 and rms["soil"].max() < 2.0
