"""``gisslip rems-ti``: TI and albedo per sol from the REMS daily ground-temperature extremes."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from gisslip.cli import _options as opt

NAME = "rems-ti"
HELP = "Fit thermal inertia and albedo per sol from the REMS daily max/min ground temperature."


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("csv", metavar="SOURCE",
                        help="REMS daily summary CSV (REMS_daily_weather.csv), or REMS RMD products: a folder "
                             "(any depth) or one RMD label (.xml or .LBL); their daily GTS extremes are taken "
                             "from the rows that pass the paper's filters")
    parser.add_argument("-o", "--output", required=True,
                        help="output folder (writes rems_ti.csv and rems_ti_vs_sol.png) or a .csv "
                             "path (the plot goes beside it with .png)")
    parser.add_argument("--tau", type=opt.finite_nonnegative, default=0.5,
                        help="visible dust opacity referenced to 546 Pa (default 0.5)")
    parser.add_argument("--emissivity", type=opt.finite_positive, default=1.0, help="surface emissivity (default 1.0)")
    parser.add_argument("--lat", type=opt.finite, default=None, help="latitude, deg (default Gale, -4.59)")
    parser.add_argument("--seasonal", action="store_true",
                        help="spin the model up through the seasons (the ground remembers earlier "
                             "seasons, as KRC's normal run) instead of at the sol's fixed Ls")


def run(args: argparse.Namespace) -> int:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from gisslip._atomic import atomic_path, write_text_atomic
    from gisslip.errors import InputError
    from gisslip.overwrite import refuse_overwrite
    from gisslip.thermal.model import ThermalConfig
    from gisslip.thermal.orbit import GALE_LAT_DEG
    from gisslip.thermal.rems import TABLE_I_SOLS, fit_rems_daily, read_rems_daily

    src = Path(args.csv)
    products = src.is_dir() or src.suffix.lower() in (".xml", ".lbl")
    if not (src.is_file() or src.is_dir()):
        raise InputError("no such file", source=src)
    out = Path(args.output)
    if out.suffix.lower() == ".csv":
        table_path, plot_path = out, out.with_suffix(".png")
    else:
        table_path, plot_path = out / "rems_ti.csv", out / "rems_ti_vs_sol.png"
    refuse_overwrite([table_path, plot_path], {"CSV": src})
    daily = _daily_from_products(src) if products else read_rems_daily(src)
    config = ThermalConfig(spinup="seasonal") if args.seasonal else None
    res = fit_rems_daily(daily, lat_deg=GALE_LAT_DEG if args.lat is None else args.lat, tau=args.tau,
                         emissivity=args.emissivity, config=config)
    write_text_atomic(table_path, res.to_csv(index=False, float_format="%.4f"))

    fig = Figure(figsize=(9, 4))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    ok = res["fit_flags"] == ""
    ax.semilogy(res.loc[ok, "sol"], res.loc[ok, "ti"], ".", ms=2, color="C0", label="per-sol fit")
    if (~ok).any():
        ax.semilogy(res.loc[~ok, "sol"], res.loc[~ok, "ti"], "x", ms=4, color="C3", label="flagged")
    t1 = res[res["sol"].isin(TABLE_I_SOLS)]
    ax.semilogy(t1["sol"], t1["ti"], "o", mfc="none", color="C1", label="paper Table I sols")
    ax.axhspan(265, 375, xmin=0, xmax=100 / max(res["sol"].max(), 1), color="C2", alpha=0.3,
               label="Hamilton et al. 2014, sols 1-100")
    ax.set_xlabel("sol")
    ax.set_ylabel("thermal inertia (J m$^{-2}$ K$^{-1}$ s$^{-1/2}$)")
    ax.set_title(f"TI from REMS daily max/min ground temperature (tau {args.tau:g} at 546 Pa, "
                 f"emissivity {args.emissivity:g})")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    with atomic_path(plot_path) as tmp:
        fig.savefig(tmp, format="png", dpi=120)

    first = res[(res["sol"] >= 1) & (res["sol"] <= 100) & ok]
    med_100 = float(np.median(first["ti"])) if len(first) else float("nan")
    med_t1 = float(np.median(t1["ti"])) if len(t1) else float("nan")
    n_frost = int(res["fit_flags"].str.split(",").apply(lambda f: "frost" in f).sum())
    if products:
        print(f"daily extremes from RMD products: {len(daily)} sols under {src}")
    print(f"sols fitted: {len(res)} ({int((~ok).sum())} flagged, {n_frost} of them at the CO2 frost point; "
          f"{daily.attrs.get('dropped', 0)} rows without usable values)")
    print(f"median TI sols 1-100: {med_100:.0f} J m-2 K-1 s-1/2 over {len(first)} sols "
          "(Hamilton et al. 2014: 265-375)")
    print(f"median TI over the paper's Table I sols {', '.join(map(str, TABLE_I_SOLS))}: {med_t1:.0f} "
          f"over {len(t1)} sols")
    print(f"wrote {table_path} and {plot_path}")
    return 0


def _daily_from_products(src: Path):
    """``sol, ls_deg, t_max_k, t_min_k, pressure_pa`` from RMD products (a folder or a label)."""
    from gisslip.errors import InputError
    from gisslip.rems_products import daily_extremes, find_products, read_rmd
    from gisslip.thermal.orbit import ls_from_msl_sol

    labels = [rmd for rmd, _ in find_products(src)] if src.is_dir() else [src]
    daily = daily_extremes(read_rmd(p) for p in labels)
    daily = daily[(daily["n_samples"] > 0) & daily["pressure_pa"].notna()].reset_index(drop=True)
    if daily.empty:
        raise InputError(f"no sol with GTS samples that pass the filters (ASIC power, recalibration, shadow) and "
                         f"a pressure in {len(labels)} RMD product(s)", source=src, field="GTS_CONFIDENCE_LEVEL")
    daily["ls_deg"] = ls_from_msl_sol(daily["sol"].to_numpy(float))
    daily.attrs["dropped"] = 0
    return daily[["sol", "ls_deg", "t_max_k", "t_min_k", "pressure_pa"]]
