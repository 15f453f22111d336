"""A layer plugin as its own package: tests/plugin_example/ installed, discovered, and used.

The example is installed with pip (no network, no build isolation) into a folder of its own,
and used from a fresh interpreter with that folder on PYTHONPATH, so that gisslip finds it
through its entry point exactly as it finds a plugin a user installs.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "tests" / "plugin_example"
DOC = REPO / "docs" / "plugins.md"


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    """The example plugin installed into a folder of its own (built from a copy: the repository stays clean)."""
    tmp = tmp_path_factory.mktemp("plugin")
    src = shutil.copytree(EXAMPLE, tmp / "src")
    target = tmp / "site"
    proc = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--no-build-isolation", "--no-index",
                           "--disable-pip-version-check", "--quiet", "--target", str(target), str(src)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert (target / "gisslip_rocks" / "layers.py").exists()
    return target


def _python(code: str, cwd: Path, site: Path | None) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    if site is not None:
        env["PYTHONPATH"] = str(site)
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], cwd=cwd, capture_output=True, text=True,
                          env=env, timeout=300)


MAKE_FILES = """
    import numpy as np
    from rasterio.transform import from_origin
    from gisslip.raster_io import write_raster
    from gisslip.testing import SCENE_CRS

    rocks = np.tile(np.linspace(0.0, 30.0, 50, dtype=np.float32), (40, 1))  # 0 % west to 30 % east
    t = from_origin(-50.0, 40.0, 2.0, 2.0)
    write_raster("tagged.tif", rocks, transform=t, crs=SCENE_CRS, nodata=-1.0, plugin="rock_abundance")
    write_raster("rock_abundance_gale.tif", rocks, transform=t, crs=SCENE_CRS, nodata=-1.0)
    write_raster("anything.tif", rocks, transform=t, crs=SCENE_CRS, nodata=-1.0)
    write_raster("rocks_bad.tif", rocks + 90.0, transform=t, crs=SCENE_CRS, nodata=-1.0, plugin="rock_abundance")
"""


def test_the_installed_plugin_opens_files_by_name_and_by_sniffing(site, tmp_path):
    proc = _python(MAKE_FILES + """
    import json
    import shapely
    from gisslip import Scene, open_layer
    from gisslip.errors import InputError
    from gisslip.layer import plugins

    out = {"registered": plugins()["rock_abundance"].__module__}
    named = open_layer("anything.tif", plugin="rock_abundance")
    out["named"] = [named.plugin, named.kind.value, named.units, named.style.label]
    out["tagged"] = open_layer("tagged.tif").plugin
    out["by_name"] = open_layer("rock_abundance_gale.tif").plugin
    out["values"] = named.sample([shapely.Point(-49.0, 0.0), shapely.Point(49.0, 0.0)]).round(3).tolist()
    try:
        open_layer("rocks_bad.tif")
    except InputError as exc:
        out["bad"] = str(exc)
    scene = Scene.from_layers({"rocks": named})
    out["zonal"] = scene.zonal_stats("rocks", [shapely.box(-50, -40, 0, 40)], stats=("max",))["max"].round(3).tolist()
    print(json.dumps(out))
    """, tmp_path, site)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["registered"] == "gisslip_rocks.layers"
    assert out["named"] == ["rock_abundance", "raster", "%", "Rock abundance (%)"]
    assert out["tagged"] == "rock_abundance" and out["by_name"] == "rock_abundance"
    assert out["values"] == [0.0, 30.0]
    assert re.search(r"rocks_bad.tif: field 'band 1': values 90 to 120 % fall outside the valid range \[0, 100\]",
                     out["bad"])
    assert 14.0 < out["zonal"][0] < 15.0  # the west half: up to 24/49 of 30 %


def test_a_scene_manifest_names_the_plugin_and_gisslip_info_reads_the_file(site, tmp_path):
    proc = _python(MAKE_FILES + """
    from gisslip.scene import write_manifest
    write_manifest(".", {"rocks": {"plugin": "rock_abundance", "path": "anything.tif"}}, name="rocks")
    """, tmp_path, site)
    assert proc.returncode == 0, proc.stderr[-3000:]
    env = {**os.environ, "PYTHONPATH": str(site)}
    for args in (["info", "tagged.tif", "--json"], ["info", ".", "--json"]):
        cli = subprocess.run([sys.executable, "-m", "gisslip.cli", *args], cwd=tmp_path, capture_output=True,
                             text=True, env=env, timeout=300)
        assert cli.returncode == 0, cli.stderr[-3000:]
        layer = next(iter(json.loads(cli.stdout)["layers"].values()))
        assert layer["plugin"] == "rock_abundance" and layer["units"] == "%"
    # the console sessions of docs/plugins.md, as they are written there
    ran = 0
    for command, output in _console_sessions(DOC.read_text()):
        if command.startswith("pip "):
            continue  # the site fixture ran it (with --target)
        shell = subprocess.run(command, shell=True, cwd=tmp_path, capture_output=True, text=True, timeout=300,
                               env={**env, "PATH": f"{Path(sys.executable).parent}:{env['PATH']}"})
        assert shell.returncode == 0, shell.stderr[-3000:]
        assert shell.stdout.splitlines()[:len(output)] == output, command
        ran += 1
    assert ran == 2


def _console_sessions(text: str) -> list[tuple[str, list[str]]]:
    """(command, the output lines shown under it) of every ```console block."""
    sessions: list[tuple[str, list[str]]] = []
    for block in re.findall(r"^```console\n(.*?)^```", text, re.S | re.M):
        for line in block.splitlines():
            if line.startswith("$ "):
                sessions.append((line[2:], []))
            elif sessions:
                sessions[-1][1].append(line)
    return sessions


def test_without_the_package_the_plugin_is_unknown(tmp_path):
    proc = _python(MAKE_FILES + """
    from gisslip import open_layer
    from gisslip.errors import PluginError
    try:
        open_layer("tagged.tif", plugin="rock_abundance")
    except PluginError as exc:
        print("refused:", exc)
    """, tmp_path, None)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "refused: unknown layer plugin 'rock_abundance'" in proc.stdout


def test_the_doc_shows_the_example_package_as_it_is():
    text = DOC.read_text()
    blocks = {lang: [m.group(1) for m in re.finditer(rf"^```{lang}\n(.*?)^```", text, re.S | re.M)]
              for lang in ("python", "toml")}
    assert (EXAMPLE / "gisslip_rocks" / "layers.py").read_text() in blocks["python"]
    assert (EXAMPLE / "pyproject.toml").read_text() in blocks["toml"]
    assert "gisslip.layers" in text and "--no-build-isolation" in text
