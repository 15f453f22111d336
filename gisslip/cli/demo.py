"""``gisslip demo``: the whole chain on ``sample_data/`` into a run folder, then the viewer."""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

from gisslip.cli._viewer_server import add_server_arguments, announce, server_token, warn_if_exposed

NAME = "demo"
HELP = "run the whole chain on the sample scene (footprints, TI fits, matching, Table II, risk maps, export, viewer)"


def default_scene() -> Path:
    """``sample_data/`` of the source checkout (the demo's scene)."""
    return Path(__file__).resolve().parents[2] / "sample_data"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scene", default=None, help="scene folder (default: the repository's sample_data/)")
    p.add_argument("--out", default="out", help="run folder to write (default: out)")
    p.add_argument("--no-viewer", action="store_true", help="do not serve the viewer at the end (headless use)")
    add_server_arguments(p)
    p.add_argument("--no-riskmaps", action="store_true", help="skip the risk maps")
    p.add_argument("--no-export", action="store_true", help="skip the GeoPackage export")


def run(args: argparse.Namespace) -> int:
    from gisslip.pipeline import ChainConfig, run_chain

    scene = Path(args.scene) if args.scene else default_scene()
    started = time.perf_counter()
    print(f"gisslip demo: scene {scene} -> run folder {args.out}")
    from gisslip.scene import Scene

    settings = ChainConfig.from_mapping(Scene.open(scene).settings, source=scene)
    config = dataclasses.replace(settings, riskmaps=settings.riskmaps and not args.no_riskmaps,
                                 export=settings.export and not args.no_export)
    summary = run_chain(scene, args.out, config=config)
    total = time.perf_counter() - started
    print_summary(summary, Path(args.out), total)
    if args.no_viewer:
        return 0
    return _serve(scene, Path(args.out), args.host, args.port, server_token(args))


def print_summary(summary: dict, out: Path, total_s: float) -> None:
    t2 = summary.get("table2", {})
    rmse, thresholds = t2.get("rmse", {}), t2.get("thresholds", {})
    fits = summary["ti_fits"]
    match = summary["match"]
    print("\nTI fits: {n_fitted} of {n} footprints fitted, {n_flagged} flagged".format(**fits))
    if fits.get("truth"):
        print(f"  against the generator's truth: {100 * fits['truth']['within_15pct']:.0f}% within 15%, "
              f"median error {100 * fits['truth']['median_abs_rel_error']:.1f}%")
    print(f"training table: {match['n_rows']} drives in sand from {match['n_sites']} sites")
    for ex in match["excluded_sites"]:
        print(f"  left out: {ex['site']} ({ex['n_drives']} drives): {ex['reason']}")
    print("\nTable II (RMSE, slip %)       no resampling       resampling")
    print("                              best-fit    CV     best-fit    CV")
    for model, modes in rmse.items():
        a, b = modes.get("no_resampling", {}), modes.get("resampling", {})
        print(f"  {model:<26} {a.get('best_fit', float('nan')):7.1f} {a.get('cv', float('nan')):6.1f}"
              f"   {b.get('best_fit', float('nan')):8.1f} {b.get('cv', float('nan')):6.1f}")
    for model, modes in thresholds.items():
        vals = ", ".join(f"{m}: {v:.0f}" for m, v in modes.items() if v is not None)
        if vals:
            print(f"  learned TI threshold, {model}: {vals} J m-2 K-1 s-1/2")
    print(f"\noutputs in {out}/:")
    for name in ("footprints.gpkg", "gts_fits.csv", "training_table.csv", "table2.md", "table2.json", "models/",
                 "footprints_ti.gpkg",
                 "drives_matched.gpkg", "fig7_slip_vs_slope.png", "fig8_experts.png", "figures/"):
        if (out / name).exists():
            print(f"  {out / name}")
    for name, path in summary.get("riskmaps", {}).items():
        print(f"  {out / path}  ({name})")
    if "export" in summary:
        print(f"  {summary['export']['path']}  (everything, for QGIS/GDAL)")
    steps = ", ".join(f"{k} {v:.1f} s" for k, v in summary["timings_s"].items())
    print(f"\ndone in {total_s:.1f} s ({steps})")


def _serve(scene: Path, out: Path, host: str, port: int, token: str | bool | None) -> int:
    from gisslip.run import Run
    from gisslip.viewer import Viewer

    warn_if_exposed(host, token)
    run = Run.open(out)
    viewer = Viewer(run.scene(), run=run, host=host, port=port, token=token).start()
    announce(viewer)
    print("serving until Ctrl-C")
    try:
        viewer.serve_forever()
    except KeyboardInterrupt:  # Ctrl-C is how a demo ends
        viewer.stop()
    print("viewer stopped")
    return 0
