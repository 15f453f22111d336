"""``gisslip make-sample``: rebuild the sample scene from the real traverse (deterministic)."""

from __future__ import annotations

import argparse
from pathlib import Path

NAME = "make-sample"
HELP = "rebuild sample_data/ from Curiosity's real traverse with the seeded generator"


def add_arguments(p: argparse.ArgumentParser) -> None:
    repo = Path(__file__).resolve().parents[2]
    p.add_argument("--traverse", default=str(repo / "sample_data" / "source" / "MSL_traverse.geojson.gz"),
                   help="MMGIS traverse GeoJSON, gzip or not (default: Curiosity's, in sample_data/source/)")
    p.add_argument("-o", "--output", default=str(repo / "sample_data"), help="folder to write (default: sample_data/)")
    p.add_argument("--seed", type=int, help="generator seed (default: the sample's)")


def run(args: argparse.Namespace) -> int:
    import dataclasses

    from gisslip.samplegen import SampleConfig, build_sample

    config = SampleConfig() if args.seed is None else dataclasses.replace(SampleConfig(), seed=args.seed)
    out = build_sample(args.output, args.traverse, config=config)
    size = sum(p.stat().st_size for p in Path(out).iterdir() if p.is_file())
    print(f"make-sample: wrote {out} ({size / 2**20:.1f} MiB)")
    return 0
