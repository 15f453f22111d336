"""The public readers, fuzzed: mutated versions of valid files either read or raise a GisslipError.

Each reader gets 300 examples (derandomised, so every run tries the same files): byte edits
(deletions, insertions, flips, truncation, duplicated chunks) and, for text files, cells or
values swapped for awkward tokens (NaN, 1e400, '5OO', empty, very long). Nothing but a
:class:`~gisslip.errors.GisslipError` may escape, and no file (all under 1 MB) may take 5 s.
"""

from __future__ import annotations

import gzip
import json
import os
import re
import shutil
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gisslip.errors import GisslipError
from gisslip.slip import MixtureOfExperts
from gisslip.testing import plane_dtm

SAMPLE = REPO / "sample_data"
EXAMPLES = int(os.environ.get("GISSLIP_FUZZ_EXAMPLES", 300))
MAX_SECONDS = 5.0
# GISSLIP_FUZZ_RANDOM=1 explores new files on each run (for a longer hunt than the suite's)
FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,
    derandomize=not os.environ.get("GISSLIP_FUZZ_RANDOM"),
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture, HealthCheck.data_too_large],
)

TOKENS = [b"", b"nan", b"NaN", b"inf", b"-inf", b"1e400", b"-1e308", b"5OO", b"8143259.0x", b"0x1f", b"true",
          b"null", b"[]", b"{}", b'"', b",", b"\n", b"\x00", b"\xff\xfe", b"-0", b"1e30", b"9" * 40,
          b"\xc3\xa9", b"x" * 300, b"720", b"-1e6", b"360", b"-90.5", b"2147483648"]


@st.composite
def mutated(draw, valid: bytes) -> bytes:
    """``valid`` with 1-4 edits: byte-level ones, or a token in place of a number or a field."""
    data = bytearray(valid)
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["token", "token", "delete", "insert", "flip", "truncate", "duplicate"]))
        n = len(data)
        i = draw(st.integers(0, max(0, n - 1)))
        if op == "token":
            numbers = [m.span() for m in re.finditer(rb"-?\d+(\.\d+)?(e[-+]?\d+)?", bytes(data[:200_000]))]
            if numbers:
                a, b = numbers[draw(st.integers(0, len(numbers) - 1))]
                data[a:b] = draw(st.sampled_from(TOKENS))
        elif op == "delete":
            del data[i:i + draw(st.integers(1, 64))]
        elif op == "insert":
            token = st.sampled_from(TOKENS) if draw(st.booleans()) else st.binary(min_size=1, max_size=16)
            data[i:i] = draw(token)
        elif op == "flip" and n:
            data[i] ^= 1 << draw(st.integers(0, 7))
        elif op == "truncate":
            del data[i:]
        elif op == "duplicate":
            j = min(n, i + draw(st.integers(1, 200)))
            data[j:j] = data[i:j]
    return bytes(data)


def _check(read, path: Path, content: bytes) -> None:
    assert len(content) < 1_000_000
    path.write_bytes(content)
    started = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            read(path)
        except GisslipError as exc:
            assert str(exc) and "\n" not in str(exc).strip()
    elapsed = time.perf_counter() - started
    assert elapsed < MAX_SECONDS, f"{elapsed:.1f} s on {len(content)} bytes"


