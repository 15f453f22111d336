"""What an update of a run keeps: per-item content keys, and the rows of items whose inputs did not change.

A run folder is updated in place when the scene gains sols: the chain's per-footprint steps
(casting the footprints, fitting their TI) do only the footprints whose own inputs changed
and keep the rows of the others from the run's earlier output. Each item (a footprint) has
a content key: a hash of its own input rows (its observation and pose; its cast footprint
and GTS samples) and of what every item shares (the DTM, the settings, gisslip's version).
The keys of the last update live in ``RUN/cache/<step>.json``, written before ``run.json``
records the step; a missing or unreadable key file means every item is done again.

The rows kept are the earlier output's, read back from the file; the rows done again are
put back in the order a fresh run makes, with the earlier output's column types, so an
updated output equals a fresh run's (``tests/test_incremental.py``).
"""

from __future__ import annotations

import contextlib
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from gisslip._atomic import write_text_atomic

__all__ = ["ItemKeys", "row_keys", "group_keys", "merge_items", "CACHE_DIR"]

#: The run's folder of per-item keys (one JSON file per step).
CACHE_DIR = "cache"


def _frame_hashes(frame: pd.DataFrame) -> np.ndarray:
    """A uint64 per row over every column's value (geometries by their WKB)."""
    import shapely

    plain = pd.DataFrame({c: frame[c].to_numpy() for c in frame.columns if c != "geometry"}, index=frame.index)
    if "geometry" in frame.columns:
        plain["geometry"] = [bytes(b) if b is not None else b"" for b in shapely.to_wkb(np.asarray(frame.geometry))]
    return pd.util.hash_pandas_object(plain, index=False).to_numpy(np.uint64)


def row_keys(frame: pd.DataFrame, shared: str) -> list[str]:
    """One key per row: the row's values and ``shared`` (what every row's result depends on)."""
    return [f"{shared}:{h:016x}" for h in _frame_hashes(frame).tolist()]


def group_keys(frame: pd.DataFrame, by: str) -> dict[Any, str]:
    """One hash per value of ``by`` over its rows, in their order (a footprint's GTS samples)."""
    if frame.empty:
        return {}
    h = _frame_hashes(frame)
    ids = frame[by].to_numpy()
    order = np.argsort(ids, kind="stable")
    ids, h = ids[order], h[order]
    starts = np.flatnonzero(np.r_[True, ids[1:] != ids[:-1]])
    pos = np.arange(ids.size) - np.repeat(starts, np.diff(np.r_[starts, ids.size]))
    with np.errstate(over="ignore"):  # mixing by position: wrapping arithmetic is the point
        mixed = h * np.uint64(0x9E3779B97F4A7C15) + pos.astype(np.uint64) * np.uint64(0xBF58476D1CE4E5B9)
    sums = np.add.reduceat(mixed, starts)
    counts = np.diff(np.r_[starts, ids.size])
    return {k.item() if hasattr(k, "item") else k: f"{s:016x}{n:x}"
            for k, s, n in zip(ids[starts], sums.tolist(), counts.tolist(), strict=True)}


class ItemKeys:
    """The per-item keys a step recorded in its run folder (``RUN/cache/<step>.json``)."""

    def __init__(self, run_dir: Path, step: str):
        self.path = Path(run_dir) / CACHE_DIR / f"{step}.json"

    def load(self) -> dict[str, str]:
        try:
            items = json.loads(self.path.read_text()).get("items", {})
        except (OSError, ValueError, AttributeError):
            return {}
        return {str(k): str(v) for k, v in items.items()} if isinstance(items, dict) else {}

    def save(self, items: dict[str, str]) -> None:
        write_text_atomic(self.path, json.dumps({"items": items}, sort_keys=True) + "\n")


