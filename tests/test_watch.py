"""``gisslip run --watch``: products are read only once whole, each update prints its line, signals stop it cleanly.

The scene is the sample's, made from its REMS products (``gisslip init --rems``) of sols 700-799
and 900-982, with the drives of those sols: the morning before sol 983. The test copies sols
983 and 985 in as a download would (labels first, then the tables in two parts) and the
drives table with them, and checks the update a real ``gisslip run --watch`` process makes.
"""

from __future__ import annotations

import os
import queue
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from gisslip.history import load_history
from gisslip.runlock import LOCK_NAME, writer_lock
from gisslip.watch import Watcher, WatchSettings, not_ready, snapshot, watched_roots

sys.path.insert(0, str(Path(__file__).parent))
from process_signals import as_from_a_terminal  # noqa: E402

# its module fixtures are costly: one worker makes them once
pytestmark = pytest.mark.xdist_group("watch")

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "sample_data"
REMS = SAMPLE / "rems"
#: The sols the test brings in: 983 (a parking pose whose GTS saw nothing; Logans Pass drives) and 985 (one footprint).
NEW_SOLS = (983, 985)
CHAIN = {"models": '["single"]', "default_model": '"single_resampling"', "export": "false", "fig2_examples": "0",
         "tau": "0.6"}


def sol_folder(sol: int) -> Path:
    return REMS / f"SOL_{sol // 100 * 100:05d}_{sol // 100 * 100 + 99:05d}" / f"SOL{sol:05d}"


def write_drives(scene: Path, last_sol: int) -> None:
    import geopandas as gpd

    from gisslip.vector_io import write_vector

    drives = gpd.read_file(SAMPLE / "drives.gpkg")
    write_vector(drives[drives["sol"] <= last_sol], scene / "drives.gpkg", layer="drives")


def copy_products(dest: Path, sols: range | tuple[int, ...]) -> None:
    for sol in sols:
        src = sol_folder(sol)
        if src.is_dir():
            shutil.copytree(src, dest / src.parent.name / src.name)


@pytest.fixture(scope="module")
def scene(tmp_path_factory) -> Path:
    """The sample scene from its REMS products, cut before sol 983, with a quick chain (single model, no export)."""
    root = tmp_path_factory.mktemp("watch") / "scene"
    products = root / "products"
    copy_products(products, (*range(700, 800), *range(900, 983)))
    for name in ("dtm.tif", "themis_ti.tif", "terrain_classes.tif"):
        shutil.copy(SAMPLE / name, root / name)
    write_drives(root, 982)
    proc = subprocess.run([sys.executable, "-m", "gisslip.cli", "init", str(root), "--dtm", str(root / "dtm.tif"),
                           "--ti", str(root / "themis_ti.tif"), "--classes", str(root / "terrain_classes.tif"),
                           "--drives", str(root / "drives.gpkg"), "--rems", str(products)],
                          capture_output=True, text=True, env={**os.environ, "GISSLIP_PROGRESS": "0"}, timeout=300)
    assert proc.returncode == 0, proc.stderr
    manifest = root / "scene.toml"
    keys = [ln.split(" = ")[0] for ln in manifest.read_text().splitlines()]
    manifest.write_text("\n".join(f"{k} = {CHAIN[k]}" if k in CHAIN else ln
                                  for k, ln in zip(keys, manifest.read_text().splitlines(), strict=True)) + "\n")
    assert 'rems_products = "products"' in manifest.read_text()
    return root


class Lines:
    """A child's stdout, line by line, read by a thread (so a test can wait for a line)."""

    def __init__(self, proc: subprocess.Popen):
        self.proc, self.lines, self.queue = proc, [], queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.queue.put(line.rstrip("\n"))

    def wait_for(self, start: str, timeout: float = 600.0) -> str:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                line = self.queue.get(timeout=0.2)
            except queue.Empty:
                if self.proc.poll() is not None and self.queue.empty():
                    raise AssertionError(f"watch ended (exit {self.proc.returncode}) before {start!r}: "
                                         f"{self.lines} {self.proc.stderr.read()}") from None
                continue
            self.lines.append(line)
            if line.startswith(start):
                return line
        raise AssertionError(f"no line {start!r} in {timeout} s: {self.lines}")

    def drain(self) -> list[str]:
        while not self.queue.empty():
            self.lines.append(self.queue.get())
        return self.lines


