"""``gisslip run SCENE -o RUN``: the whole chain on any scene, with its settings from ``scene.toml``."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

NAME = "run"
HELP = "run the chain (footprints, TI fits, matching, slip models, risk maps, export) on a scene into a run folder"


def add_arguments(p: argparse.ArgumentParser) -> None:
    from gisslip.pipeline import STEPS

    p.add_argument("scene", help="scene folder (with scene.toml, e.g. from `gisslip init`) or manifest")
    p.add_argument(
        "-o", "--out", required=True, metavar="RUN", help="run folder to write (steps reused when unchanged)"
    )
    p.add_argument("--only", nargs="+", choices=STEPS, default=(), metavar="STEP",
                   help=f"run only these steps (the others must have run): {', '.join(STEPS)}")
    p.add_argument("--from", dest="from_step", choices=STEPS, metavar="STEP",
                   help="run this step and every later one, even if unchanged")


def run(args: argparse.Namespace) -> int:
    from gisslip.cli.demo import print_summary
    from gisslip.pipeline import run_chain

    started = time.perf_counter()
    print(f"gisslip run: scene {args.scene} -> run folder {args.out}")
    summary = run_chain(args.scene, args.out, only=tuple(args.only), from_step=args.from_step)
    if summary.get("partial"):
        steps = ", ".join(f"{k} {v:.1f} s" for k, v in summary["timings_s"].items())
        print(f"done in {time.perf_counter() - started:.1f} s ({steps})")
        return 0
    print_summary(summary, Path(args.out), time.perf_counter() - started)
    return 0