# --------------------------------------------------------------------------- valid inputs
@pytest.fixture(scope="module")
def valid(tmp_path_factory) -> dict:
    d = tmp_path_factory.mktemp("fuzz_valid")
    plane_dtm(d / "dtm.tif", size=40, dzdx=0.05)
    rng = np.random.default_rng(0)
    t, s = rng.uniform(20, 150, 120), rng.uniform(-5, 15, 120)
    MixtureOfExperts(n_experts=2, degree=2).fit(s, np.clip(5 + 2 * s + rng.normal(0, 2, 120), -100, 100), t).save(
        d / "model.json")
    poses = (SAMPLE / "poses.csv").read_text().splitlines()
    series = gzip.decompress((SAMPLE / "gts_series.csv.gz").read_bytes()).decode().splitlines()
    traverse = json.loads((SAMPLE / "traverse.geojson").read_text())
    traverse["features"] = traverse["features"][:3]
    files = {
        "poses.csv": ("\n".join(poses[:25]) + "\n").encode(),
        "gts_series.csv": ("\n".join(series[:200]) + "\n").encode(),
        "traverse.geojson": json.dumps(traverse).encode(),
        "drives.csv": b"drive_id,site,sol,slope_deg,slip_pct,length_m,heading_deg,x_start,y_start,x_end,y_end\n"
                      + b"".join(f"{i},s{i % 3},{500 + i},{i % 9 - 2}.5,{i * 3 % 60}.0,10.0,{i * 37 % 360},"
                                 f"{i}.0,0.0,{i + 10}.0,5.0\n".encode() for i in range(20)),
        "rems.csv": ("earth_date_time,mars_date_time,sol_number,max_ground_temp(°C),min_ground_temp(°C),"
                     "mean_pressure(Pa)\n" + "".join(f"Earth,Mars Month 6 - LS {150 + i}°,{500 + i},{-5 + i % 7},"
                                                     f"{-80 + i % 5},{870 + i}\n" for i in range(20))).encode(),
        "model.json": (d / "model.json").read_bytes(),
        "training.csv": ("site,sol,slope_deg,slip_pct,ti_gts,ti_themis\n" + "".join(
            f"s{i % 4},{500 + i},{i % 13 - 3}.5,{(i * 7) % 90 - 10}.25,{20 + i * 3}.0,{400 + i}.5\n"
            for i in range(30))).encode(),
        "scene.toml": b'[scene]\nname = "fuzz"\n\n[layers.dtm]\nplugin = "hirise_dtm"\npath = "dtm.tif"\n\n'
                      b'[layers.poses]\nplugin = "poses"\npath = "poses_valid.csv"\ncrs = "IAU_2015:49910"\n',
        "run.json": json.dumps({"gisslip_version": "0", "layers": {"dtm": {"plugin": "hirise_dtm", "path": "dtm.tif"}},
                                "models": {"m": "model.json"}, "default_model": "m", "files": {"t": "x.csv"},
                                "timings_s": {"a": 1.0}}).encode(),
    }
    import pandas as pd
    from localization_files import mmgis_waypoints, places_table

    waypoints = pd.read_csv(SAMPLE / "poses.csv").iloc[:20]
    files["localized_interp.csv"] = places_table(waypoints).to_csv(index=False, float_format="%.8f").encode()
    files["MSL_waypoints.json"] = json.dumps(mmgis_waypoints(waypoints)).encode()
    files["dtm.tif"] = (d / "dtm.tif").read_bytes()
    (d / "poses_valid.csv").write_bytes(files["poses.csv"])
    return {"dir": d, "files": files}


# Each entry of READERS makes its reader once per test. A layer's plugin class is looked up by
# its name there, not for each mutated file: the lookup reads the installed packages' entry points
# (tens of ms, uncached by design: gisslip.layer.plugins) and nothing of the file.
def _layer(plugin):
    def reader():
        from gisslip.layer import get_plugin

        cls = get_plugin(plugin)

        def read(path):
            layer = cls.open(path)
            if plugin == "gts_series":
                from gisslip.thermal.gts import validate_series

                validate_series(layer.data, source=str(path))
        return read
    return reader


def _raster():
    from gisslip.layer import get_plugin

    cls = get_plugin("hirise_dtm")
    return lambda path: cls.open(path).read()


def _rems(path):
    from gisslip.thermal.rems import read_rems_daily

    read_rems_daily(path)


def _training(path):
    from gisslip.slip.data import read_training_table

    read_training_table(path)


def _scene(path):
    from gisslip.scene import Scene

    Scene.open(path)


def _run(path):
    from gisslip.run import Run

    run = Run.open(path.parent)
    run.scene()
    run.model()


READERS = {
    "poses.csv": _layer("poses"),
    "localized_interp.csv": _layer("poses"),
    "MSL_waypoints.json": _layer("poses"),
    "drives.csv": _layer("drives"),
    "gts_series.csv": _layer("gts_series"),
    "rems.csv": lambda: _rems,
    "traverse.geojson": _layer("traverse"),
    "model.json": lambda: MixtureOfExperts.load,
    "training.csv": lambda: _training,
    "scene.toml": lambda: _scene,
    "run.json": lambda: _run,
    "dtm.tif": _raster,
}


@pytest.mark.parametrize("name", list(READERS))
def test_mutated_files_read_or_raise_a_gisslip_error(name, valid):
    d = valid["dir"]
    work = d / f"work_{Path(name).stem}"
    work.mkdir(exist_ok=True)
    for helper in ("dtm.tif", "model.json", "poses_valid.csv"):
        if not (work / helper).exists() and helper != name:
            shutil.copy(d / helper, work / helper)
    target = work / name
    read = READERS[name]()
    _check(read, target, valid["files"][name])  # the valid file itself reads
    seen = []

    @FUZZ
    @given(mutated(valid["files"][name]))
    def run(content):
        seen.append(1)
        _check(read, target, content)

    run()
    assert len(seen) >= EXAMPLES
