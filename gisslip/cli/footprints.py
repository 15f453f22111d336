"""``gisslip footprints POSES -o OUT.gpkg``: GTS footprints for rover poses."""

from __future__ import annotations

import argparse

from gisslip.cli import _options as opt

NAME = "footprints"
HELP = "compute GTS footprint polygons for rover poses (MSL waypoint CSV or point layer)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "poses", help="poses file: MSL waypoint CSV (easting, northing, elev_geoid, yaw, pitch, roll) or GPKG"
    )
    p.add_argument("-o", "--output", required=True, help="output GeoPackage or GeoJSON")
    p.add_argument("--crs", help="CRS of a CSV's easting/northing (default IAU_2015:49910)")
    p.add_argument("--dtm", help="cast rays onto this DTM instead of the local horizontal plane")
    p.add_argument("--max-range", type=opt.finite_positive, default=100.0,
                   help="ground range cut for cones reaching the horizon, m")
    p.add_argument("--height", type=opt.finite_positive, help="sensor height above ground, m (default Curiosity's 1.6)")


def run(args: argparse.Namespace) -> int:
    import dataclasses
    from typing import cast

    from gisslip.footprint import GTSMount, gts_footprints
    from gisslip.layer import get_plugin
    from gisslip.layer_vector import VectorLayer
    from gisslip.overwrite import refuse_overwrite
    from gisslip.vector_io import write_vector

    refuse_overwrite([args.output], {"POSES": args.poses, "--dtm": args.dtm})
    poses = cast(VectorLayer, get_plugin("poses").open(args.poses, crs=args.crs))  # the poses plugin is a table
    mount = GTSMount.curiosity()
    if args.height is not None:
        mount = dataclasses.replace(mount, height_m=args.height)
    fp = gts_footprints(poses.data, mount, ground=args.dtm, max_range_m=args.max_range)
    fp.insert(0, "footprint_id", fp["pose_id"].to_numpy())
    write_vector(fp, args.output, layer="gts_footprints")
    area = fp["area_m2"]
    print(f"footprints: {len(fp)} written to {args.output} (layer gts_footprints); "
          f"area median {area.median():.1f} m2, range {area.min():.1f}-{area.max():.1f} m2, "
          f"{int(fp['clipped'].sum())} clipped")
    return 0
