"""The repository's KRC recipe (tools/krc): its decks are the decks the stored sets were
made with, and its type-52 reader gives back the stored curves. KRC itself is not run
(CI and users' clones have none); the type-52 file under tests/data/krc/recipe/ is KRC's
own output (see tests/data/krc/SOURCE.md)."""

from __future__ import annotations

import io
import lzma
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from tools.krc.deck import Case, Orbit, Site, write_deck
from tools.krc.make_set import site_cases, slope_azimuth
from tools.krc.t52 import T52Error, read_t52
from tools.krc.tables import cases_table, curves_table, fluxes_table, to_csv_text

KRC = Path(__file__).parent / "data" / "krc"


def _text(path: Path) -> str:
    return lzma.decompress(path.read_bytes()).decode("ascii")


def _gale_cases(cs: pd.DataFrame) -> list[Case]:
    return [Case(ls_deg=x.ls_deg, ti=x.ti, albedo=x.albedo, tau=x.tau, emissivity=x.emissivity)
            for x in cs.itertuples()]


def test_seasonal_deck_is_the_gale_primary_deck(tmp_path):
    cs = pd.read_csv(KRC / "krc_gale_cases.csv.xz")
    deck = write_deck(tmp_path / "k.inp", Site("gale", -4.6, -4500.0), _gale_cases(cs), spinup="seasonal",
                      title="gale_mone")
    assert deck.read_text() == _text(KRC / "decks" / "gale_primary_mone.inp.xz")


def test_fixed_ls_deck_is_the_gale_fixed_ls_deck(tmp_path):
    cs = pd.read_csv(KRC / "krc_gale_cases.csv.xz")
    orbits = {float(x.ls_deg): Orbit(x.krc_date_j2000, x.subsolar_lat_deg, x.sun_dist_au) for x in cs.itertuples()}
    deck = write_deck(tmp_path / "k.inp", Site("gale", -4.6, -4500.0), _gale_cases(cs), spinup="fixed-ls",
                      orbits=orbits, title="Gale fixed-Ls spin-up N5=80")
    assert deck.read_text() == _text(KRC / "decks" / "gale_fixedls_mone.inp.xz")


@pytest.mark.parametrize("variant", ["def", "soil"])
def test_frost_deck_is_the_frost_set_deck(tmp_path, variant):
    cs = pd.read_csv(KRC / "frost" / "krc_frost_cases.csv.xz")
    cs = cs[(cs.case_id.str.startswith("fr_s45_")) & (cs.frost_variant == variant)]
    orbits = {float(x.ls_deg): Orbit(x.krc_date_j2000, x.subsolar_lat_deg, x.sun_dist_au) for x in cs.itertuples()}
    cases = [Case(ls_deg=x.ls_deg, ti=x.ti, albedo=x.albedo, tau=x.tau, emissivity=x.emissivity,
                  slope_deg=x.slope_deg, slope_az_deg=x.slope_az_deg, frost_variant=variant)
             for x in cs.itertuples()]
    deck = write_deck(tmp_path / f"fr_s45_af{variant}.inp", Site("fr_s45", -45.0, 0.0), cases,
                      spinup="fixed-ls", orbits=orbits, print_frost=True,
                      title=f"fr frost fixed-Ls N5=80 lat -45.0 elev 0.0 km AFROST {variant}")
    assert deck.read_text() == _text(KRC / "frost" / "decks" / f"fr_s45_af{variant}.inp.xz")


