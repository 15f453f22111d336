"""Notebooks: ``docs/tour.ipynb`` runs as written (nbclient, a real kernel) on the demo run, and a
scene, a run and a risk map show themselves (``_repr_html_``: layers, CRS, extent, a thumbnail)."""

from __future__ import annotations

import base64
import io
import os
import re
import shutil

import numpy as np
import pytest
from conftest import REPO

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("demo")]

TOUR = REPO / "docs" / "tour.ipynb"


def _pictures(html: str) -> list[np.ndarray]:
    from PIL import Image

    return [np.asarray(Image.open(io.BytesIO(base64.b64decode(m))).convert("RGB"))
            for m in re.findall(r"data:image/png;base64,([A-Za-z0-9+/=]+)", html)]


@pytest.fixture(scope="module")
def tour_dir(sample_run, tmp_path_factory):
    out, _ = sample_run
    work = tmp_path_factory.mktemp("tour")
    shutil.copytree(out, work / "out", copy_function=os.link)  # the notebook's writes replace by rename
    (work / "sample_data").symlink_to(REPO / "sample_data")
    return work


@pytest.fixture(scope="module")
def executed_tour(tour_dir):
    import nbformat
    from nbclient import NotebookClient

    nb = nbformat.read(TOUR, as_version=4)
    with pytest.MonkeyPatch.context() as mp:  # the kernel (this Python's own) inherits the environment
        mp.setenv("GISSLIP_PROGRESS", "0")
        mp.setenv("GISSLIP_CACHE", str(tour_dir / "cache"))
        client = NotebookClient(nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(tour_dir)}})
        client.execute()
    return nb


def _html_outputs(nb, source_start: str) -> str:
    cell = next(c for c in nb.cells if c.cell_type == "code" and c.source.startswith(source_start))
    return "".join(o.get("data", {}).get("text/html", "") for o in cell.outputs)


def test_the_tour_runs_and_every_cell_has_its_output(executed_tour):
    code = [c for c in executed_tour.cells if c.cell_type == "code"]
    assert code and all(c.outputs for c in code)
    errors = [o for c in code for o in c.outputs if o.output_type == "error"]
    assert not errors, errors


def test_the_tour_shows_the_scene_run_and_risk_map_with_thumbnails(executed_tour):
    scene = _html_outputs(executed_tour, "import gisslip")
    assert "Scene Gale sample" in scene and "Mars 2015 sphere" in scene
    for name in ("dtm", "themis_ti", "traverse", "gts_footprints", "drives"):
        assert f">{name}<" in scene
    run = _html_outputs(executed_tour, "from gisslip.run import Run")
    assert "slip_risk_worst" in run and "ti_fits" in run
    risk = _html_outputs(executed_tour, "from gisslip import riskmap")
    assert "Risk map" in risk and "out/tour_risk" in risk
    for html in (scene, run, risk):
        (picture,) = _pictures(html)
        assert picture.shape[0] > 100 and picture.shape[1] > 100
        assert len(np.unique(picture.reshape(-1, 3), axis=0)) > 50  # a map and its colour bar, not a blank
    # the run's figures are the run's files
    fig = next(o for c in executed_tour.cells if c.cell_type == "code" and "fig7" in c.source
               for o in c.outputs if "image/png" in o.get("data", {}))
    assert len(base64.b64decode(fig["data"]["image/png"])) > 10_000


def test_a_risk_map_thumbnail_shows_its_legend_colours(sample_run):
    from matplotlib import colormaps

    from gisslip.run import Run

    out, _ = sample_run
    html = Run.open(out)._repr_html_()
    (picture,) = _pictures(html)
    inferno = (colormaps["inferno"](np.linspace(0, 1, 64))[:, :3] * 255).astype(int)
    px = picture.reshape(-1, 3).astype(int)
    near = np.min(np.abs(px[:, None, :] - inferno[None, :, :]).sum(axis=2), axis=1) < 12
    assert near.mean() > 0.2  # the expected-slip map and its bar in inferno
    assert "Mars 2015 sphere" in html and "-1200, -277100 .. 1300, -274000" in html
