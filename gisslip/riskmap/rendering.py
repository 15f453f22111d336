"""The public render: inputs checked, blocks computed where the options say, the files written."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from gisslip._atomic import reporting_disk_full
from gisslip.errors import InputError
from gisslip.overwrite import input_file, refuse_overwrite
from gisslip.progress import bar
from gisslip.riskmap.bands import (
    FLAG_CLASS_NOT_MODELLED,
    FLAG_DTM_NODATA,
    FLAG_EDGE,
    FLAG_TI_NODATA,
    FLAGS,
    N_FLAG_VALUES,
    NO_PREDICTION,
    OUT_OF_DOMAIN,
)
from gisslip.riskmap.block import Window, block_windows
from gisslip.riskmap.encode import EncodedBlock
from gisslip.riskmap.job import Job, prepare
from gisslip.riskmap.options import Layout, ModelLike, RasterLike, RenderKeywords, RenderOptions
from gisslip.riskmap.reuse import Update, compatible, reuse_block, reused_windows
from gisslip.riskmap.schedule import dask_client, run_dask, run_local, worker_count
from gisslip.riskmap.state import BlockState
from gisslip.riskmap.ti import RasterSource, describe_ti
from gisslip.riskmap.writer import COMPRESS, BlockWriter, output_paths

if TYPE_CHECKING:
    from typing_extensions import Unpack


@dataclasses.dataclass(frozen=True)
class RiskMap:
    """What :func:`render` wrote.

    Attributes
    ----------
    paths : dict
        Heading (degrees, or ``"worst"``) -> output file.
    n_cells : int
        Cells of the DTM grid.
    seconds : dict
        Wall time of the block pass (read, slope, TI, kernel, tiles compressed and laid out,
        overviews) and of the COG step (header and overviews put in front of the data), seconds.
    flag_counts : dict
        Heading -> {flag name: cells with that flag set, "predicted": cells with a value}.
    settings : dict
        The run's settings (also in each file's metadata).
    """

    paths: dict
    n_cells: int
    seconds: dict
    flag_counts: dict
    settings: dict

    def summary(self) -> dict:
        """A JSON-ready summary (paths as strings)."""
        return {"paths": {str(k): str(v) for k, v in self.paths.items()}, "n_cells": self.n_cells,
                "seconds": self.seconds, "flag_counts": {str(k): v for k, v in self.flag_counts.items()},
                "settings": self.settings}

    def _repr_html_(self) -> str:
        """Jupyter's view: the files, cells predicted, and the first map's thumbnail with its legend."""
        from gisslip.notebook import riskmap_html

        return riskmap_html(self)


def render(model: ModelLike, dtm: RasterLike, ti: Any = None, output: str | os.PathLike[str] = "slip_risk.tif", *,
           classes: RasterLike | None = None, options: RenderOptions | None = None, update: Update | None = None,
           **keywords: Unpack[RenderKeywords]) -> RiskMap:
    """Render a slip-risk map of every DTM cell (see :mod:`gisslip.riskmap` for bands and flags).

    Parameters
    ----------
    model : MixtureOfExperts, ClosedForm or path
        The fitted sand slip model (a ``MixtureOfExperts`` JSON file written by ``save``).
    dtm : path or RasterLayer
        Elevations, metres, in a projected Mars CRS; the output grid.
    ti : path, RasterLayer, GeoDataFrame or VectorLayer, optional
        Thermal inertia (J m^-2 K^-1 s^-1/2): a raster, resampled to the DTM grid with
        ``ti_resampling``; or GTS footprints with a ``ti`` column (and ``terrain_class``).
        Needed unless every model is slope-only.
    output : path
        Output file (a COG). With several headings, one file per heading:
        ``OUT_h90.tif``, ``OUT_worst.tif``, ... beside it.
    classes : path or RasterLayer, optional
        Terrain classes (nearest-neighbour onto the DTM grid).
    options : RenderOptions, optional
        Every setting at once (:class:`~gisslip.riskmap.options.Prediction`: ``heading``,
        ``limit_pct``, ``class_models``, ``footprint_max_distance_m``, ``ti_resampling``,
        ``slope_mode``, ``out_of_domain``, ``rover_length_m``, ``uncertainty``, ``ti_rel_error``,
        ``dtm_vertical_precision_m``, ``parameter_uncertainty``;
        :class:`~gisslip.riskmap.options.Layout`: ``block_size``, ``cog``, ``compress``,
        ``slope_bands``; :class:`~gisslip.riskmap.options.Execution`: ``scheduler``,
        ``n_workers``, ``threads``; each documented there).
    update : Update, optional
        The maps as they are and the areas whose cells may have changed
        (:mod:`gisslip.riskmap.reuse`): the blocks outside those areas are taken from the old
        maps (their tiles copied, not computed); the files equal a fresh render's. Ignored
        (every block computed) on a dask cluster, or when an old map's grid, bands or layout
        differ from this render's.
    **keywords
        Any of those settings by name (``heading=90.0, cog=False``), replacing its field of ``options``.

    Returns
    -------
    RiskMap

    Raises
    ------
    gisslip.errors.InputError, gisslip.errors.CRSError
        Missing files, non-Mars or geographic DTM CRS, bad options.
    """
    opts = RenderOptions.of(options, **keywords)
    layout = _checked_layout(opts)
    job = dataclasses.replace(prepare(model, dtm, ti, classes, opts.prediction), slope_bands=bool(layout.slope_bands))
    targets = output_paths(Path(output), job.headings)
    refuse_overwrite(targets, _input_paths(model, dtm, ti, classes, opts.prediction.class_models))
    settings = _settings(model, job, opts)
    tags = [{"GISSLIP_LAYER": "slip_risk", "GISSLIP_HEADING_DEG": str(h), "GISSLIP_SETTINGS": json.dumps(settings),
             "GISSLIP_FLAGS": json.dumps(FLAGS), "GISSLIP_BANDS": json.dumps([b[0] for b in job.bands])}
            for h in job.headings]
    t0 = time.perf_counter()
    named = str(targets[0]) + (f" (and {len(targets) - 1} more maps)" if len(targets) > 1 else "")
    with reporting_disk_full(named):  # a full disk said in one line, naming the map
        writer = BlockWriter(targets, job.grid, tags, bands=job.bands, compress=layout.compress, cog=layout.cog,
                             predictor=job.uncertainty is not None)
        counts = _block_pass(job, writer, opts, update)
        t1 = time.perf_counter()
        writer.finish()
    t2 = time.perf_counter()
    return RiskMap(dict(zip(job.headings, targets, strict=True)), job.grid.width * job.grid.height,
                   {"blocks": t1 - t0, "cog": t2 - t1, "total": t2 - t0, "reused_blocks": writer.reused}, counts,
                   settings)


def _checked_layout(opts: RenderOptions) -> Layout:
    """The options' file layout, its compression and block size checked."""
    layout = opts.layout
    if layout.compress not in COMPRESS:
        raise InputError(f"expected one of {sorted(COMPRESS)}, got {layout.compress!r}", source="compress")
    if not (isinstance(layout.block_size, int) and layout.block_size > 0):
        raise InputError(f"expected a positive block size in cells, got {layout.block_size!r}", source="block_size")
    return layout