def merge_items(ids: pd.Series, keys: list[str], previous: dict[str, str], earlier: Callable[[], Any],
                id_column: str, compute: Callable[[np.ndarray], Any]) -> tuple[Any, dict[str, int]]:
    """The output rows of ``ids`` (in that order): an earlier row where its key is unchanged,
    else a row of ``compute(mask)`` (the items to do).

    ``earlier()`` reads the earlier output (None when there is none); its rows are matched
    by ``id_column``. Returns the rows and the counts ``{"kept": ..., "done": ...}``.
    """
    names = ids.astype(str).to_numpy()
    same = np.array([previous.get(n) == k for n, k in zip(names, keys, strict=True)], bool)
    old = earlier() if same.any() else None
    if old is not None:
        have = set(old[id_column].astype(str))
        same &= np.isin(names, list(have))
    else:
        same[:] = False
    todo = ~same
    new = compute(todo) if todo.any() else None
    if old is None:
        return new, {"kept": 0, "done": int(todo.sum())}
    kept = old[old[id_column].astype(str).isin(set(names[same]))]
    if new is None:
        parts = [kept]
    else:
        new = new[list(old.columns)] if set(old.columns) == set(new.columns) else new
        for c in new.columns:  # the earlier output's types (a GeoPackage reads ints and bools back its own way)
            if c in kept.columns and c != "geometry" and new[c].dtype != kept[c].dtype:
                try:
                    new[c] = new[c].astype(kept[c].dtype)
                except (TypeError, ValueError):
                    pass
        parts = [kept, new]
    merged = pd.concat(parts, ignore_index=True)
    order = pd.Index(merged[id_column].astype(str)).get_indexer(names)
    out = merged.iloc[order[order >= 0]].reset_index(drop=True)  # an item its step dropped stays out
    if hasattr(kept, "crs") and kept.crs is not None:
        import geopandas as gpd

        out = gpd.GeoDataFrame(out, geometry="geometry", crs=kept.crs)
    return out, {"kept": int(same.sum()), "done": int(todo.sum())}


def footprint_state(path: Path) -> dict[str, str]:
    """Each footprint of a fitted footprint file as a map sees it: ``"<hash>|xmin,ymin,xmax,ymax"``
    (a hash of its polygon, TI, TI interval (a map with uncertainty reads it) and terrain class,
    and its bounds)."""
    import geopandas as gpd
    import shapely

    frame = gpd.read_file(path)
    cols = [c for c in ("ti", "ti_low", "ti_high", "ti_level", "terrain_class", "geometry") if c in frame.columns]
    hashes = _frame_hashes(frame[cols])
    bounds = shapely.bounds(np.asarray(frame.geometry))
    return {str(i): f"{h:016x}|" + ",".join(repr(float(v)) for v in b)
            for i, h, b in zip(frame["footprint_id"].tolist(), hashes.tolist(), bounds, strict=True)}


def changed_bounds(before: dict[str, str], after: dict[str, str], grow_m: float) -> np.ndarray:
    """Bounds (grown by ``grow_m``) of every footprint that came, went or changed, as it was and as it is."""
    boxes = []
    for fid in set(before) | set(after):
        if before.get(fid) == after.get(fid):
            continue
        for state in (before.get(fid), after.get(fid)):
            if state is not None:
                b = np.array([float(v) for v in state.split("|", 1)[1].split(",")])
                if np.all(np.isfinite(b)):
                    boxes.append(b + np.array([-grow_m, -grow_m, grow_m, grow_m]))
    return np.array(boxes, np.float64).reshape(-1, 4)


