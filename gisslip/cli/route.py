"""``gisslip route``: slip risk along a planned path, or the least-risk path between two points."""

from __future__ import annotations

import argparse
import json
from typing import Any

from gisslip.cli import _options as opt

NAME = "route"
HELP = "slip risk along a path (--path) or the least-risk path (--start/--goal), with GTS look-ahead"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--model", required=True, help="fitted slip model JSON")
    p.add_argument("--dtm", required=True, help="DTM GeoTIFF (projected Mars CRS, metres)")
    p.add_argument("--ti", help="TI raster or GTS footprints GPKG with 'ti'")
    p.add_argument("--classes", help="terrain-class raster")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--path", help="planned path: a line (GPKG/GeoJSON in any Mars CRS, lon/lat included) "
                                   "or a CSV of x,y waypoints (metres, DTM CRS)")
    g.add_argument("--start", metavar="X,Y", help="least-risk path from this point (needs --goal)")
    p.add_argument("--goal", metavar="X,Y", help="least-risk path to this point")
    p.add_argument("--limit", type=opt.slip_limit, default=30.0, help="slip limit, percent in (0, 100]")
    p.add_argument("--connectivity", type=int, choices=(8, 16), default=16, help="least-risk grid neighbours")
    p.add_argument("--spacing", type=opt.finite_positive,
                   help="least-risk grid spacing, m (default max(DTM cell, 3 m))")
    p.add_argument("--risk-weight", type=opt.finite_nonnegative, default=0.0,
                   help="extra cost per metre per nat of risk, -log(1 - P(exceed)) (~ P(exceed) when small)")
    p.add_argument("--uncertainty", action="store_true",
                   help="probabilities with the slope's, TI's and model's uncertainty; segments gain the 5 and 95 %% "
                        "slip quantiles")
    p.add_argument("--lookahead", action="store_true", help="also compute the GTS footprints along the path")
    p.add_argument("-o", "--output", required=True, help="output GeoPackage (layers route_segments, route_path, "
                                                          "gts_lookahead)")


def _point(text: str, name: str):
    import math

    from gisslip.errors import InputError

    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise InputError(f"expected X,Y in metres, got {text!r}", source=name) from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise InputError(f"expected finite X,Y in metres, got {text!r}", source=name)
    return (x, y)


def _read_path(path: str):
    """The planned path: a CSV of x, y waypoints (metres, DTM CRS), or a line layer in any Mars CRS.

    A line file is read like a traverse: a GeoJSON without ``crs`` is Mars lon/lat, any other
    Mars CRS is declared by the file; the first line is the path (reprojected to the DTM's CRS
    by :func:`gisslip.route.route_risk`).
    """
    from pathlib import Path

    import numpy as np

    from gisslip.errors import InputError, SchemaError
    from gisslip.layer import get_plugin
    from gisslip.table_checks import numeric_column

    p = Path(path)
    if not p.exists():
        raise InputError("file not found", source=p)
    if p.suffix.lower() == ".csv":
        from gisslip.limits import read_csv_capped

        frame = read_csv_capped(p, "path CSV")
        for c in ("x", "y"):
            if c not in frame.columns:
                raise SchemaError("expected x and y columns (metres, DTM CRS)", source=p, field=c)
        return np.column_stack([numeric_column(frame, "x", p), numeric_column(frame, "y", p)])
    layer: Any = get_plugin("traverse").open(p)  # the traverse plugin's vector layer (``.data``: a GeoDataFrame)
    return layer.data.geometry.iloc[:1]


def run(args: argparse.Namespace) -> int:
    import geopandas as gpd

    from gisslip import route
    from gisslip.errors import InputError
    from gisslip.overwrite import refuse_overwrite
    from gisslip.vector_io import write_vector

    if args.start and not args.goal:
        raise InputError("--start needs --goal", source="--goal")
    refuse_overwrite([args.output], {"--model": args.model, "--dtm": args.dtm, "--ti": args.ti,
                                     "--classes": args.classes, "--path": args.path})
    if args.path:
        path = _read_path(args.path)
        segments, summary = route.route_risk(args.model, args.dtm, args.ti, path, classes=args.classes,
                                             limit_pct=args.limit, uncertainty=args.uncertainty)
        line = None
    else:
        best = route.least_risk_path(args.model, args.dtm, args.ti, _point(args.start, "--start"),
                                     _point(args.goal, "--goal"), classes=args.classes, limit_pct=args.limit,
                                     connectivity=args.connectivity, spacing_m=args.spacing,
                                     risk_weight=args.risk_weight, uncertainty=args.uncertainty)
        segments, summary, line = best.segments, best.summary, best.path
    write_vector(segments, args.output, layer="route_segments")
    if line is not None:
        frame = gpd.GeoDataFrame({"cost_m": [summary["grid_cost_m"]]}, geometry=[line], crs=segments.crs)
        write_vector(frame, args.output, layer="route_path", append_to_existing=True)
    if args.lookahead:
        import shapely

        geom = line if line is not None else shapely.LineString(shapely.get_coordinates(segments.geometry.values))
        look = route.gts_lookahead(geom, args.dtm, args.classes)
        write_vector(look.footprints, args.output, layer="gts_lookahead", append_to_existing=True)
        summary["gts_lookahead"] = look.summary
    print("route: " + json.dumps({k: (round(v, 4) if isinstance(v, float) else v) for k, v in summary.items()}))
    return 0
