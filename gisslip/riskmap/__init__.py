"""Slip-risk maps: the fitted slip model applied to every cell of a DTM, block by block.

For each cell the map holds the mixture's expected slip, its standard deviation, the
probability that slip exceeds a limit, the most likely expert and a bit-mask of flags,
for one heading, a set of headings, or the worst heading (see :mod:`gisslip.slope` for the
rover-scale slope). Work runs on blocks of the DTM with the halo the slope window needs,
so peak memory depends on the block size, never on the raster's; the same block function
runs in this process or on a dask.distributed cluster and gives the same numbers.

Inputs
------
- DTM: any GDAL raster in a projected Mars CRS (metres). The output grid, CRS and
  geotransform are the DTM's.
- Thermal inertia: a raster (THEMIS, or a TI mosaic) *resampled to the DTM grid by
  bilinear interpolation* (GDAL's, through :func:`rasterio.warp.reproject`, per block,
  from a source window padded by 2 source pixels so that block edges see the same
  neighbours as a one-block run), or GTS footprint fits: each cell takes the TI of the
  nearest footprint of the same terrain class within ``footprint_max_distance_m``
  (distance to the footprint polygon, 0 inside it), else no TI.
- Terrain classes (optional): a class raster (nearest-neighbour onto the DTM grid). The
  slip model applies to sand (:data:`gisslip.layers.rasters.SAND`); other classes take a
  model from ``class_models`` (e.g. a slope-only fit) or get no prediction and the flag
  :data:`FLAG_CLASS_NOT_MODELLED`. Without a class raster every cell is taken as sand.

Bands (float32, nodata NaN)
---------------------------
==  =================  ======  ===========================================================
1   ``slip_mean``      %       expected slip (mixture mean clipped to [-100, 100])
2   ``slip_std``       %       standard deviation of the mixture
3   ``p_exceed``       1       P(slip > limit) under the Gaussian mixture
4   ``expert``         index   most likely expert (largest gate probability)
5   ``flags``          bits    sum of the flag bits below (never nodata)
6   ``slip_q05``       %       5 % slip quantile, 1/16 % steps (``uncertainty=True``)
7   ``slip_q95``       %       95 % slip quantile, 1/16 % steps (``uncertainty=True``)
8   ``spread_source``  index   what dominates the spread: 0 intrinsic, 1 TI, 2 slope, 3 parameters
6+  ``slope``          deg     signed slope along the heading, uphill positive (``slope_bands=True``;
                               band 9 with ``uncertainty=True``)
7+  ``heading``        deg     heading the slope is taken along (worst: the uphill azimuth; ``slope_bands=True``)
==  =================  ======  ===========================================================

With ``uncertainty=True`` bands 1-3 carry the slope's, the TI's and the parameters' uncertainty
(:mod:`gisslip.riskmap.uncertain`).

Flag bits
---------
====  ============================  ============================================================
1     ``FLAG_DTM_NODATA``           the slope window holds DTM nodata (on the raster)
2     ``FLAG_SLOPE_OUT_OF_RANGE``   slope outside the model's training slope range
4     ``FLAG_TI_OUT_OF_RANGE``      TI outside the model's training TI range
8     ``FLAG_CLASS_NOT_MODELLED``   terrain class without a model (or class nodata)
16    ``FLAG_TI_NODATA``            the model needs TI and the cell has none
32    ``FLAG_EDGE``                 the slope window runs off the raster (a border cell)
====  ============================  ============================================================

With ``out_of_domain="flag"`` (default) a cell outside the training ranges still gets the
model's value and its flag, so nothing is extrapolated silently; ``"nodata"`` blanks it.

Files
-----
One Cloud Optimized GeoTIFF per heading, written in the block pass: tiles of 512 x 512,
band-interleaved, ZSTD-compressed (by GDAL), in GDAL's COG layout (ghost area, every IFD
before the data, overviews smallest first, then full resolution, each tile framed by its
size and its last 4 bytes). Each overview level (factors 2, 4, ... down to about 256 cells)
is decimated from the same blocks by nearest neighbour (the cell under each overview cell's
centre: averaging expert indices or flag bits would mean nothing). At the end the header
and the overviews are put in front of the full-resolution data without copying it
(:mod:`gisslip.riskmap.writer`). ``cog=False`` writes the same layout without overviews.
Writes are atomic and the intermediates are removed. The file is tagged
``GISSLIP_LAYER=slip_risk`` with band descriptions, units and the run's settings in its
metadata.

Modules
-------
``bands`` (bands, flags), ``models`` (fitted models packed for the kernel), ``kernel`` (the
compiled kernels), ``grid`` and ``ti`` (the DTM grid, windows read onto it, TI resampling and
footprint lookup), ``job`` (inputs checked into one picklable job), ``block`` (one block's
inputs and bands), ``state`` (what a render keeps from block to block in one process),
``encode``, ``tiff`` and ``writer`` (tiles, COG directories, the block writer), ``schedule``
(this process or dask), ``reuse`` (an update's blocks taken from the old maps),
``rendering`` (:func:`render`), ``points`` (:func:`predict_at`),
``options`` (the settings).
"""