def test_type52_reads_back_the_stored_gale_curves(tmp_path):
    t52 = tmp_path / "gale.t52"
    t52.write_bytes(lzma.decompress((KRC / "recipe" / "gale_ls172_ti0200.t52.xz").read_bytes()))
    t = read_t52(t52)
    assert t.data.shape == (2, 1, 1, 7, 96) and np.allclose(t.lat_deg, -4.6) and np.allclose(t.elev_km, -4.5)
    ids = [f"gale_ls172_ti0200_a0.25_tau0.30_e{e:.2f}" for e in (1.0, 0.98)]
    cases = [Case(ls_deg=172.0, ti=200.0, albedo=0.25, tau=0.3, emissivity=e, case_id=i)
             for e, i in zip((1.0, 0.98), ids, strict=True)]
    ct = cases_table(t, Site("gale", -4.6, -4500.0), cases)
    ref_cases = pd.read_csv(KRC / "krc_gale_cases.csv.xz").set_index("case_id").loc[ids].reset_index()
    ct_csv = pd.read_csv(io.StringIO(to_csv_text(ct)))
    for col in ref_cases.columns:
        if ref_cases[col].dtype.kind == "f":
            np.testing.assert_allclose(ct_csv[col], ref_cases[col], rtol=1e-5, atol=1e-12, err_msg=col)
        else:
            assert (ct_csv[col] == ref_cases[col]).all(), col
    cur = pd.read_csv(KRC / "krc_gale_curves.csv.xz")
    cur = cur[cur.case_id.isin(ids)].reset_index(drop=True)
    mine = curves_table(t, ct)
    assert (mine.case_id == cur.case_id).all()
    assert np.abs(mine.ts_k.round(3) - cur.ts_k).max() < 5e-4 and np.abs(mine.tb_k.round(3) - cur.tb_k).max() < 5e-4
    assert mine.ts_k.iloc[52] == pytest.approx(284.427, abs=5e-4)  # README section 6: 13:00, 284.427 K
    flux = pd.read_csv(KRC / "krc_gale_atm_fluxes.csv.xz")
    flux = flux[flux.case_id == ids[0]].reset_index(drop=True)
    mf = fluxes_table(t, ct)
    assert np.abs(mf.tatm_k[:96].round(3) - flux.tatm_k).max() < 5e-4
    assert np.abs(mf.down_ir_wm2[:96].round(3) - flux.down_ir_wm2).max() < 5e-4


def test_type52_refuses_other_files(tmp_path):
    bad = tmp_path / "x.t52"
    bad.write_bytes(b"not a bin5 file" + bytes(600))
    with pytest.raises(T52Error, match="not a bin5 file"):
        read_t52(bad)


def test_named_azimuths_follow_the_hemisphere():
    assert slope_azimuth("pole", -30) == 180 and slope_azimuth("pole", 30) == 0
    assert slope_azimuth("equator", -30) == 0 and slope_azimuth("east", 10) == 90
    assert slope_azimuth("west", -10) == 270 and slope_azimuth(45.0, 0) == 45
    cases = site_cases(Site("s30", -30.0, 0.0), {"ls_deg": [30], "ti": [100, 400], "albedo": [0.25],
                                                  "slopes": [[0, "pole"], [15, "pole"]]})
    assert [(c.slope_deg, c.slope_az_deg, c.ti) for c in cases] == [(0, 0, 100), (0, 0, 400),
                                                                    (15, 180, 100), (15, 180, 400)]


def test_print_reader_takes_each_cases_last_printed_sol(tmp_path):
    # KRC's print of the frost_slopes s45 deck (../SOURCE.md): case 167 has four printed
    # sols here (two in its first season, as KRC printed it, its second and its last season's), case 166
    # one; the reader reads each case to its 'CaseNNN  DTIME:' line and keeps the last sol.
    from tools.krc.t52 import read_prt_frost

    prt = tmp_path / "s45.prt"
    prt.write_bytes(lzma.decompress((KRC / "recipe" / "s45_cases166-167.prt.xz").read_bytes()))
    frost = read_prt_frost(prt, 2)
    assert frost.shape == (2, 96)
    # the last season's printed frost (kg m^-2), as KRC printed it (F8.3)
    assert frost[1, :3].tolist() == [0.895, 0.924, 0.953] and frost[1, -1] == 0.866
    assert frost[0, 0] == 0.899 and frost[0, -1] == 0.87
    text = prt.read_text()
    assert text.count("\n      1   ") == 5  # case 166: 1; case 167: 2 (season 1) + 1 (season 2) + 1 (season 80)
    with pytest.raises(T52Error, match="2 cases ended.*expected 3"):
        read_prt_frost(prt, 3)
    (tmp_path / "none.prt").write_text(text.split("RUN-CASE     1   167")[0].split("     ALBEDO")[0]
                                       + " Case167  DTIME: total\n")
    with pytest.raises(T52Error, match="case 167 has no printed sol"):
        read_prt_frost(tmp_path / "none.prt", 1)
