"""``gisslip query SCENE --at X,Y``: what is at a point (rasters, slope, predicted slip)."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from gisslip.cli import _options as opt

NAME = "query"
HELP = "what is at a point: DTM, rover-scale slope, TI, class, and the predicted slip with its std and P(exceed)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scene", help="scene folder (scene.toml) or a run folder (run.json: its layers and model)")
    p.add_argument("--at", required=True, type=opt.point, metavar="X,Y",
                   help="the point, in --crs (default the scene CRS); write --at=X,Y when X is negative")
    p.add_argument("--crs", help="CRS of --at, any Mars CRS (e.g. IAU_2015:49900 for lon,lat)")
    p.add_argument("--model", help="slip model: a JSON file, or a model name of the run (default the run's)")
    p.add_argument("--ti", help="TI layer of the prediction (default: the one that fits the model's TI range)")
    p.add_argument("--heading", type=opt.heading, default="worst", help="degrees from north, or 'worst' (uphill)")
    p.add_argument("--limit", type=opt.slip_limit, default=30.0, help="slip limit of P(exceed), percent (default 30)")
    p.add_argument("--uncertainty", action="store_true",
                   help="carry the slope's, TI's and model's uncertainty: the 90 %% interval and what dominates it")
    p.add_argument("--json", action="store_true", help="print JSON")


def _open(args: argparse.Namespace):
    from gisslip.errors import InputError
    from gisslip.pipeline import OTHER_TERRAIN_MODEL, other_class_models
    from gisslip.run import RUN_INDEX, Run
    from gisslip.scene import Scene
    from gisslip.slip import MixtureOfExperts

    root = Path(args.scene)
    run = Run.open(root) if (root / RUN_INDEX).exists() else None
    scene = run.scene() if run is not None else Scene.open(root)
    model = class_models = None
    if args.model and Path(args.model).suffix.lower() == ".json":
        model = MixtureOfExperts.load(args.model)
    elif args.model and run is None:
        raise InputError(f"a model name ({args.model!r}) needs a run folder; give a model .json file", source="--model")
    elif run is not None:
        model = run.model(args.model)
        class_models = other_class_models(scene.first("terrain_classes", required=False),
                                          run.root / OTHER_TERRAIN_MODEL)
    return scene, model, class_models


def run(args: argparse.Namespace) -> int:
    from gisslip.query import query_point, slip_interval

    scene, model, class_models = _open(args)
    out = query_point(scene, *args.at, crs=args.crs, model=model, ti=args.ti, heading_deg=args.heading,
                      limit_pct=args.limit, class_models=class_models, uncertainty=args.uncertainty)
    if args.json:
        print(json.dumps(out, indent=2, default=str, allow_nan=True))
        return 0
    print(f"point x {out['x']:.2f} y {out['y']:.2f} m ({out['crs']}); lon {out['lon']:.6f} lat {out['lat']:.6f}")
    for name, v in out["layers"].items():
        print(f"  {name:<18} {v['value']:.6g} {v['units'] or ''}")
    print(f"  {'slope':<18} {out['slope_deg']:.2f} deg at the rover scale, uphill towards "
          f"{out['uphill_heading_deg']:.0f} deg")
    pred = out.get("prediction")
    if pred:
        flags = ", ".join(pred["flag_names"]) or "none"
        if math.isfinite(pred["slip_mean_pct"]):
            print(f"  predicted slip     {pred['slip_mean_pct']:.1f} % +/- {pred['slip_std_pct']:.1f} (1 sigma), "
                  f"P(slip > {pred['limit_pct']:g} %) {pred['p_exceed']:.3f}, expert {pred['expert']:.0f}")
            if "slip_q05_pct" in pred:
                print(f"                     {slip_interval(pred)} (90 % interval), spread mostly from "
                      f"{pred['spread_source_name']}")
        else:
            print("  predicted slip     none")
        print(f"                     heading {pred['heading_deg']:.1f} deg, slope {pred['slope_deg']:.2f} deg, "
              f"TI {pred['ti']:.1f} ({pred['ti_source']}); flags: {flags}")
    return 0
