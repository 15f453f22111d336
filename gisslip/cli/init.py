"""``gisslip init SCENE_DIR --dtm ...``: a ``scene.toml`` that points at the user's own files."""

from __future__ import annotations

import argparse
from pathlib import Path

NAME = "init"
HELP = "write a scene.toml for your own data (each file opened and checked), ready for `gisslip run`"

#: Option -> (layer name, plugin) of each file a scene can hold.
LAYER_OPTIONS = {
    "dtm": ("dtm", "hirise_dtm"),
    "ortho": ("ortho", "hirise_ortho"),
    "ti": ("themis_ti", "themis_ti"),
    "classes": ("terrain_classes", "terrain_classes"),
    "traverse": ("traverse", "traverse"),
    "poses": ("poses", "poses"),
    "drives": ("drives", "drives"),
    "footprints": ("gts_footprints", "gts_footprints"),
    "gts": ("gts_series", "gts_series"),
}
HELPS = {
    "dtm": "DTM raster, metres, projected Mars CRS (HiRISE DTM: GeoTIFF, PDS3 IMG, ISIS3 cube ...); required",
    "ortho": "orthoimage raster",
    "ti": "orbital TI raster (THEMIS)",
    "classes": "terrain-class raster (1 = sand)",
    "traverse": "traverse line layer (MMGIS GeoJSON or any line layer)",
    "poses": "rover poses (MSL waypoint CSV or points)",
    "drives": "drives with slope_deg and slip_pct",
    "footprints": "GTS observation table: which pose saw what, when",
    "gts": "GTS brightness-temperature series (footprint_id, sol, ltst_h, brightness_temp_k)",
}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scene_dir", metavar="SCENE_DIR", help="folder to write scene.toml into (created)")
    for option in LAYER_OPTIONS:
        p.add_argument(f"--{option}", metavar="FILE", required=option == "dtm", help=HELPS[option])
    p.add_argument("--poses-crs", metavar="CRS", help="CRS of a pose CSV's easting/northing (default IAU_2015:49910)")
    p.add_argument("--name", help="scene name (default the folder's name)")
    p.add_argument("--force", action="store_true", help="replace an existing scene.toml")


def _manifest_path(path: Path, folder: Path) -> str:
    """Relative to the scene folder when the file lies inside it (the folder can move), else absolute."""
    real, root = path.resolve(), folder.resolve()
    return str(real.relative_to(root)) if real.is_relative_to(root) else str(real)


def run(args: argparse.Namespace) -> int:
    from gisslip.errors import InputError
    from gisslip.layer import get_plugin
    from gisslip.overwrite import input_file, refuse_overwrite
    from gisslip.pipeline import ChainConfig
    from gisslip.scene import MANIFEST_NAME, Scene, write_manifest

    folder = Path(args.scene_dir)
    manifest = folder / MANIFEST_NAME
    if manifest.exists() and not args.force:
        raise InputError("a scene manifest is already there; give --force to replace it", source=manifest)
    entries, files = {}, []
    for option, (layer, plugin) in LAYER_OPTIONS.items():
        path = getattr(args, option)
        if path is None:
            continue
        path = Path(path)
        if not path.is_file():
            raise InputError("no such file", source=path, field=f"--{option}")
        entry = {"plugin": plugin, "path": _manifest_path(path, folder)}
        if option == "poses" and args.poses_crs:
            entry["crs"] = args.poses_crs
        entries[layer] = entry
        files.append(path)
    refuse_overwrite([manifest], {f"--{option}": getattr(args, option) for option in LAYER_OPTIONS})
    # every file opened and checked by its plugin, in one scene, before anything is written
    layers = {layer: get_plugin(entry["plugin"]).open(path, name=layer, crs=entry.get("crs"))
              for (layer, entry), path in zip(entries.items(), files, strict=True)}
    Scene.from_layers(layers)  # one CRS: rasters in another Mars CRS warp, Earth CRSs are refused
    folder.mkdir(parents=True, exist_ok=True)
    write_manifest(folder, entries, name=args.name or folder.resolve().name, chain=ChainConfig().to_mapping())
    scene = Scene.open(folder)
    print(f"init: wrote {manifest} ({len(scene.layers)} layers, CRS {scene.crs.name})")
    for layer_name, opened in scene.layers.items():
        print(f"  {layer_name:<16} {opened.plugin:<16} {Path(str(input_file(opened))).resolve()}")
    print(f"next: gisslip run {folder} -o RUN_DIR")
    return 0
