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
        b = li["bounds"]
        extent = "" if any(v != v for v in b) else f"  extent {b[2] - b[0]:.4g} x {b[3] - b[1]:.4g} {li['crs_units']}"
        print(f"  {name:<16} {li['plugin']:<15} {li['kind']:<7} {li['units'] or '-':<18}{extent}  {li['path']}")
    return 0
