"""``gisslip info SCENE``: what a scene (or one layer file) holds."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

NAME = "info"
HELP = "describe a scene folder / manifest, or a single layer file"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scene", help="scene folder (with scene.toml), manifest, or a layer file")
    p.add_argument("--plugin", help="plugin for a single layer file (default: detect)")
    p.add_argument("--json", action="store_true", help="print JSON")


def run(args: argparse.Namespace) -> int:
    from gisslip.layer import open_layer
    from gisslip.scene import MANIFEST_NAME, Scene

    path = Path(args.scene)
    if path.is_dir() or path.name == MANIFEST_NAME or path.suffix == ".toml":
        info = Scene.open(path).info()
    else:
        from gisslip.errors import PluginError
        from gisslip.layer import get_plugin

        if args.plugin is not None:
            try:
                get_plugin(args.plugin)
            except PluginError as exc:
                raise PluginError(f"--plugin: {exc}") from None
        info = {"layers": {path.stem: open_layer(path, plugin=args.plugin).info()}}
    if args.json:
        print(json.dumps(info, indent=2, default=str))
        return 0
    if "crs" in info:
        print(f"scene {info['name']!r}  CRS: {info['crs']}")
    for name, li in info["layers"].items():
        print(f"{name}: {li['plugin']} {li['kind']}, units {li['units'] or '-'}  ({li['path']})")
        for label, text in _details(li):
            print(f"    {label:<8} {text}")
    return 0


def _number(v) -> str:
    return "none" if v is None else f"{v:.6g}"


def _details(li: dict) -> list[tuple[str, str]]:
    rows = []
    if li.get("crs"):
        rows.append(("CRS", li["crs"]))
    b = li["bounds"]
    if not any(v != v for v in b):
        u = li["crs_units"]
        rows.append(("extent", f"{b[2] - b[0]:.6g} x {b[3] - b[1]:.6g} {u} (x {b[0]:.6g} to {b[2]:.6g}, "
                               f"y {b[1]:.6g} to {b[3]:.6g})"))
    if "width" in li:
        rows.append(("size", f"{li['width']:,d} x {li['height']:,d} cells of {li['res'][0]:.6g} x "
                             f"{li['res'][1]:.6g} {li['crs_units']}, {li['dtype']}, nodata {_number(li['nodata'])}"))
        for band in li["bands"]:
            label = band["description"] or band["name"] or "-"
            scaled = (f"; x {band['scale']:.9g} + {band['offset']:.9g} = {band.get('scaled_units') or 'value'}"
                      if "scale" in band else "")  # a scaled band (a HiRISE orthoimage's DN to I/F)
            rows.append((f"band {band['band']}", f"{label} [{band['units'] or '-'}{scaled}]"))
    if "count" in li:
        kinds = ", ".join(li["geometry_types"]) or "no geometry"
        rows.append(("features", f"{li['count']:,d} ({kinds})"))
        rows.append(("fields", ", ".join(f"{k} ({v})" for k, v in li["fields"].items()) or "-"))
    return rows