from __future__ import annotations

from gisslip.riskmap.bands import (
                                   BANDS,
                                   DEFAULT_LIMIT_PCT,
                                   FLAG_CLASS_NOT_MODELLED,
                                   FLAG_DTM_NODATA,
                                   FLAG_EDGE,
                                   FLAG_SLOPE_OUT_OF_RANGE,
                                   FLAG_TI_NODATA,
                                   FLAG_TI_OUT_OF_RANGE,
                                   FLAGS,
                                   N_BANDS,
                                   N_FLAG_VALUES,
                                   SLOPE_BANDS,
                                   TILE,
                                   UNCERTAINTY_BANDS,
                                   Heading,
                                   describe_flags,
)
from gisslip.riskmap.block import block_inputs, block_windows, compute_block
from gisslip.riskmap.grid import Grid, open_grid, read_padded
from gisslip.riskmap.job import Job, prepare
from gisslip.riskmap.kernel import risk_from_dtm, risk_kernel
from gisslip.riskmap.models import ModelTable, model_table
from gisslip.riskmap.options import Execution, Layout, Prediction, RenderKeywords, RenderOptions, Scheduler
from gisslip.riskmap.points import inputs_at, predict_at, predict_job
from gisslip.riskmap.rendering import RiskMap, render
from gisslip.riskmap.reuse import Update
from gisslip.riskmap.schedule import strips
from gisslip.riskmap.state import BlockState
from gisslip.riskmap.ti import bilinear, raster_source, resample
from gisslip.riskmap.uncertain import uncertainty_kernel
from gisslip.riskmap.writer import output_paths

__all__ = [
    "render", "predict_at", "RiskMap", "ModelTable", "model_table", "BANDS", "SLOPE_BANDS", "UNCERTAINTY_BANDS",
    "N_BANDS", "FLAGS", "uncertainty_kernel",
    "N_FLAG_VALUES", "FLAG_DTM_NODATA", "FLAG_SLOPE_OUT_OF_RANGE", "FLAG_TI_OUT_OF_RANGE", "FLAG_CLASS_NOT_MODELLED",
    "FLAG_TI_NODATA", "FLAG_EDGE", "DEFAULT_LIMIT_PCT", "TILE", "Heading", "risk_kernel", "describe_flags",
    "RenderOptions", "Prediction", "Layout", "Execution", "RenderKeywords", "Scheduler",
    # what gisslip.route and other callers build on
    "Job", "prepare", "Grid", "open_grid", "read_padded", "inputs_at", "predict_job", "output_paths",
    "BlockState", "compute_block", "block_inputs", "block_windows", "strips", "risk_from_dtm", "bilinear",
    "raster_source", "resample", "Update",
]
