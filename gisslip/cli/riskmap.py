"""``gisslip riskmap``: a slip-risk map (COG) of every DTM cell, block by block."""

from __future__ import annotations

import argparse
import contextlib
import json
from pathlib import Path

from gisslip.cli import _options as opt

NAME = "riskmap"
HELP = ("render a slip-risk map (expected slip, std, P(exceed), expert, flags) of every DTM cell, or "
        "(--diff) the change of expected slip between two updates of a run")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--model", help="fitted slip model JSON (MixtureOfExperts.save); required unless --diff")
    p.add_argument("--dtm", help="DTM GeoTIFF (projected Mars CRS, metres); the output grid; required unless --diff")
    p.add_argument("--diff", nargs=3, metavar=("RUN", "UPDATE_A", "UPDATE_B"),
                   help="instead of rendering: write the change of expected slip from update A to update B of a "
                        "run (numbers as `gisslip history RUN` lists them, or latest / previous) as a COG")
    p.add_argument("--map", default=None, metavar="LAYER",
                   help="with --diff: the risk map compared (default slip_risk_worst, the run's worst-heading map)")
    p.add_argument("--ti", help="TI raster (resampled bilinear to the DTM grid) or GTS footprints GPKG with 'ti'")
    p.add_argument("--classes", help="terrain-class raster; the model applies to sand (class 1)")
    p.add_argument("--class-model", action="append", default=[], metavar="CLASS=MODEL.json|none",
                   help="model for a non-sand class (repeatable), e.g. 2=slope_only.json or 5=none")
    p.add_argument("--heading", action="append", type=opt.headings, metavar="DEG|worst",
                   help="heading, degrees clockwise from north, or 'worst' (repeatable or comma list; "
                        "several write OUT_h90.tif, OUT_worst.tif ...); degrees in [0, 360); default worst")
    p.add_argument("--limit", type=opt.slip_limit, default=None,
                   help="slip limit of P(slip > limit), percent in (0, 100] (default 30)")
    p.add_argument("--scheduler", help="'local' (dask LocalCluster) or a dask scheduler address; default this process")
    p.add_argument("--workers", type=opt.at_least_one, help="workers of --scheduler local (default one per CPU)")
    p.add_argument("--slope-mode", choices=("pitch", "tilt"), default="pitch",
                   help="signed slope along the heading: rover pitch (default) or signed tilt magnitude")
    p.add_argument("--out-of-domain", choices=("flag", "nodata"), default="flag",
                   help="cells outside the training ranges: value and flag (default) or flag only")
    p.add_argument("--footprint-distance", type=opt.finite_nonnegative, default=10.0,
                   help="footprint TI: farthest footprint, m")
    p.add_argument("--block-size", type=opt.at_least_one, default=1024, help="block side, cells (multiple of 512)")
    p.add_argument("--slope-bands", action="store_true",
                   help="also write the signed slope and heading of each cell (bands 6 and 7)")
    p.add_argument("--uncertainty", action="store_true",
                   help="carry the slope's, TI's and model's uncertainty into every cell; adds the 5 and 95 %% "
                        "slip quantiles and the spread source (bands 6-8; slower, docs/riskmap.md)")
    p.add_argument("--dtm-precision", type=opt.finite_nonnegative, default=0.2, metavar="M",
                   help="with --uncertainty: the DTM's vertical precision, m (default 0.2)")
    p.add_argument("--ti-error", type=opt.finite_nonnegative, default=0.2, metavar="FRACTION",
                   help="with --uncertainty: a TI raster's relative error (default 0.2, THEMIS)")
    p.add_argument("--no-cog", action="store_true", help="keep the tiled GeoTIFF (no COG conversion)")
    p.add_argument("-o", "--output", required=True, help="output GeoTIFF (COG)")
    p.set_defaults(_riskmap_parser=p)


def _class_models(items):
    from gisslip.errors import InputError

    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip().isdigit():
            raise InputError(f"expected CLASS=MODEL.json or CLASS=none, got {item!r}", source="--class-model")
        out[int(key)] = None if value.strip().lower() == "none" else value.strip()
    return out


def parse_headings(values) -> list:
    """The --heading values (lists from :func:`gisslip.cli._options.headings`, or text) as one list."""
    if not values:
        return ["worst"]
    return [h for v in values for h in (opt.headings(v) if isinstance(v, str) else v)]


def run(args: argparse.Namespace) -> int:
    from gisslip.run import RUN_INDEX
    from gisslip.runlock import writer_lock

    parser = args._riskmap_parser
    if args.diff and (args.model or args.dtm):
        parser.error("--diff compares two updates of a run; give it without --model and --dtm")
    if not args.diff and not (args.model and args.dtm):
        parser.error("the following arguments are required: --model, --dtm (or --diff RUN UPDATE_A UPDATE_B)")
    if args.map and not args.diff:
        parser.error("--map goes with --diff")
    out_dir = Path(args.output).parent
    # a map written into a run folder is written by that folder's one writer
    with writer_lock(out_dir) if (out_dir / RUN_INDEX).exists() else contextlib.nullcontext():
        return _diff(args) if args.diff else _render(args)


def _diff(args: argparse.Namespace) -> int:
    from gisslip.errors import InputError
    from gisslip.history import KEPT_MAPS, load_history, resolve_update, slip_change
    from gisslip.run import RUN_INDEX

    run_dir, a, b = args.diff
    if not (Path(run_dir) / RUN_INDEX).is_file():
        raise InputError(f"not a gisslip run folder (no {RUN_INDEX})", source=run_dir, field="--diff")
    history = load_history(run_dir)
    ua, ub = resolve_update(run_dir, a, history), resolve_update(run_dir, b, history)
    layer = args.map or KEPT_MAPS[0]
    stats = slip_change(run_dir, ua, ub, args.output, layer=layer)
    print(f"riskmap: change of expected slip ({layer}), update {ua} -> {ub}: {args.output} "
          f"({stats['cells']:,d} cells, {stats['cells_changed']:,d} changed; "
          f"mean {stats['mean_change_pct']:+.3f} %, range {stats['min_change_pct']:+.2f} to "
          f"{stats['max_change_pct']:+.2f} %)")
    return 0


def _render(args: argparse.Namespace) -> int:
    from gisslip.riskmap import DEFAULT_LIMIT_PCT, render

    headings = parse_headings(args.heading)
    result = render(args.model, args.dtm, args.ti, args.output, classes=args.classes,
                    heading=headings if len(headings) > 1 else headings[0],
                    limit_pct=DEFAULT_LIMIT_PCT if args.limit is None else args.limit,
                    class_models=_class_models(args.class_model), footprint_max_distance_m=args.footprint_distance,
                    slope_mode=args.slope_mode, out_of_domain=args.out_of_domain, scheduler=args.scheduler,
                    n_workers=args.workers, block_size=args.block_size, cog=not args.no_cog,
                    slope_bands=args.slope_bands, uncertainty=args.uncertainty,
                    dtm_vertical_precision_m=args.dtm_precision, ti_rel_error=args.ti_error)
    for heading, path in result.paths.items():
        counts = result.flag_counts[heading]
        print(f"riskmap: heading {heading}: {path} ({result.n_cells:,d} cells, {counts['predicted']:,d} predicted; "
              + ", ".join(f"{k} {v:,d}" for k, v in counts.items() if k != "predicted" and v) + ")")
    print("riskmap: " + json.dumps({"seconds": {k: round(v, 2) for k, v in result.seconds.items()}}))
    return 0
