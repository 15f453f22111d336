"""gisslip.digest: a file's SHA-256 read once while the file stays unchanged, never a stale one."""

from __future__ import annotations

import hashlib
import json
import os
import time

from gisslip.digest import RACY_NS, RUN_STORE, FileDigests


def _settled(path, data: bytes) -> None:
    """Write ``data`` and wait until the write is older than the racy window."""
    path.write_bytes(data)
    time.sleep(RACY_NS / 1e9 + 0.05)


def test_a_file_is_read_once_while_unchanged(tmp_path):
    path = tmp_path / "map.tif"
    _settled(path, os.urandom(3 << 20))
    digests = FileDigests()
    first = digests.hexdigest(path)
    assert first == hashlib.sha256(path.read_bytes()).hexdigest()
    assert digests.hexdigest(tmp_path / "." / "map.tif") == first  # the same file by another spelling
    assert digests.bytes_read == 3 << 20


def test_a_rewrite_in_place_at_the_same_size_and_time_is_read_again(tmp_path):
    path = tmp_path / "fits.csv"
    _settled(path, b"a" * 4096)
    digests = FileDigests()
    before = digests.hexdigest(path)
    st = path.stat()
    with open(path, "r+b") as fh:  # same inode, same size, the modification time put back
        fh.write(b"b")
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert (path.stat().st_size, path.stat().st_mtime_ns) == (st.st_size, st.st_mtime_ns)
    after = digests.hexdigest(path)
    assert after != before and after == hashlib.sha256(path.read_bytes()).hexdigest()
    assert digests.bytes_read == 2 * 4096


def test_a_file_just_written_is_not_remembered(tmp_path):
    """Within the racy window a write in the same clock tick would leave the identity as it was."""
    path = tmp_path / "new.gpkg"
    path.write_bytes(b"x" * 1000)
    digests = FileDigests()
    digests.hexdigest(path)
    digests.hexdigest(path)
    assert digests.bytes_read == 2000


def test_a_store_keeps_the_digests_for_the_next_process(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    kept, gone = run / "riskmap.tif", run / "old.tif"
    _settled(kept, b"k" * 10_000)
    gone.write_bytes(b"g" * 10)
    time.sleep(RACY_NS / 1e9 + 0.05)
    digests = FileDigests.of_run(run)
    expected = digests.hexdigest(kept)
    digests.hexdigest(gone)
    gone.unlink()
    digests.save()
    stored = json.loads((run / RUN_STORE).read_text())
    assert list(stored["files"]) == [str(kept)]  # a file no longer there is dropped
    again = FileDigests.of_run(run)
    assert again.hexdigest(kept) == expected and again.bytes_read == 0
    kept.write_bytes(b"K" * 10_000)  # replaced after the store was written: read again
    assert again.hexdigest(kept) == hashlib.sha256(b"K" * 10_000).hexdigest()


def test_a_damaged_store_is_ignored_and_an_unwritable_one_is_no_error(tmp_path):
    path = tmp_path / "a.bin"
    _settled(path, b"mars")
    store = tmp_path / "digests.json"
    store.write_text('{"version": 1, "files": {"x": [1]}}')
    digests = FileDigests(store)
    assert digests.hexdigest(path) == hashlib.sha256(b"mars").hexdigest()
    blocked = FileDigests(tmp_path / "a.bin" / "digests.json")  # its folder is a file
    blocked.hexdigest(path)
    blocked.save()
    assert path.read_bytes() == b"mars" and not list(tmp_path.glob(".*"))  # nothing written, no temporary


def test_kept_saves_the_runs_digests_only_after_a_block_that_ended_well(tmp_path):
    path = tmp_path / "riskmap.tif"
    _settled(path, b"r" * 100)
    failed = tmp_path / "failed"
    failed.mkdir()
    try:
        with FileDigests.kept(failed) as digests:
            digests.hexdigest(path)
            raise OSError("disk full")
    except OSError:
        pass
    assert not (failed / RUN_STORE).exists()
    given = FileDigests()
    with FileDigests.kept(tmp_path, given) as digests:
        assert digests is given
        digests.hexdigest(path)
    assert not (tmp_path / RUN_STORE).exists()  # a caller's digests are the caller's to save
    with FileDigests.kept(tmp_path) as digests:
        digests.hexdigest(path)
    assert str(path) in json.loads((tmp_path / RUN_STORE).read_text())["files"]
