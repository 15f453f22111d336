"""``gisslip qml RASTER...``: the QGIS style of a gisslip raster, as ``RASTER.qml`` beside it."""

from __future__ import annotations

import argparse

NAME = "qml"
HELP = "write the QGIS style (.qml beside the file, applied by QGIS on load) of gisslip rasters"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("rasters", metavar="RASTER", nargs="+", help="GeoTIFF of a gisslip layer (a risk map, DTM, TI ...)")
    p.add_argument("--plugin", help="layer plugin (default: the one the file declares or its name suggests)")


def run(args: argparse.Namespace) -> int:
    from gisslip.errors import InputError
    from gisslip.export.geotiff import write_layer_qml
    from gisslip.layer import LayerKind, open_layer

    for path in args.rasters:
        layer = open_layer(path, args.plugin)
        if layer.kind is not LayerKind.RASTER:
            raise InputError("expected a raster layer", source=path)
        print(f"qml: {write_layer_qml(layer)}")  # type: ignore[arg-type]
    return 0
