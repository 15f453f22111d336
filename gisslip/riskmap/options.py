"""The settings of a render, grouped: what is predicted, how the file is laid out, where the work runs.

:func:`gisslip.riskmap.render` takes them as one :class:`RenderOptions` (``options=``) or as the
keywords it always took (``heading=90, cog=False, ...``, listed by :class:`RenderKeywords`);
:func:`~gisslip.riskmap.predict_at` and :mod:`gisslip.route` take the :class:`Prediction` part.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any, Literal, TypedDict, Union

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
    """What each cell's prediction depends on besides the inputs (see :func:`~gisslip.riskmap.render`)."""

    heading: Heading | Sequence[Heading] = "worst"
    limit_pct: float = DEFAULT_LIMIT_PCT
    class_models: Mapping[int, ModelLike] | None = None
    footprint_max_distance_m: float = 10.0
    ti_resampling: Resampling = "bilinear"
    slope_mode: SlopeMode = "pitch"
    out_of_domain: OutOfDomain = "flag"
    rover_length_m: float = ROVER_LENGTH_M


@dataclasses.dataclass(frozen=True)
class Layout:
    """How the output file is cut and written."""

    block_size: int = 1024
    cog: bool = True
    compress: Compression = "zstd"
    slope_bands: bool = False


@dataclasses.dataclass(frozen=True)
class Execution:
    """Where the blocks are computed."""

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
        parts = {"prediction": base.prediction, "layout": base.layout, "execution": base.execution}
        for name, part in list(parts.items()):
            fields = {f.name for f in dataclasses.fields(part)}
            mine = {k: keywords.pop(k) for k in list(keywords) if k in fields}
            if mine:
                parts[name] = dataclasses.replace(part, **mine)
        if keywords:
            raise InputError(f"unexpected render keywords {sorted(keywords)}", source="render")
        return cls(**parts)