def _block_pass(job: Job, writer: BlockWriter, opts: RenderOptions, update: Update | None) -> dict:
    """Every block computed (here or on the cluster; or taken from the maps an ``update``
    replaces) and written; returns the flag counts per heading."""
    grid, run = job.grid, opts.execution
    state = BlockState()
    try:
        with contextlib.ExitStack() as stack:
            client, kthreads = (None, None) if run.scheduler is None else stack.enter_context(
                dask_client(run.scheduler, run.n_workers))
            # as many blocks per row as workers (or a multiple) where a block width allows
            windows = block_windows(grid, opts.layout.block_size, balance=1 if client is None else worker_count(client),
                                    planes=len(job.headings) * len(job.bands))
            writer.open(windows, placed=client is not None)  # workers write their own tiles
            with bar(desc="slip risk", total=grid.width * grid.height, unit="cell") as pbar:
                if client is None:
                    reuse = _reuse(update, job, windows, writer)
                    writer.reused = len(reuse[1]) if reuse else 0
                    run_local(job, state, windows, writer, pbar, run.threads, reuse)
                else:
                    run_dask(job, state, windows, writer, pbar, client, kthreads)
        writer.close_blocks()
        counts = {h: flag_summary(fc, job.strict) for h, fc in zip(job.headings, writer.flag_counts, strict=True)}
        require_predictions(counts, job, writer.flag_counts)  # a map without one predicted cell is not a result
    except BaseException as exc:
        writer.abort(exc)
        raise
    finally:
        state.close()
    return counts


