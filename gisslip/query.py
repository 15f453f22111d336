"""What is at a point: every raster of a scene, the rover-scale slope, and the slip prediction.

:func:`query_point` is what ``gisslip query`` prints; the slope is the risk map's own
rover-scale plane fit (:mod:`gisslip.slope`), so a query reads the value the map used.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from gisslip.crs import ensure_mars, same_crs, to_lonlat, transformer
from gisslip.errors import InputError
from gisslip.layer import LayerKind
from gisslip.layer_raster import RasterLayer
from gisslip.slope import ROVER_LENGTH_M, gradient_at, worst_heading

__all__ = ["query_point", "slope_at", "default_ti_source"]


def slope_at(dtm: RasterLayer, x: float, y: float, length_m: float = ROVER_LENGTH_M) -> dict[str, float]:
    """The rover-scale plane-fit slope under a point (scene CRS): worst slope and its heading.

    NaN where the fit window does not fit inside the DTM.
    """
    gx, gy = gradient_at(dtm, x, y, length_m)
    if not math.isfinite(gx):
        return {"slope_deg": math.nan, "uphill_heading_deg": math.nan}
    heading, slope = worst_heading(np.array(gx), np.array(gy))
    return {"slope_deg": float(np.ravel(slope)[0]), "uphill_heading_deg": float(np.ravel(heading)[0])}


def default_ti_source(scene: Any, model: Any) -> Any:
    """The scene layer whose TI values fall most inside the model's training TI range.

    A gate fed TI on another scale than it learnt is meaningless (THEMIS 400-480 against a
    GTS-trained gate of 20-150), so the candidates (TI rasters and footprint layers with a
    ``ti`` column) are ranked by the share of their values inside the range. None for a
    slope-only model.
    """
    cf = model.closed_form()
    if cf.n_experts == 1 or cf.ti_range is None:
        return None
    lo, hi = cf.ti_range
    best, best_share = None, -1.0
    for name, layer in scene.layers.items():
        values = _ti_values(layer)
        if values is None or not values.size:
            continue
        share = float(np.mean((values >= lo) & (values <= hi)))
        if share > best_share:
            best, best_share = name, share
    return best


def _ti_values(layer: Any) -> np.ndarray | None:
    if layer.kind is LayerKind.RASTER and layer.plugin == "themis_ti":
        h, w = layer.shape
        v = layer.read(out_shape=(min(h, 256), min(w, 256)))
    elif layer.kind is LayerKind.VECTOR and "ti" in layer.data.columns:
        v = layer.data["ti"].to_numpy(float)
    else:
        return None
    v = np.asarray(v, float).ravel()
    return v[np.isfinite(v)]


def _to_scene(scene: Any, x: float, y: float, crs: Any) -> tuple[float, float]:
    if crs is None:
        return x, y
    src = ensure_mars(crs, source="--crs")
    if same_crs(src, scene.crs):
        return x, y
    tx, ty = transformer(src, scene.crs).transform(x, y)
    return float(tx), float(ty)


def query_point(scene: Any, x: float, y: float, *, crs: Any = None, model: Any = None, ti: Any = None,
                heading_deg: Any = "worst", limit_pct: float = 30.0,
                class_models: Mapping[int, Any] | None = None, uncertainty: bool = False) -> dict[str, Any]:
    """Everything a scene (and a model) says at one point.

    Parameters
    ----------
    scene : gisslip.Scene
    x, y : float
        The point, in ``crs`` (default the scene's CRS); any Mars CRS, lon/lat included.
    model : MixtureOfExperts, optional
        With a model: the predicted slip at the point (mean, std, P(slip > ``limit_pct``)).
    ti : layer name, optional
        TI source of the prediction (default :func:`default_ti_source`).
    heading_deg : float or "worst"
    class_models : mapping of int to model, optional
        Models of the classes other than sand, as :func:`gisslip.riskmap.render` takes them.
    uncertainty : bool
        The prediction with the slope's, TI's and parameters' uncertainty (as
        ``render(uncertainty=True)``): also ``slip_q05_pct``, ``slip_q95_pct`` and
        ``spread_source`` (with its name in ``spread_source_name``).

    Returns
    -------
    dict
        ``x, y, lon, lat``, one entry per raster layer (its band-1 value), ``slope_deg`` and
        ``uphill_heading_deg`` at the rover scale, and with a model ``prediction``.
    """
    if not (math.isfinite(x) and math.isfinite(y)):
        raise InputError(f"expected finite coordinates, found {x}, {y}", source="--at")
    sx, sy = _to_scene(scene, x, y, crs)
    lon, lat = to_lonlat(sx, sy, scene.crs)
    out: dict[str, Any] = {"x": sx, "y": sy, "lon": float(lon), "lat": float(lat), "crs": scene.crs.name,
                           "layers": {}}
    inside = False
    for name, layer in scene.layers.items():
        if isinstance(layer, RasterLayer) and layer.kind is LayerKind.RASTER:
            xmin, ymin, xmax, ymax = layer.bounds
            hit = xmin <= sx <= xmax and ymin <= sy <= ymax
            inside |= hit
            value = float(layer.sample(np.array([[sx, sy]]))[0]) if hit else math.nan
            out["layers"][name] = {"value": value, "units": layer.units}
    if not inside:
        b = scene.first("hirise_dtm").bounds
        raise InputError(f"the point ({sx:.1f}, {sy:.1f}) lies outside every raster of the scene (DTM extent "
                         f"x {b[0]:.1f}..{b[2]:.1f}, y {b[1]:.1f}..{b[3]:.1f} m)", source="--at")
    out.update(slope_at(scene.first("hirise_dtm"), sx, sy))
    if model is not None:
        ti = ti if ti is not None else default_ti_source(scene, model)
        from gisslip.riskmap import predict_at

        pred = predict_at(model, scene.first("hirise_dtm"), scene[ti] if isinstance(ti, str) else ti,
                          np.array([[sx, sy]]), heading_deg, classes=scene.first("terrain_classes", required=False),
                          limit_pct=limit_pct, class_models=class_models, uncertainty=uncertainty)
        from gisslip.riskmap import describe_flags

        row = {k: (v.item() if hasattr(v, "item") else v) for k, v in pred.iloc[0].to_dict().items()}
        out["prediction"] = {"ti_source": ti, "limit_pct": limit_pct, **{k: v for k, v in row.items()
                                                                         if k not in ("x", "y")},
                             "flag_names": describe_flags(int(row["flags"]))}
        if "spread_source" in row:
            out["prediction"]["spread_source_name"] = spread_source_name(row["spread_source"])
    return out


def spread_source_name(code: float) -> str:
    """The name of a ``spread_source`` code (0 intrinsic, 1 TI, 2 slope, 3 parameters; NaN: none).

    >>> spread_source_name(1.0), spread_source_name(float("nan"))
    ('ti', 'none')
    """
    from gisslip.slip.predictive import SPREAD_SOURCES

    return SPREAD_SOURCES[int(code)] if math.isfinite(code) else "none"


def slip_interval(pred: dict) -> str:
    """``12% [5, 24]``: the mean slip and its 5-95 % interval (``gisslip query`` and the viewer's readout).

    >>> slip_interval({"slip_mean_pct": 12.3, "slip_q05_pct": 5.04, "slip_q95_pct": 24.4})
    '12% [5, 24]'
    """
    return f"{pred['slip_mean_pct']:.0f}% [{pred['slip_q05_pct']:.0f}, {pred['slip_q95_pct']:.0f}]"


#: The legend's note on the interval a click shows (:func:`slip_interval`).
INTERVAL_LEGEND = "click: slip mean [5 %, 95 %], e.g. 12% [5, 24]"


def point_interval(model: Any, slope_deg: float, ti: float) -> tuple[float, float]:
    """The 5 % and 95 % slip quantiles at one point, percent, from the model's predictive
    distribution (:mod:`gisslip.slip.predictive`): its parameter uncertainty and a TI error of
    ``Prediction().ti_rel_error`` (THEMIS's 20 %); the slope as given (the viewer knows no DTM
    precision). NaN where the model gives none (no TI for a TI-gated model).

    >>> from gisslip.slip.closed_form import ClosedForm
    >>> cf = ClosedForm(18.0, [[5.0, 10.0]], [2.0], [[0.0, 0.0]], 0.0, 1.0, (0.0, 18.0), None, (-18.0, 18.0))
    >>> [round(v, 3) for v in point_interval(cf, 0.0, float("nan"))]     # 5 +/- 1.645 x 2
    [1.71, 8.29]
    """
    from gisslip.riskmap.options import Prediction
    from gisslip.slip.predictive import predictive

    k = int(getattr(model, "n_experts", 1))
    if k > 1 and not math.isfinite(ti):
        return math.nan, math.nan
    p = predictive(model, np.array([slope_deg]), 0.0, np.array([ti]) if k > 1 else None,
                   Prediction().ti_rel_error * abs(ti) if k > 1 else 0.0)
    return float(p.quantile(0.05)[0]), float(p.quantile(0.95)[0])
