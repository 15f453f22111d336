"""Safety at every boundary, attacked for real: outputs that would replace inputs, SIGKILLs
mid-write, foreign websocket origins, connection churn, bad ports, listening sockets, and
oversized files. Real processes, signals, sockets and websocket clients; no mocks."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO
from process_signals import as_from_a_terminal, signal_when
from rasterio.transform import from_origin

from gisslip.errors import InputError
from gisslip.overwrite import OverwriteError
from gisslip.raster_io import write_raster
from gisslip.slip import MixtureOfExperts
from gisslip.testing import SCENE_CRS, plane_dtm, two_expert_model

SAMPLE = REPO / "sample_data"


def gisslip(*args, timeout=300, **kw):
    env = dict(os.environ, GISSLIP_PROGRESS="0")
    return subprocess.run([sys.executable, "-m", "gisslip.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, env=env, **kw)


def _sha(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _hidden(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


def _assert_refused(proc, out, inp, digests):
    assert proc.returncode == 1, (proc.returncode, proc.stdout, proc.stderr)
    err = proc.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("gisslip: error: "), proc.stderr  # one line, no traceback
    assert str(out) in err[0] and str(inp) in err[0] and "destroy the input" in err[0], err[0]
    for path, digest in digests.items():
        assert _sha(path) == digest, f"{path} changed"


# ----------------------------------------------------------------------------------------
# Inputs of a risk map
# ----------------------------------------------------------------------------------------
def _model() -> MixtureOfExperts:
    return two_expert_model(200)


def _ti_raster(path: Path, size_m: float) -> Path:
    n = 40
    res = size_m / n
    ti = np.linspace(30, 130, n * n, dtype=np.float32).reshape(n, n)
    return write_raster(path, ti, transform=from_origin(-size_m / 2, size_m / 2, res, res), crs=SCENE_CRS,
                        nodata=-1.0, plugin="themis_ti")


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    d = tmp_path_factory.mktemp("safety_small")
    plane_dtm(d / "dtm.tif", size=300, dzdx=0.05, dzdy=0.1)
    _ti_raster(d / "ti.tif", 300.0)
    _model().save(d / "model.json")
    return d


@pytest.fixture(scope="module")
def large(tmp_path_factory, small):
    """A 4000 x 4000 DTM: a risk map of it takes seconds, long enough to kill it anywhere."""
    d = tmp_path_factory.mktemp("safety_large")
    rng = np.random.default_rng(3)
    size = 4000
    z = (np.cumsum(rng.normal(0, 0.05, (size, size)), axis=0)).astype(np.float32)  # rough, so blocks compress slowly
    write_raster(d / "dtm.tif", z, transform=from_origin(-size / 2, size / 2, 1.0, 1.0), crs=SCENE_CRS,
                 nodata=-3.4e38, plugin="hirise_dtm")
    _ti_raster(d / "ti.tif", float(size))
    return d


# ----------------------------------------------------------------------------------------
# 1. No command writes over one of its inputs (links included)
# ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("target", ["--dtm", "--ti", "--model", "symlink to --dtm", "hard link to --dtm"])
def test_riskmap_refuses_an_output_that_is_an_input(small, tmp_path, target):
    inputs = {"--dtm": small / "dtm.tif", "--ti": small / "ti.tif", "--model": small / "model.json"}
    digests = {p: _sha(p) for p in inputs.values()}
    if target.startswith("symlink"):
        out = tmp_path / "risk.tif"
        out.symlink_to(inputs["--dtm"])
    elif target.startswith("hard link"):
        out = tmp_path / "risk.tif"
        os.link(inputs["--dtm"], out)
    else:
        out = inputs[target]
    proc = gisslip("riskmap", "--model", inputs["--model"], "--dtm", inputs["--dtm"], "--ti", inputs["--ti"],
                   "-o", out)
    _assert_refused(proc, out, inputs["--dtm"] if "link" in target else out, digests)
    assert _hidden(small) == []


def test_render_api_refuses_to_write_over_its_dtm(small):
    from gisslip.riskmap import render

    before = _sha(small / "dtm.tif")
    with pytest.raises(OverwriteError, match="dtm input"):
        render(small / "model.json", small / "dtm.tif", small / "ti.tif", small / "dtm.tif")
    assert _sha(small / "dtm.tif") == before


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    from test_export import make_run

    return make_run(tmp_path_factory.mktemp("safety_run"), size=200, n_footprints=10)


def _run_files(run_dir: Path) -> dict[Path, str]:
    return {p: _sha(p) for p in run_dir.rglob("*") if p.is_file()}


@pytest.mark.parametrize("name", ["drives_matched.gpkg", "footprints.gpkg"])
def test_export_refuses_to_write_over_a_file_of_the_run(run_dir, name):
    digests = _run_files(run_dir)
    out = run_dir / name
    proc = gisslip("export", run_dir, "-o", out)
    _assert_refused(proc, out, out, digests)


def test_export_side_outputs_refuse_to_write_over_the_scene_rasters(run_dir):
    scene = run_dir.parent / "scene"
    digests = {**_run_files(run_dir), **_run_files(scene)}
    proc = gisslip("export", run_dir, "-o", run_dir.parent / "x.gpkg", "--geotiff", scene)
    _assert_refused(proc, scene / "dtm.tif", scene / "dtm.tif", digests)


def test_export_api_refuses_layers_as_side_outputs(run_dir):
    from gisslip.export import export_geojson
    from gisslip.run import Run

    layers = Run.open(run_dir).scene().layers
    fp = layers["gts_footprints"]
    link = run_dir.parent / "web" / "gts_footprints.geojson"
    link.parent.mkdir(exist_ok=True)
    link.symlink_to(fp.path)
    before = _sha(fp.path)
    with pytest.raises(OverwriteError, match="gts_footprints"):
        export_geojson({"gts_footprints": fp}, link.parent)
    assert _sha(fp.path) == before


def test_rems_ti_refuses_to_write_over_its_csv(tmp_path):
    src = tmp_path / "daily.csv"
    src.write_text("sol,ls,max_ground_temp,min_ground_temp,pressure\n1,150,270,190,750\n")
    digests = {src: _sha(src)}
    _assert_refused(gisslip("rems-ti", src, "-o", src), src, src, digests)


def test_slip_report_refuses_to_write_over_its_table(tmp_path):
    rng = np.random.default_rng(0)
    table = tmp_path / "table2.md"  # the training table, under a name the report writes
    rows = ["site,sol,slope_deg,slip_pct,ti_gts,ti_themis"]
    rows += [f"s{i % 3},{500 + i},{rng.uniform(-5, 15):.2f},{rng.uniform(0, 60):.2f},{rng.uniform(30, 300):.1f},"
             f"{rng.uniform(300, 500):.1f}" for i in range(40)]
    table.write_text("\n".join(rows) + "\n")
    digests = {table: _sha(table)}
    _assert_refused(gisslip("slip-report", table, "-o", tmp_path, "--no-plots", "--max-experts", "0"),
                    table, table, digests)


def test_footprints_refuses_a_hard_link_to_its_poses(tmp_path):
    poses = tmp_path / "poses.csv"
    poses.write_bytes((SAMPLE / "poses.csv").read_bytes())
    out = tmp_path / "footprints.geojson"
    os.link(poses, out)
    digests = {poses: _sha(poses)}
    _assert_refused(gisslip("footprints", poses, "-o", out), out, poses, digests)


def test_route_refuses_to_write_over_its_path(small, tmp_path):
    import geopandas as gpd
    import shapely

    path = tmp_path / "plan.gpkg"
    gpd.GeoDataFrame(geometry=[shapely.LineString([(-50, -50), (50, 50)])], crs=SCENE_CRS).to_file(path)
    digests = {path: _sha(path), small / "dtm.tif": _sha(small / "dtm.tif")}
    proc = gisslip("route", "--model", small / "model.json", "--dtm", small / "dtm.tif", "--ti", small / "ti.tif",
                   "--path", path, "-o", path)
    _assert_refused(proc, path, path, digests)


def test_make_sample_refuses_to_write_over_its_traverse(tmp_path):
    trav = tmp_path / "traverse.geojson"
    trav.write_text('{"type": "FeatureCollection", "features": []}\n')
    digests = {trav: _sha(trav)}
    _assert_refused(gisslip("make-sample", "--traverse", trav, "-o", tmp_path), tmp_path / "traverse.geojson",
                    trav, digests)


# ----------------------------------------------------------------------------------------
# 2. A SIGKILL at any moment: the old output intact, the next run leaves no temporaries
# ----------------------------------------------------------------------------------------
def _temps(folder: Path, kind: str) -> bool:
    return any(p.name.startswith(".risk.tif.") and p.name.endswith(kind) for p in folder.iterdir())


@pytest.mark.slow
@pytest.mark.parametrize("scheduler", [None, "local"])
@pytest.mark.parametrize("moment", ["first blocks", "block pass", "COG copy"])
def test_sigkilled_riskmap_leaves_the_old_output_and_the_next_run_cleans_up(large, small, tmp_path, scheduler,
                                                                            moment):
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    out = out_dir / "risk.tif"
    out.write_bytes(b"an earlier risk map" * 1000)
    before = _sha(out)
    args = ["riskmap", "--model", small / "model.json", "--dtm", large / "dtm.tif", "--ti", large / "ti.tif",
            "-o", out] + (["--scheduler", scheduler, "--workers", "2"] if scheduler else [])
    proc = subprocess.Popen([sys.executable, "-m", "gisslip.cli", *map(str, args)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, env=dict(os.environ, GISSLIP_PROGRESS="0"))
    kind = ".part.tif" if moment == "COG copy" else ".blocks.tif"
    signal_when(proc, lambda: _temps(out_dir, kind), signal.SIGKILL, what=f"the {moment}",
                 delay_s=1.0 if moment == "block pass" else 0.0)
    left = _hidden(out_dir)
    assert left and all(f".{proc.pid}." in n for n in left), left  # the kill left its pid-tagged temporaries
    assert _sha(out) == before
    # the next run to the same output removes them, and writes the map
    again = gisslip("riskmap", "--model", small / "model.json", "--dtm", small / "dtm.tif", "--ti", small / "ti.tif",
                    "-o", out)
    assert again.returncode == 0, again.stderr
    assert sorted(p.name for p in out_dir.iterdir()) == ["risk.tif"]
    assert _sha(out) != before


@pytest.mark.slow
def test_sigterm_during_a_riskmap_unwinds_and_leaves_nothing(large, small, tmp_path):
    out = tmp_path / "risk.tif"
    out.write_bytes(b"an earlier risk map" * 1000)
    before = _sha(out)
    proc = subprocess.Popen([sys.executable, "-m", "gisslip.cli", "riskmap", "--model", str(small / "model.json"),
                             "--dtm", str(large / "dtm.tif"), "--ti", str(large / "ti.tif"), "-o", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ, GISSLIP_PROGRESS="0"))
    signal_when(proc, lambda: _temps(tmp_path, ".blocks.tif"), signal.SIGTERM, what="the block files", delay_s=0.5)
    assert proc.returncode == 130 and "interrupted" in proc.stderr.read()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["risk.tif"] and _sha(out) == before


def test_stale_temporaries_of_an_impossible_pid_or_a_reused_pid_are_removed(tmp_path):
    from gisslip._atomic import write_text_atomic

    target = tmp_path / "map.json"
    huge = tmp_path / ".map.json.abcd1234.99999999999.part.json"  # no such pid (beyond pid_t)
    huge.write_text("x")
    mine = tmp_path / f".map.json.efgh5678.{os.getpid()}.part.json"  # our pid, but older than this process
    mine.write_text("x")
    os.utime(mine, (1e9, 1e9))
    write_text_atomic(target, "{}")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["map.json"]


def test_next_export_removes_what_a_killed_export_left(run_dir, tmp_path):
    from test_export import _KILL_SCRIPT

    out = tmp_path / "run.gpkg"
    out.write_bytes(b"an earlier export" * 1000)
    # the small export can finish between seeing its temporary and the kill on a loaded
    # machine: its final rename waits, so the kill always finds the temporary there
    slow_rename = "import os, time\nrename = os.replace\nos.replace = lambda *a: (time.sleep(60), rename(*a))\n"
    script = slow_rename + _KILL_SCRIPT
    proc = subprocess.Popen([sys.executable, "-c", script, str(run_dir), str(out)], stderr=subprocess.PIPE,
                            env=dict(os.environ, GISSLIP_PROGRESS="0"))
    signal_when(proc, lambda: any(p.name.endswith(".part.gpkg") for p in tmp_path.iterdir()), signal.SIGKILL,
                 what="the export's temporary")
    assert _hidden(tmp_path)
    again = gisslip("export", run_dir, "-o", out)
    assert again.returncode == 0, again.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.gpkg"]


# ----------------------------------------------------------------------------------------
# 3. The viewer: origins, downloads, memory, ports
# ----------------------------------------------------------------------------------------
def _start_view(scene: Path, *extra: str) -> tuple[subprocess.Popen, str]:
    proc = subprocess.Popen([sys.executable, "-m", "gisslip.cli", "view", str(scene), "--port", "0", *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ, GISSLIP_PROGRESS="0"), preexec_fn=as_from_a_terminal)
    line = proc.stdout.readline().strip()
    if not line.startswith("viewer: http://"):
        proc.kill()
        raise AssertionError(f"no URL line: {line!r} {proc.stderr.read()}")
    return proc, line.split(" ", 1)[1]


def _stop(proc: subprocess.Popen) -> None:
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


@pytest.fixture(scope="module")
def viewer_scene(tmp_path_factory):
    from gisslip.viewer._synthetic import make_scene

    return make_scene(tmp_path_factory.mktemp("safety_viewer_scene"), size=120, res=2.5)


@pytest.fixture(scope="module")
def served(viewer_scene):
    proc, url = _start_view(viewer_scene)
    yield url
    _stop(proc)


def _ws_connect(url: str, **kw):
    import viser
    from websockets.sync.client import connect

    return connect(url.replace("http://", "ws://"), subprotocols=[f"viser-v{viser.__version__}"], max_size=None,
                   open_timeout=10, **kw)


def test_websocket_from_a_foreign_origin_is_refused(served):
    from websockets.exceptions import InvalidStatus

    with pytest.raises(InvalidStatus) as info:
        with _ws_connect(served, origin="http://evil.example") as ws:
            ws.recv(timeout=5)
    assert info.value.response.status_code == 403


def test_websocket_from_the_viewer_page_gets_the_scene(served):
    with _ws_connect(served, origin=served.rstrip("/")) as ws:
        first = ws.recv(timeout=20)
    assert len(first) > 10_000  # the scene's backlog


def test_dns_rebinding_host_is_refused(served):
    port = int(served.rstrip("/").rsplit(":", 1)[1])
    with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
        s.sendall((f"GET / HTTP/1.1\r\nHost: evil.example:{port}\r\nOrigin: http://evil.example:{port}\r\n"
                   "Upgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"
                   "Sec-WebSocket-Version: 13\r\nSec-WebSocket-Protocol: viser-v1\r\n\r\n").encode())
        status = s.recv(200).split(b"\r\n", 1)[0]
    assert b" 403 " in status, status


def _rss_mib(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise AssertionError("no VmRSS")


@pytest.mark.slow
def test_eighty_clients_coming_and_going_hold_no_memory():
    # 80 x 6 MB sent: a client's copy of the scene left behind would show as 480 MB
    proc, url = _start_view(SAMPLE)
    try:
        def cycle():
            with _ws_connect(url, origin=url.rstrip("/")) as ws:
                assert len(ws.recv(timeout=30)) > 1_000_000  # the whole sample scene, about 6 MB

        cycle()
        time.sleep(0.5)
        after_first = _rss_mib(proc.pid)
        peak = after_first
        for _ in range(79):
            cycle()
            peak = max(peak, _rss_mib(proc.pid))
        time.sleep(2.5)  # one pass of the viewer's memory janitor
        final = _rss_mib(proc.pid)
        print(f"viewer RSS: {after_first:.0f} MiB after the first client, peak {peak:.0f}, {final:.0f} after 80")
    finally:
        _stop(proc)
    assert final - after_first <= 150, (after_first, peak, final)  # what the clients held is freed


@pytest.mark.parametrize("args, words", [
    (["--port", "99999"], "expected a TCP port from 0 to 65535"),
    (["--port", "-1"], "expected a TCP port from 0 to 65535"),
    (["--port", "http"], "expected a TCP port from 0 to 65535"),
    (["--host", "no.such.host.invalid"], "expected a host name or address that resolves"),
])
def test_bad_port_or_host_is_a_usage_error_within_a_second(viewer_scene, args, words):
    t0 = time.monotonic()
    baseline = gisslip("view", "--help", timeout=30)  # the interpreter and the parser, on this machine now
    t1 = time.monotonic()
    proc = gisslip("view", viewer_scene, *args, timeout=30)
    elapsed = time.monotonic() - t1
    assert baseline.returncode == 0
    assert proc.returncode == 2 and words in proc.stderr, proc.stderr
    assert elapsed < (t1 - t0) + 1.0, (elapsed, t1 - t0)  # no retrying, no hang: within a second of --help


def test_a_busy_port_is_said_and_another_is_used(viewer_scene):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        proc = subprocess.Popen([sys.executable, "-m", "gisslip.cli", "view", str(viewer_scene), "--port", str(port)],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            line = proc.stdout.readline().strip()
        finally:
            _stop(proc)
        err = proc.stderr.read()
    assert f"port {port} was not free; listening on" in err, err
    assert line.startswith("viewer: http://127.0.0.1:") and not line.endswith(f":{port}/"), line


def test_no_gui_field_names_a_server_path(viewer_scene):
    from gisslip.scene import Scene
    from gisslip.viewer import Viewer

    # the shared panel is built by the same code as each browser's own, and built at start
    with Viewer(Scene.open(viewer_scene), per_browser=False) as v:
        handles = vars(v.gui)
        assert len(handles) > 10, sorted(handles)  # the panel is there: the check below is not vacuous
        texts = [h for h in handles.values() if type(h).__name__ == "GuiTextHandle"]
        assert texts == []
        assert "save_path" not in vars(v.gui)


# ----------------------------------------------------------------------------------------
# 4. Every endpoint of a --scheduler local run listens on loopback
# ----------------------------------------------------------------------------------------
@pytest.mark.slow
def test_scheduler_local_listens_on_loopback_only(large, small, tmp_path):
    import psutil

    args = ["riskmap", "--model", small / "model.json", "--dtm", large / "dtm.tif", "--ti", large / "ti.tif",
            "-o", tmp_path / "risk.tif", "--scheduler", "local", "--workers", "2"]
    proc = subprocess.Popen([sys.executable, "-m", "gisslip.cli", *map(str, args)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, env=dict(os.environ, GISSLIP_PROGRESS="0"))
    seen: set[tuple[str, int]] = set()
    try:
        root = psutil.Process(proc.pid)
        while proc.poll() is None:
            with __import__("contextlib").suppress(psutil.Error):
                for p in [root, *root.children(recursive=True)]:
                    for c in p.net_connections(kind="inet"):
                        if c.status == psutil.CONN_LISTEN:
                            seen.add((c.laddr.ip, c.laddr.port))
            time.sleep(0.02)
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait()
    assert proc.returncode == 0, proc.stderr.read()
    assert seen, "no listening socket seen: the dashboards should have been"
    exposed = sorted(a for a in seen if a[0] in ("0.0.0.0", "::") or not a[0].startswith(("127.", "::1")))
    assert exposed == [], exposed


# ----------------------------------------------------------------------------------------
# 5. Files read whole have a size cap
# ----------------------------------------------------------------------------------------
def test_an_oversized_model_json_is_refused_before_reading(small, tmp_path):
    big = tmp_path / "model.json"
    with open(big, "wb") as fh:
        fh.write(b"{")
        fh.truncate(17 << 20)  # sparse: 17 MiB on paper
    proc = gisslip("riskmap", "--model", big, "--dtm", small / "dtm.tif", "--ti", small / "ti.tif",
                   "-o", tmp_path / "r.tif")
    assert proc.returncode == 1 and "expected a model JSON of at most 16.0 MiB, found 17.0 MiB" in proc.stderr


def test_oversized_scene_manifest_and_run_index_are_refused(tmp_path):
    from gisslip.run import Run
    from gisslip.scene import Scene

    (tmp_path / "scene.toml").write_text("# " + "x" * (1 << 20) + "\n")
    with pytest.raises(InputError, match="at most 1.0 MiB"):
        Scene.open(tmp_path)
    (tmp_path / "run.json").write_text(json.dumps({"pad": "x" * (17 << 20)}))
    with pytest.raises(InputError, match="at most 16.0 MiB"):
        Run.open(tmp_path)
