"""The settings of a render, grouped: what is predicted, how the file is laid out, where the work runs.

:func:`gisslip.riskmap.render` takes them as one :class:`RenderOptions` (``options=``) or as the
keywords it always took (``heading=90, cog=False, ...``, listed by :class:`RenderKeywords`);
:func:`~gisslip.riskmap.predict_at` and :mod:`gisslip.route` take the :class:`Prediction` part.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any, Literal, TypedDict, TypeVar, Union

from gisslip.errors import InputError
from gisslip.riskmap.bands import DEFAULT_LIMIT_PCT, Heading
from gisslip.slope import ROVER_LENGTH_M, SlopeMode

if TYPE_CHECKING:
    from distributed import Client

#: Where blocks are computed: None (this process), ``"local"`` (a dask LocalCluster), a
#: scheduler address (``tcp://host:8786``) or a ``distributed.Client``.
Scheduler = Union[None, str, "Client"]
#: A fitted model: a MixtureOfExperts, a ClosedForm, or a model JSON path.
ModelLike = Any
#: A raster: a path or a layer with a ``path``.
RasterLike = Union[str, "os.PathLike[str]", Any]
Resampling = Literal["bilinear", "nearest", "cubic"]
OutOfDomain = Literal["flag", "nodata"]
Compression = Literal["zstd", "deflate", "lzw"]


@dataclasses.dataclass(frozen=True)
class Prediction:
    """What each cell's prediction depends on besides the inputs.

    Attributes
    ----------
    heading : float, "worst" or sequence of them
        Heading, degrees clockwise from grid north; ``"worst"``: straight uphill. Several
        headings write one file each (``OUT_h90.tif``, ``OUT_worst.tif``, ...).
    limit_pct : float
        Slip limit of the ``p_exceed`` band, percent.
    class_models : mapping of int to model or None, optional
        Models for non-sand classes, e.g. ``{2: slope_only_fit, 5: None}``.
    footprint_max_distance_m : float
        Footprint TI: the farthest a cell may be from its footprint, metres.
    ti_resampling : {"bilinear", "nearest", "cubic"}
        GDAL resampling of a TI raster onto the DTM grid.
    slope_mode : {"pitch", "tilt"}
        See :func:`gisslip.slope.slope_along`.
    out_of_domain : {"flag", "nodata"}
        Out-of-training-range cells: value and flag, or flag only.
    rover_length_m : float
        Side of the slope plane-fit window, metres (Curiosity: 3 m).
    uncertainty : bool
        Carry the slope's, the TI's and the model parameters' uncertainty into every cell
        (:mod:`gisslip.riskmap.uncertain`): mean, std and P(exceed) integrate them, and the
        map gains :data:`~gisslip.riskmap.UNCERTAINTY_BANDS` (5 % and 95 % quantiles, the
        dominant source of the spread). Off by default: it costs speed (docs/riskmap.md).
    ti_rel_error : float
        Relative standard deviation of a TI raster's values (and of footprints without an
        interval): 0.20, THEMIS TI's error (Fergason et al. 2006). GTS footprints with
        ``ti_low``/``ti_high`` use their own interval.
    dtm_vertical_precision_m : float
        Standard deviation of the DTM's elevations, metres, taken independent from cell to
        cell and propagated through the plane fit into the slope (HiRISE DTMs state tenths
        of a metre; default 0.2, Kirk et al. 2008's expected precision for 1 m posts).
    parameter_uncertainty : bool
        Include the models' parameter covariance (``coef_cov``, ``gate_cov``).
    """

    heading: Heading | Sequence[Heading] = "worst"
    limit_pct: float = DEFAULT_LIMIT_PCT
    class_models: Mapping[int, ModelLike] | None = None
    footprint_max_distance_m: float = 10.0
    ti_resampling: Resampling = "bilinear"
    slope_mode: SlopeMode = "pitch"
    out_of_domain: OutOfDomain = "flag"
    rover_length_m: float = ROVER_LENGTH_M
    uncertainty: bool = False
    ti_rel_error: float = 0.20
    dtm_vertical_precision_m: float = 0.2
    parameter_uncertainty: bool = True


@dataclasses.dataclass(frozen=True)
class Layout:
    """How the output file is cut and written.

    Attributes
    ----------
    block_size : int
        Block size: about ``block_size`` x ``block_size`` cells per block (blocks are one
        row of 512-cell tiles, as wide as that makes them).
    cog : bool
        A Cloud Optimized GeoTIFF with overviews (else the same tiled layout without them).
    compress : {"zstd", "deflate", "lzw"}
        Compression of the tiles.
    slope_bands : bool
        Also write bands 6 and 7 (:data:`~gisslip.riskmap.SLOPE_BANDS`): the signed slope and
        the heading each cell was evaluated at. Off by default: two more float bands to
        compress cost about a third of the block pass, and the slope is the DTM's.
    """

    block_size: int = 1024
    cog: bool = True
    compress: Compression = "zstd"
    slope_bands: bool = False


@dataclasses.dataclass(frozen=True)
class Execution:
    """Where the blocks are computed.

    Attributes
    ----------
    scheduler : None, "local", address or distributed.Client
        None: this process. ``"local"``: a dask LocalCluster of ``n_workers`` single-thread
        workers in this process (default one per CPU). An address (``tcp://host:8786``) or a
        Client: that cluster, whose workers must read the same paths and write beside the
        output (they write their blocks' tiles into the output's data file there; this
        process only records where they are). Results equal the single-process run.
    n_workers : int, optional
        Workers of the ``"local"`` cluster.
    threads : int, optional
        Single-process run: blocks computed at once, each on one thread; 1 keeps it on one
        core; default: numba's thread count (every core).
    """

    scheduler: Scheduler = None
    n_workers: int | None = None
    threads: int | None = None


class RenderKeywords(TypedDict, total=False):
    """The keywords :func:`~gisslip.riskmap.render` takes, each a field of one :class:`RenderOptions` part."""

    heading: Heading | Sequence[Heading]
    limit_pct: float
    class_models: Mapping[int, ModelLike] | None
    footprint_max_distance_m: float
    ti_resampling: Resampling
    slope_mode: SlopeMode
    out_of_domain: OutOfDomain
    rover_length_m: float
    uncertainty: bool
    ti_rel_error: float
    dtm_vertical_precision_m: float
    parameter_uncertainty: bool
    block_size: int
    cog: bool
    compress: Compression
    slope_bands: bool
    scheduler: Scheduler
    n_workers: int | None
    threads: int | None


@dataclasses.dataclass(frozen=True)
class RenderOptions:
    """Every setting of a render: :class:`Prediction`, :class:`Layout`, :class:`Execution`.

    Examples
    --------
    >>> opts = RenderOptions.of(None, heading=90.0, cog=False)
    >>> opts.prediction.heading, opts.layout.cog, opts.execution.scheduler
    (90.0, False, None)
    """

    prediction: Prediction = Prediction()
    layout: Layout = Layout()
    execution: Execution = Execution()

    @classmethod
    def of(cls, options: RenderOptions | None = None, **keywords: Any) -> RenderOptions:
        """``options`` (default: all defaults) with each keyword replacing its field."""
        base = options or cls()
        out = cls(_with(base.prediction, keywords), _with(base.layout, keywords), _with(base.execution, keywords))
        if keywords:
            raise InputError(f"unexpected render keywords {sorted(keywords)}", source="render")
        return out


_Part = TypeVar("_Part", Prediction, Layout, Execution)


def _with(part: _Part, keywords: dict[str, Any]) -> _Part:
    """``part`` with the keywords that name its fields (taken out of ``keywords``)."""
    names = {f.name for f in dataclasses.fields(part)}
    mine = {k: keywords.pop(k) for k in list(keywords) if k in names}
    return dataclasses.replace(part, **mine) if mine else part