def map_change(before: Path | None, after: Path) -> dict[str, float]:
    """``cells_changed`` (cells whose expected slip differs, NaN against a value counted) and
    ``mean_slip_pct`` (of the new map), from band 1 of two maps on one grid, read in strips."""
    import rasterio
    from rasterio.windows import Window

    changed, total, n = 0, 0.0, 0
    with contextlib.ExitStack() as stack:
        new = stack.enter_context(rasterio.open(after))
        old = stack.enter_context(rasterio.open(before)) if before is not None and before.exists() else None
        same_grid = old is not None and (old.width, old.height) == (new.width, new.height)
        for row in range(0, new.height, 1024):
            win = Window(0, row, new.width, min(1024, new.height - row))
            b = new.read(1, window=win)
            finite = np.isfinite(b)
            total += float(b[finite].sum(dtype=np.float64))
            n += int(finite.sum())
            if same_grid:
                a = old.read(1, window=win)  # type: ignore[union-attr]
                changed += int(np.count_nonzero(~((a == b) | (np.isnan(a) & np.isnan(b)))))
            else:
                changed += b.size
    return {"cells_changed": changed, "mean_slip_pct": round(total / n, 4) if n else float("nan")}


def sols_of(*frames: Any) -> list[int]:
    """Every sol of the tables given (those with a ``sol`` column), sorted."""
    sols: set[int] = set()
    for frame in frames:
        if frame is not None and "sol" in frame.columns:
            sols.update(int(s) for s in np.unique(pd.to_numeric(frame["sol"], errors="coerce").dropna()))
    return sorted(sols)


def thresholds_of(index: dict[str, Any]) -> dict[str, float | None]:
    """The learned TI threshold of each Table II model (resampling mode) a run index records."""
    table2 = index.get("steps", {}).get("slip_report", {}).get("summary", {}).get("table2", {})
    out = {}
    for name, modes in (table2.get("thresholds") or {}).items():
        if isinstance(modes, dict):
            out[name] = modes.get("resampling")
    return out


def update_entry(before: dict[str, Any], after: dict[str, Any], outcomes: dict[str, str], sols: list[int],
                 riskmaps: dict[str, dict[str, float]]) -> dict[str, Any]:
    """The record of one update (SPEC27's UpdateRecord fields, drift left to the loop): what came, what was kept."""
    import datetime

    generation = int(before.get("generation", 0)) + 1
    sols_added = sorted(set(sols) - set(before.get("sols", []))) if before.get("sols") is not None else sols
    fits = after.get("steps", {}).get("ti_fits", {}).get("summary", {})
    old_t, new_t = thresholds_of(before), thresholds_of(after)
    thresholds = {m: [old_t.get(m), t] for m, t in new_t.items() if t is not None}
    refitted = outcomes.get("slip_report") not in (None, "reused")
    kept = int(fits.get("kept", 0)) if outcomes.get("ti_fits") != "reused" else int(fits.get("n", 0))
    added = int(fits.get("done", fits.get("n", 0))) if outcomes.get("ti_fits") != "reused" else 0
    parts = [f"{len(sols_added)} sols added" if len(sols_added) != 1 else f"sol {sols_added[0]} added"]
    if not before.get("generation") and not before.get("steps"):
        parts = [f"first run: {len(sols)} sols"]
    parts.append(f"{added} footprints" if added != 1 else "1 footprint")
    parts.append("model refitted" if refitted else "model kept")
    for model, (old, new) in thresholds.items():
        if "gts" in model and old is not None and new is not None and round(old) != round(new):
            parts.append(f"GTS threshold {old:.0f} -> {new:.0f}")
    return {"update": generation, "time": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "sols_added": sols_added, "footprints_added": added, "footprints_kept": kept, "model_refitted": refitted,
            "thresholds": thresholds, "riskmaps": riskmaps, "drift": None, "steps": outcomes,
            "summary": parts[0] + ": " + ", ".join(parts[1:])}


@contextlib.contextmanager
def kept_old(paths: list[Path]):
    """Yield, per path, a hard link to the file as it is (None where there is none), removed
    on leaving: the old map stays readable for a comparison after a render renamed the new over it."""
    import os
    import tempfile

    links: list[Path | None] = []
    try:
        for p in paths:
            if p.exists():
                fd, name = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".old", dir=p.parent)
                os.close(fd)
                os.unlink(name)
                os.link(p, name)
                links.append(Path(name))
            else:
                links.append(None)
        yield links
    finally:
        for link in links:
            if link is not None:
                link.unlink(missing_ok=True)