def _reuse(update: Update | None, job: Job, windows: Sequence[Window], writer: BlockWriter
           ) -> tuple[Callable[[Window], EncodedBlock], set[Window]] | None:
    """The function that takes a block from the old maps, and the blocks it may take (None: compute all)."""
    if update is None or len(update.previous) != len(job.headings) or not compatible(update, job.grid, job.bands,
                                                                                        writer.layout):
        return None
    names = [b[0] for b in job.bands]
    flags_band = names.index("flags")
    return (lambda w: reuse_block(update, w, writer.layout, len(names), flags_band),
            reused_windows(windows, job.grid, update.changed))


def _settings(model: ModelLike, job: Job, opts: RenderOptions) -> dict:
    """The run's settings, as each file's metadata records them."""
    grid, p = job.grid, opts.prediction
    scheduler = opts.execution.scheduler
    return {
        "model": str(model) if isinstance(model, (str, os.PathLike)) else type(model).__name__,
        "dtm": grid.path, "ti": describe_ti(job.ti), "classes": None if job.classes is None else job.classes.path,
        "limit_pct": job.limit_pct, "slope_mode": p.slope_mode, "out_of_domain": p.out_of_domain,
        "slope_window_cells": 2 * job.half + 1, "slope_window_m": [(2 * job.half + 1) * r for r in grid.res],
        "rover_length_m": p.rover_length_m,
        "ti_resampling": p.ti_resampling if isinstance(job.ti, RasterSource) else None,
        "class_models": {str(i): n for i, n in enumerate(job.table.names)},
        "class_model_lut": {str(v): int(m) for v, m in enumerate(job.table.lut) if m >= 0 and job.classes is not None},
        "flags": FLAGS, "scheduler": "process" if scheduler is None else str(scheduler)[:80],
    }


def _input_paths(model: Any, dtm: Any, ti: Any, classes: Any, class_models: Mapping[int, Any] | None) -> dict:
    """The files a render reads, by role (layers by their file: :func:`gisslip.overwrite.input_file`)."""
    paths = {"model": model, "dtm": dtm, "ti": ti, "classes": classes}
    paths.update({f"class {k} model": m for k, m in (class_models or {}).items()})
    return {role: input_file(v) for role, v in paths.items()}


def flag_summary(fc: np.ndarray, strict: bool) -> dict:
    """Cells with each flag set, and ``predicted``: cells with a value, from the flag-value histogram."""
    d = {name: int(fc[[v for v in range(N_FLAG_VALUES) if v & bit]].sum()) for name, bit in FLAGS.items()}
    d["predicted"] = int(sum(fc[v] for v in range(N_FLAG_VALUES)
                             if not v & NO_PREDICTION and (not strict or not v & OUT_OF_DOMAIN)))
    return d


def require_predictions(counts: Mapping[Any, dict], job: Job, histograms: np.ndarray) -> None:
    """Refuse a map in which no cell got a prediction, naming why (the flag counts) and the input
    to blame: the TI source, or the classes raster, when it is what every cell with a DTM height
    lacks (a TI raster that misses the DTM or holds only nodata), else the DTM.

    ``histograms`` are the flag-value histograms, one row per heading in the order of ``counts``.
    """
    grid = job.grid
    for (heading, c), fc in zip(counts.items(), histograms, strict=True):
        if c["predicted"] == 0:
            reasons = ", ".join(f"{k} {v:,d}" for k, v in c.items() if k != "predicted" and v) or "none flagged"
            source, why = grid.path, ""
            if job.ti is not None and _lacking_everywhere(fc, FLAG_TI_NODATA):
                source = describe_ti(job.ti) or grid.path
                why = "the TI has no value on any cell of the DTM (it misses the DTM or holds only nodata): "
            elif job.classes is not None and _lacking_everywhere(fc, FLAG_CLASS_NOT_MODELLED):
                source = job.classes.path
                why = "no cell of the DTM has a terrain class a model was given for: "
            raise InputError(f"{why}no cell of the {grid.width} x {grid.height} grid of {grid.path} has a predicted "
                             f"slip at heading {heading} (cells flagged: {reasons}); nothing written", source=source)


def _lacking_everywhere(fc: np.ndarray, flag: int) -> bool:
    """Whether every cell with a DTM height (neither DTM nodata nor at the edge) has ``flag``, and one does."""
    values = np.arange(len(fc))
    with_height = (values & (FLAG_DTM_NODATA | FLAG_EDGE)) == 0
    return bool(fc[with_height].sum() > 0 and fc[with_height & ((values & flag) != 0)].sum() == fc[with_height].sum())
