"""``gisslip export RUN_DIR -o OUT.gpkg``: a run folder as one GeoPackage (plus GeoTIFF/COG and GeoJSON)."""

from __future__ import annotations

import argparse
from pathlib import Path

NAME = "export"
HELP = "export a run folder to one GeoPackage for QGIS/GDAL (optionally COGs and GeoJSON for web maps)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run_dir", metavar="RUN_DIR", help="run folder, as `gisslip demo --out DIR` writes it")
    p.add_argument("-o", "--output", metavar="OUT.gpkg",
                   help="GeoPackage to write (default RUN_DIR/gisslip_run.gpkg); replaced atomically")
    p.add_argument("--geotiff", metavar="DIR", help="also write each raster as a Cloud Optimized GeoTIFF here")
    p.add_argument("--plain-geotiff", action="store_true", help="tiled GeoTIFFs instead of COGs with --geotiff")
    p.add_argument("--geojson", metavar="DIR",
                   help="also write each vector layer as GeoJSON in Mars lon/lat (IAU_2015:49900) here, "
                        "with MMGIS Enhanced GeoJSON for line layers")
    p.add_argument("--no-overviews", action="store_true", help="skip GeoPackage raster overviews (faster)")
    p.add_argument("--stac", action="store_true",
                   help="also write the run folder's STAC 1.0 catalog (RUN_DIR/stac/catalog.json, an item per product)")


def run(args: argparse.Namespace) -> int:
    from gisslip.errors import InputError
    from gisslip.export import export_run

    out = Path(args.output) if args.output else None
    if out is not None and out.suffix.lower() != ".gpkg":
        raise InputError("expected a .gpkg file name", source=out, field="-o")
    result = export_run(args.run_dir, out, geotiff_dir=args.geotiff, geojson_dir=args.geojson,
                        cog=not args.plain_geotiff, overviews=not args.no_overviews)
    print(f"export: {result.path} ({result.path.stat().st_size / 1e6:.1f} MB, {len(result.tables)} tables, "
          f"{result.seconds:.1f} s)")
    for t in result.tables:
        extent = f"band {t.band}, {t.rows} cells" if t.band else f"{t.rows} rows"
        print(f"  {t.name:<32} {t.data_type:<20} {t.layer} ({extent})")
    for f in result.files:
        print(f"  -> {f}")
    if args.stac:
        from gisslip.export.stac import write_stac

        print(f"stac: {write_stac(args.run_dir)}")
    return 0
