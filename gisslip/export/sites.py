"""The per-site summary table (the paper's Table I)."""

from __future__ import annotations

import numpy as np

from gisslip.errors import InputError
from gisslip.layer import Style


def sites_summary(table, *, site: str = "site", locations=None):
    """One row per site: counts, sols, slope and slip extremes, median TIs (the paper's Table I).

    Parameters
    ----------
    table : pandas.DataFrame
        Drives or a training table with a ``site`` column; ``sol``, ``slope_deg`` (deg),
        ``slip_pct`` (%), ``ti_gts``/``ti_themis`` (J m-2 K-1 s-1/2), ``length_m`` (m) and
        ``*distance*`` (m) columns are summarised when present.
    site : str
        The grouping column.
    locations : geopandas.GeoDataFrame, optional
        Features with the same ``site`` column (the drives): each site gets the centroid of
        its features' centroids as a Point, and the result is a GeoDataFrame.

    Returns
    -------
    pandas.DataFrame or geopandas.GeoDataFrame
        Columns ``site``, ``n_drives``, ``sol_first``, ``sol_last``, ``slope_deg_max``,
        ``slope_deg_mean``, ``slip_pct_max``, ``slip_pct_mean``, ``ti_gts_median``,
        ``ti_themis_median``, ``length_m_total``, ``<distance>_mean`` (those whose source
        columns exist).
    """
    import pandas as pd

    if site not in table.columns:
        raise InputError(f"no {site!r} column to summarise sites by", source="sites summary", field=site)
    frame = pd.DataFrame(table.drop(columns="geometry", errors="ignore"))
    g = frame.groupby(site, sort=True)
    out = pd.DataFrame({"n_drives": g.size()})
    numeric = {c for c in frame.columns if c != site and np.asarray(frame[c]).dtype.kind in "fiu"}
    if "sol" in numeric:
        out["sol_first"] = g["sol"].min()
        out["sol_last"] = g["sol"].max()
    for col in ("slope_deg", "slip_pct"):
        if col in numeric:
            out[f"{col}_max"] = g[col].max()
            out[f"{col}_mean"] = g[col].mean()
    for col in ("ti_gts", "ti_themis"):
        if col in numeric:
            out[f"{col}_median"] = g[col].median()
    if "length_m" in numeric:
        out["length_m_total"] = g["length_m"].sum()
    for col in sorted(c for c in numeric if "distance" in c):
        out[f"{col}_mean"] = g[col].mean()
    out = out.reset_index()
    if locations is not None and site in getattr(locations, "columns", ()) and len(locations):
        import geopandas as gpd
        import shapely

        cent = locations.geometry.centroid
        xy = pd.DataFrame({site: locations[site].to_numpy(), "x": cent.x.to_numpy(), "y": cent.y.to_numpy()})
        mean = xy.groupby(site)[["x", "y"]].mean()
        xs = out[site].map(mean["x"]).to_numpy(float)
        ys = out[site].map(mean["y"]).to_numpy(float)
        geom = [shapely.Point(x, y) if np.isfinite(x) else None for x, y in zip(xs, ys, strict=True)]
        return gpd.GeoDataFrame(out, geometry=geom, crs=locations.crs)
    return out


#: Default style of the sites summary (magenta points).
SITES_STYLE = Style(label="Sand sites", color="#ff3fb4", line_width=3.0)
