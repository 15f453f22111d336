"""REMS RMD and ADR products of made-up sols, in the real layout, from real labels and rows.

The published labels fix every field's place, type and length; a few real rows give the
separators, the text fields and plausible values. :func:`synthetic_sol` writes a sol of the
real size (30,801 rows, or any number) with a diurnal GTS curve, hourly blocks of 1 Hz
samples, a stationary rover (or one that drives during a given hour) and the real rows'
fields elsewhere; every value is written through the label's field definitions
(:func:`gisslip.pds_table.write_table_bytes`). :func:`write_products` writes a sol's two
tables with both labels, the product ids and file names changed to the sol's.

Used by the tests (full-size bodies of the real labels), the benchmark
(``benchmarks/bench_rems_products.py``) and anyone who wants products to try the readers on.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any

import numpy as np

from gisslip.pds_table import ProductLabel, read_label, write_table_bytes
from gisslip.rems_products import LMST_LAYOUT, LTST_LAYOUT, format_sol_time

__all__ = ["RemsTemplates", "SyntheticSol", "synthetic_sol", "write_products", "sample_templates", "SOL_SECONDS",
           "TEMPLATE_SOL"]

#: A sol in SI seconds.
SOL_SECONDS = 88_775.244
#: Sol of the template products (sol 4803's RMD and ADR).
TEMPLATE_SOL = 4803


@dataclasses.dataclass(frozen=True)
class RemsTemplates:
    """The real labels and rows a synthetic sol is written from."""

    rmd_label: ProductLabel
    adr_label: ProductLabel
    rmd_rows: np.ndarray  # (n, RMD record length) real records
    adr_corrections: bytes
    adr_rows: np.ndarray  # (n, ADR record length) real geometry records

    @classmethod
    def from_files(cls, rmd_label: str | os.PathLike[str], rmd_rows: str | os.PathLike[str],
                   adr_label: str | os.PathLike[str], adr_rows: str | os.PathLike[str]) -> RemsTemplates:
        """From the labels and excerpt tables (RMD rows; ADR corrections record then rows)."""
        rl, al = read_label(rmd_label), read_label(adr_label)
        rt, (ac, ag) = rl.table(0), al.tables
        rb, ab = Path(rmd_rows).read_bytes(), Path(adr_rows).read_bytes()
        return cls(rmd_label=rl, adr_label=al,
                   rmd_rows=np.frombuffer(rb, np.uint8).reshape(-1, rt.record_length),
                   adr_corrections=ab[:ac.record_length],
                   adr_rows=np.frombuffer(ab[ag.offset:], np.uint8).reshape(-1, ag.record_length))

    @property
    def first_timestamp(self) -> float:
        from gisslip.pds_table import field_bytes, parse_numbers

        f = self.rmd_label.table(0).field("TIMESTAMP")
        return float(parse_numbers(field_bytes(self.rmd_rows[:1], f))[0][0])


@dataclasses.dataclass
class SyntheticSol:
    """A made-up sol's records: RMD rows, ADR corrections record then geometry rows."""

    sol: int
    rmd: np.ndarray
    adr: np.ndarray
    product_id: str

    @property
    def nbytes(self) -> int:
        return int(self.rmd.nbytes + self.adr.nbytes)