def start_watch(scene: Path, run: Path, cache: Path) -> tuple[subprocess.Popen, Lines]:
    env = {**os.environ, "GISSLIP_PROGRESS": "0", "GISSLIP_CACHE": str(cache)}
    proc = subprocess.Popen([sys.executable, "-m", "gisslip.cli", "run", str(scene), "-o", str(run), "--watch",
                             "--poll", "0.2", "--settle", "1.0"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env, preexec_fn=as_from_a_terminal)
    return proc, Lines(proc)


def assert_released(run: Path) -> None:
    assert not (run / LOCK_NAME).exists()
    with writer_lock(run):  # a new writer gets the folder at once
        pass
    assert not [p.name for p in run.iterdir() if p.name.startswith(".")]  # no temporaries left


@pytest.mark.slow
def test_watch_updates_on_a_new_sol_and_stops_cleanly(scene, tmp_path):
    run, cache = tmp_path / "run", tmp_path / "cache"
    proc, out = start_watch(scene, run, cache)
    try:
        first = out.wait_for("update 1: ")
        assert "first run" in first and "31 footprints" in first
        out.wait_for("watch: waiting for new products")
        products = scene / "products"
        # a download in parts: the labels first, then half of each table, then the rest
        halves = {}
        for sol in NEW_SOLS:
            src = sol_folder(sol)
            dest = products / src.parent.name / src.name
            dest.mkdir(parents=True)
            for f in sorted(src.iterdir()):
                if f.name.endswith(".TAB.gz"):
                    data = f.read_bytes()
                    (dest / f.name).write_bytes(data[: len(data) // 2])
                    halves[dest / f.name] = data
                else:
                    shutil.copy(f, dest / f.name)
        waiting = out.wait_for("watch: waiting for ", timeout=60)
        assert "cannot read the table" in waiting or "shorter than its label says" in waiting
        time.sleep(1.5)
        assert not [ln for ln in out.drain() if ln.startswith("update 2")]  # nothing read half written
        for path, data in halves.items():
            path.write_bytes(data)
        write_drives(scene, 985)
        second = out.wait_for("update 2: ")
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=60) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert out.drain()[-1] == "watch: stopped after 2 updates"
    history = load_history(run)
    assert [e.update for e in history] == [1, 2]
    assert second.startswith(f"update 2: {history[1].summary} (")  # the line is the history's summary
    assert "1 footprint" in second and "model refitted" in second
    assert history[1].sols_added == [983, 985] and history[1].footprints_added == 1
    drift = history[1].drift  # sol 983's drives in sand that matching keeps (4 of 8), against update 1's model
    assert history[1].model_refitted and drift is not None and drift["n_drives"] == 4
    assert set(drift["by_sol"]) == {"983"} and drift["model"] == "single_resampling"
    assert_released(run)


@pytest.mark.slow
def test_sigterm_during_an_update_finishes_it_then_stops(scene, tmp_path):
    run, cache = tmp_path / "run", tmp_path / "cache"
    proc, out = start_watch(scene, run, cache)
    try:
        out.wait_for("watch: waiting for new products")
        write_drives(scene, 990)  # a new drives table: one update
        lock = run / LOCK_NAME
        deadline = time.monotonic() + 60
        while not lock.exists() and time.monotonic() < deadline:
            time.sleep(0.01)
        assert lock.exists(), out.drain()
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=600) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    lines = out.drain()
    assert any(ln.startswith("watch: SIGTERM: stopping when this update is complete") for ln in lines), lines
    assert any(ln.startswith("update 2: ") for ln in lines) and lines[-1] == "watch: stopped after 2 updates"
    assert [e.update for e in load_history(run)] == [1, 2]
    assert_released(run)


def test_a_product_is_ready_only_whole_and_paired(tmp_path):
    src = sol_folder(985)
    rmd_xml = next(src.glob("*RMD*.xml"))
    rmd_tab = next(src.glob("*RMD*.TAB.gz"))
    shutil.copy(rmd_xml, tmp_path / rmd_xml.name)
    assert "not beside it" in not_ready(tmp_path / rmd_xml.name)
    data = rmd_tab.read_bytes()
    (tmp_path / rmd_tab.name).write_bytes(data[:-20])
    assert "cannot read the table" in not_ready(tmp_path / rmd_tab.name)  # the table, checked by its label
    (tmp_path / rmd_tab.name).write_bytes(data)
    assert not_ready(tmp_path / rmd_tab.name) == "waiting for its ADR product"
    for f in src.glob("*ADR*"):
        shutil.copy(f, tmp_path / f.name)
    assert not_ready(tmp_path / rmd_xml.name) is None and not_ready(tmp_path / rmd_tab.name) is None
    lone = tmp_path / "lone"
    lone.mkdir()
    shutil.copy(rmd_tab, lone / rmd_tab.name)
    assert not_ready(lone / rmd_tab.name) == "waiting for its label"
    (tmp_path / "notes.txt").write_text("x")
    assert not_ready(tmp_path / "notes.txt") is None


def test_a_pds3_table_longer_than_its_label_waits(tmp_path):
    src = sol_folder(985)
    adr_lbl = next(src.glob("*ADR*.LBL"))
    adr_tab = next(src.glob("*ADR*.TAB.gz"))
    shutil.copy(adr_lbl, tmp_path / adr_lbl.name)
    shutil.copy(next(src.glob("*ADR*.xml")), tmp_path / adr_lbl.with_suffix(".xml").name)  # the PDS3 label's columns
    import gzip

    (tmp_path / adr_tab.name).write_bytes(gzip.compress(gzip.decompress(adr_tab.read_bytes()) + b" " * 152))
    assert "longer than its label says" in not_ready(tmp_path / adr_lbl.name)


def test_watcher_waits_for_a_file_to_settle(tmp_path):
    (tmp_path / "a.csv").write_text("x\n")
    watcher = Watcher([tmp_path], settings=WatchSettings(poll_s=0.05, settle_s=0.5))
    assert watcher.poll() is None  # nothing changed
    (tmp_path / "b.csv").write_text("1\n")
    (tmp_path / ".b.csv.1234abcd.99.part.csv").write_text("temporary")  # an atomic writer's: never read
    assert watcher.poll() is None and watcher.waiting == {tmp_path / "b.csv": "still being written"}
    time.sleep(0.3)
    with open(tmp_path / "b.csv", "a") as fh:  # still growing
        fh.write("2\n")
    assert watcher.poll() is None
    time.sleep(0.3)
    assert watcher.poll() is None  # 0.3 s since the last change: not yet
    time.sleep(0.35)
    changes = watcher.poll()
    assert changes is not None and list(changes) == [tmp_path / "b.csv"]
    watcher.accept(changes)
    (tmp_path / "a.csv").unlink()
    assert watcher.poll() == {tmp_path / "a.csv": None}  # a removal is ready at once


def test_watched_roots_are_the_scene_its_layer_folders_and_products(tmp_path):
    from gisslip.scene import write_manifest

    scene, elsewhere = tmp_path / "scene", tmp_path / "data"
    scene.mkdir(), elsewhere.mkdir()
    (scene / "run").mkdir()
    (scene / "run" / "x.tif").write_text("output")
    write_manifest(scene, {"dtm": {"plugin": "hirise_dtm", "path": str(elsewhere / "dtm.tif")},
                           "drives": {"plugin": "drives", "path": "drives.gpkg"}},
                   scene={"rems_products": str(tmp_path / "products")})
    assert watched_roots(scene) == [scene.resolve(), elsewhere.resolve(), (tmp_path / "products").resolve()]
    assert set(snapshot([scene], skip=[scene / "run"])) == {scene / "scene.toml"}


def test_a_signal_just_after_an_update_line_still_counts_that_update(tmp_path):
    """Ctrl-C as soon as an update's line is out (as a user or a script reading the output
    would send it): the update is counted, and the watch stops with exit 0."""
    from gisslip.watch import watch_run

    assert threading.current_thread() is threading.main_thread()  # signals reach only the main thread
    lines: list[str] = []

    def log(line: str) -> None:
        lines.append(line)
        if line.startswith("update 1: "):
            os.kill(os.getpid(), signal.SIGINT)

    code = watch_run(tmp_path, tmp_path / "run", lambda: "update 1: first run", log=log,
                     settings=WatchSettings(poll_s=0.05, settle_s=0.1))
    assert code == 0
    assert lines[-1] == "watch: stopped after 1 update", lines
    assert any(ln.startswith("watch: SIGINT: stopping when this update is complete") for ln in lines), lines
