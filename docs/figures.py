"""The figures README.md and the docs quote, made from a run (so the text cannot drift).

Each quoted figure sits between markers, ``<!-- figure:NAME -->...<!-- /figure:NAME -->``
(HTML comments: invisible when rendered). This script computes every figure from a run
folder of the sample scene and the sample data, and rewrites the marked text::

    python docs/figures.py out            # rewrite README.md, sample_data/README.md, docs/*.md
    python docs/figures.py out --check    # exit 1, naming each figure that differs

``tests/test_docs.py`` runs the check against the suite's own sample run.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections.abc import Callable
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
FILES = [REPO / "README.md", REPO / "sample_data" / "README.md", *sorted((REPO / "docs").glob("*.md"))]
MARKER = re.compile(r"<!-- figure:(?P<name>[a-z0-9_]+) -->(?P<body>.*?)<!-- /figure:(?P=name) -->", re.S)
_LABELS = {"single": "single expert (slope only)", "two_expert_themis": "two-expert THEMIS",
           "two_expert_gts": "two-expert GTS"}


def _table2(run: Path) -> dict:
    return json.loads((run / "table2.json").read_text())


def table2_markdown(run: Path) -> str:
    rmse = _table2(run)["rmse"]
    rows = ["| RMSE, slip % | no resampling, best fit | CV | resampling, best fit | CV |",
            "| --- | --- | --- | --- | --- |"]
    for model, label in _LABELS.items():
        a, b = rmse[model]["no_resampling"], rmse[model]["resampling"]
        rows.append(f"| {label} | {a['best_fit']:.1f} | {a['cv']:.1f} | {b['best_fit']:.1f} | {b['cv']:.1f} |")
    return "\n" + "\n".join(rows) + "\n"


def calibration_markdown(run: Path) -> str:
    t2 = _table2(run)
    rows = ["| model | mode | RMSE CV | CRPS CV | ECE | 90 % coverage | between-site sd, % |",
            "| --- | --- | ---: | ---: | ---: | ---: | ---: |"]
    for model, label in _LABELS.items():
        for mode in ("no_resampling", "resampling"):
            cal = t2["calibration"][model][mode]
            rows.append(f"| {label} | {mode.replace('_', ' ')} | {t2['rmse'][model][mode]['cv']:.1f} "
                        f"| {t2['crps'][model][mode]['cv']:.2f} | {cal['ece']:.3f} | {cal['coverage_90']:.3f} "
                        f"| {cal['site_sd_pct']:.1f} |")
    return "\n" + "\n".join(rows) + "\n"


def calibration_floor_markdown(run: Path) -> str:
    """The CV's ECE with its site-bootstrap interval beside the ECE of calibrated forecasts."""
    t2 = _table2(run)
    rows = ["| model | mode | ECE | 95 % interval | calibrated, independent: mean | 95 % | p | rho "
            "| calibrated, site-correlated: mean | 95 % | p |",
            "| --- | --- | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for model, label in _LABELS.items():
        for mode in ("no_resampling", "resampling"):
            cal = t2["calibration"][model][mode]
            ind, cor = cal["calibrated_independent"], cal["calibrated_site_correlated"]
            lo, hi = cal["ece_interval_95"]
            rows.append(f"| {label} | {mode.replace('_', ' ')} | {cal['ece']:.3f} | [{lo:.3f}, {hi:.3f}] "
                        f"| {ind['mean']:.3f} | {ind['q95']:.3f} | {ind['p_value']:.2f} | {cor['rho']:.2f} "
                        f"| {cor['mean']:.3f} | {cor['q95']:.3f} | {cor['p_value']:.2f} |")
    return "\n" + "\n".join(rows) + "\n"


def threshold(model: str) -> Callable[[Path], str]:
    def value(run: Path) -> str:
        t = _table2(run)["thresholds"][model]["resampling"]
        return "none" if t is None else f"{t:.0f}"  # a fit without a threshold says so
    return value


def n_drives(run: Path) -> str:
    import pyogrio

    return f"{len(pyogrio.read_dataframe(REPO / 'sample_data' / 'drives.gpkg')):,d}"


def n_traverse_segments(run: Path) -> str:
    import gisslip

    return f"{len(gisslip.open_layer(REPO / 'sample_data' / 'traverse.geojson').data):,d}"


def footprint_area(run: Path) -> str:
    from gisslip import GTSMount, RoverPose, gts_footprint
    from gisslip.crs import DEFAULT_PROJECTED

    poly = gts_footprint(RoverPose(x=0.0, y=0.0, z=0.0, yaw_deg=35.0, crs=DEFAULT_PROJECTED), GTSMount.curiosity())
    return f"{poly.area:.0f}"


FIGURES: dict[str, Callable[[Path], str]] = {
    "table2": table2_markdown,
    "calibration": calibration_markdown,
    "calibration_floor": calibration_floor_markdown,
    "threshold_gts": threshold("two_expert_gts"),
    "threshold_themis": threshold("two_expert_themis"),
    "n_drives": n_drives,
    "n_traverse_segments": n_traverse_segments,
    "footprint_area_m2": footprint_area,
}


def render(text: str, values: dict[str, str]) -> str:
    def sub(m: re.Match) -> str:
        name = m.group("name")
        if name not in values:
            raise KeyError(f"unknown figure {name!r}; known: {sorted(values)}")
        return f"<!-- figure:{name} -->{values[name]}<!-- /figure:{name} -->"
    return MARKER.sub(sub, text)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path, help="run folder of the sample scene (gisslip demo --out DIR)")
    parser.add_argument("--check", action="store_true", help="only compare; exit 1 if any figure differs")
    args = parser.parse_args(argv)
    values = {name: make(args.run) for name, make in FIGURES.items()}
    stale = []
    for path in FILES:
        text = path.read_text()
        new = render(text, values)
        if new != text:
            stale += [f"{path.relative_to(REPO)}: {m.group('name')}" for m, n in
                      zip(MARKER.finditer(text), MARKER.finditer(new), strict=False) if m.group(0) != n.group(0)]
            if not args.check:
                from gisslip._atomic import write_text_atomic

                write_text_atomic(path, new)
    if stale:
        print(("figures that differ from the run:\n  " if args.check else "rewrote:\n  ") + "\n  ".join(stale))
    return 1 if stale and args.check else 0


if __name__ == "__main__":
    sys.exit(main())