def _clock(rows: int, sol: int, first_ts: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """TIMESTAMP, LMST seconds and LTST seconds: 24 hourly blocks of 1 Hz samples."""
    per = -(-rows // 24)
    block, i = np.divmod(np.arange(rows), per)
    ts = np.floor(first_ts + (sol - TEMPLATE_SOL) * SOL_SECONDS) + np.floor(block * SOL_SECONDS / 24) + i
    lmst = 90.941 + (ts - ts[0]) * 86_400.0 / SOL_SECONDS
    return ts, lmst, (lmst + 1_835.0) % 86_400.0


def synthetic_sol(templates: RemsTemplates, sol: int, *, rows: int | None = None, seed: int = 0,
                  position_m: tuple[float, float, float] = (-13_017.88, 3_761.51, 976.76), yaw_deg: float = -167.69,
                  drive_hour: int | None = None, drive_m: tuple[float, float] = (12.0, -5.0)) -> SyntheticSol:
    """A sol of RMD and ADR records (see the module notes).

    Parameters
    ----------
    rows : int, optional
        Records per table (default: the labels' 30,801).
    position_m, yaw_deg : the rover's MSL_TOPO position and ROVER_YAW (default: sol 4803's).
    drive_hour : int, optional
        The rover drives ``drive_m`` (north, west metres) during this hour's block: its rows
        have a velocity, changing positions and the GTS ``rover_still`` flag 0.
    """
    rt = templates.rmd_label.table(0)
    gt = templates.adr_label.tables[1]
    n = rt.records if rows is None else rows
    rng = np.random.default_rng(seed + sol)
    ts, lmst, ltst = _clock(n, sol, templates.first_timestamp)
    h = ltst / 3600.0
    temp = 232.0 + 42.0 * np.cos(2 * np.pi * (h - 13.0) / 24.0) + 6.0 * np.cos(4 * np.pi * (h - 13.0) / 24.0)
    temp = np.round(temp + rng.normal(0.0, 0.6, n), 2)
    x = np.full(n, position_m[0])
    y = np.full(n, position_m[1])
    velocity = np.zeros(n)
    conf = np.full(n, "1111", dtype="U8")
    conf[(h > 14.5) & (h < 15.0)] = "1110"  # a rover shadow on the footprint
    if drive_hour is not None:
        per = -(-n // 24)
        drive = (np.arange(n) // per) == drive_hour
        k = np.cumsum(drive) / max(int(drive.sum()), 1)
        after = np.arange(n) >= np.flatnonzero(drive)[-1] if drive.any() else np.zeros(n, bool)
        frac = np.where(drive, k, np.where(after, 1.0, 0.0))
        x, y = x + frac * drive_m[0], y + frac * drive_m[1]
        velocity[drive] = 100.0
        conf[drive] = "1101"
    times = {"TIMESTAMP": ts, "LMST": format_sol_time(np.full(n, sol), lmst, LMST_LAYOUT).view(f"S{len(LMST_LAYOUT)}"),
             "LTST": format_sol_time(np.full(n, sol), ltst, LTST_LAYOUT).view(f"S{len(LTST_LAYOUT)}")}
    rmd = write_table_bytes({**times, "BRIGHTNESS_TEMP": temp, "GTS_CONFIDENCE_LEVEL": conf,
                             "BRIGHTNESS_TEMP_LONG_TERM_UNCERTAINTY": np.full(n, 3.6),
                             "BRIGHTNESS_TEMP_SHORT_TERM_UNCERTAINTY": np.round(rng.uniform(0.45, 0.55, n), 2),
                             "PRESSURE": np.round(780.0 + 5.0 * np.sin(2 * np.pi * h / 24.0), 2)},
                            rt, bytes(templates.rmd_rows[min(10, len(templates.rmd_rows) - 1)]), rows=n)
    geo = write_table_bytes({**times, "ROVER_POSITION_X": x, "ROVER_POSITION_Y": y,
                             "ROVER_POSITION_Z": np.full(n, position_m[2]), "ROVER_VELOCITY": velocity,
                             "ROVER_YAW": np.full(n, yaw_deg),
                             "SOLAR_LONGITUDE_ANGLE": np.round((h * 15.0 + 180.0) % 360.0 - 180.0, 2)},
                            gt, bytes(templates.adr_rows[0]), rows=n)
    corrections = np.frombuffer(templates.adr_corrections, np.uint8).reshape(1, -1)
    template_id = str(templates.rmd_label.attrs.get("PRODUCT_ID", ""))
    sclk = int(ts[0]) - 65
    return SyntheticSol(sol=sol, rmd=rmd, adr=np.concatenate([corrections, geo]),
                        product_id=f"RME_{sclk:09d}RMD{sol:04d}0000000_______P1" if template_id else "")


def _relabel(text: str, old_id: str, new_id: str, sol: int, rows: int, old_rows: int, n_tables: int) -> str:
    """A template label for another sol and row count: product id (and file names), sol, rows."""
    import re

    text = text.replace(old_id, new_id).replace(old_id.lower(), new_id.lower())  # PDS4 logical_identifier
    text = re.sub(r"(PLANET_DAY_NUMBER\s*=\s*)\d+", rf"\g<1>{sol}", text)
    if rows != old_rows:
        extra = n_tables - 1
        text = re.sub(rf"<records>{old_rows + extra}</records>", f"<records>{rows + extra}</records>", text)
        text = re.sub(rf"<records>{old_rows}</records>", f"<records>{rows}</records>", text)
        text = re.sub(rf"(ROWS\s*=\s*){old_rows}\b", rf"\g<1>{rows}", text)
        text = re.sub(rf"(FILE_RECORDS\s*=\s*){old_rows + extra}\b", rf"\g<1>{rows + extra}", text)
    return text


def write_products(folder: str | os.PathLike[str], templates: RemsTemplates, day: SyntheticSol, *,
                   labels: tuple[str, ...] = (".xml", ".LBL")) -> tuple[Path, Path]:
    """Write a sol's RMD and ADR tables and labels (``labels``: which of the two label kinds)
    into ``folder``; returns the RMD and ADR label paths (the first kind)."""
    from gisslip._atomic import atomic_path

    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for kind, lab, records in (("RMD", templates.rmd_label, day.rmd), ("ADR", templates.adr_label, day.adr)):
        old_id = str(lab.attrs.get("PRODUCT_ID") or lab.path.stem)
        new_id = day.product_id.replace("RMD", kind)
        rows = len(day.rmd)
        with atomic_path(out / f"{new_id}.TAB") as tmp:
            Path(tmp).write_bytes(records.tobytes())
        for suffix in labels:
            src = lab.path.with_suffix(suffix)
            text = _relabel(src.read_text(), old_id, new_id, day.sol, rows, lab.tables[-1].records, len(lab.tables))
            with atomic_path(out / f"{new_id}{suffix}") as tmp:
                Path(tmp).write_text(text)
        paths.append(out / f"{new_id}{labels[0]}")
    return paths[0], paths[1]


def sample_templates(folder: str | os.PathLike[str]) -> RemsTemplates:
    """:class:`RemsTemplates` from a folder holding sol 4803's labels and ``*_EXCERPT.TAB`` rows."""
    d = Path(folder)
    rmd = next(d.glob("RME_*RMD*_EXCERPT.TAB"))
    adr = next(d.glob("RME_*ADR*_EXCERPT.TAB"))
    stem = lambda p: p.name.replace("_EXCERPT.TAB", "")  # noqa: E731
    return RemsTemplates.from_files(d / f"{stem(rmd)}.xml", rmd, d / f"{stem(adr)}.xml", adr)


def describe(day: SyntheticSol) -> dict[str, Any]:
    return {"sol": day.sol, "rows": len(day.rmd), "bytes": day.nbytes, "product_id": day.product_id}
