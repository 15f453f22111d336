"""KRC's type-52 output (a "bin5" file, ``K4OUT = 52``) into the repository's CSV tables.

The file (KRC ``tdisk8.f``, ``KODE`` 6 and 2; the bin5 layout in KRC's ``doc/bin5.tex``) is
an ASCII header of a multiple of 512 bytes, whose first integers are the IDL size of the
array: 5 dimensions ``(N24, 7, NLAT, NDX + NSOUT, NCASE)``, fastest first, word type 5
(float64), the element count and the header length; then the array, little-endian. Per
case, the first ``NDX`` "seasons" hold the case header: 4 size words, KRC's common
``KRCCOM`` (``NWKRC`` = 214 words: the 96 real parameters and transfer values of
``krcc8m.f``, then ALAT, ELEV, the integers, ...) as it stood after the case's first output
season, and per output season DJU5, SUBS, PZREF, TAUD, SUMF. Each output season holds, per
time of day: Ts, Tb (KRC's top-of-atmosphere bolometric temperature), Ta, the downward
solar and IR flux at the surface, and two rows of scalars (days computed in the season,
the RMS midnight change of the last sol, mean Ta, the layer minima; the frost at the end of
the season, the frost albedo, the mean surface heat flow, the layer maxima).

KRC stores the state at the end of each of its output steps: value ``j`` (0-based) of a
day of ``N24`` is the end of step ``(j + 1) N2 / N24``; the CSVs label the end of the sol
(24:00) as hour 0.00, so their row ``k`` is value ``k - 1`` (``numpy.roll`` by one).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

#: Number of 8-byte words of KRCCOM (krcc8m.f: N4KRC / 2).
NWKRC = 214
#: The 96 real words of KRCCOM, in order (krcc8m.f's COMMON /KRCCOM/; CC* are the
#: temperature-dependent conductivity and heat-capacity coefficients).
KRCCOM_REALS = (
    "ALB EMIS SKRC COND2 DENS2 PERIOD SPHT DENS CABR AMW ABRPHA PTOTAL FANON TATM TDEEP SPHT2 TAUD "
    "DUSTA TAURAT TWILI ARC2 ARC3 SLOPE SLOAZI TFROST CFROST AFROST FEMIS AF1 AF2 FROEXT FD32 RLAY "
    "FLAY CONVF DEPTH DRSET PHOG GGT DTMAX DJUL DELJUL SDEC DAU SUBS SOLCON GRAV ATMCP "
    + " ".join(f"CC{i}" for i in range(16))
    + " HUGE TINY EXPMIN YRIDAY FLOST RGAS TATMIN PRES OPACITY TAUIR TAUEFF TATMJ SKYFAC TFNOW AFNOW "
    "PZREF SUMF TEQUIL TBLOW HOURO SCALEH BETA DJU5 DAM EFROST DLAT COND DIFFU SCALE PIVAL SIGSB RADC"
).split()
#: Offsets of ALAT(1) and ELEV(1) (MAXN4 = 37 latitudes each) in KRCCOM.
_ALAT, _ELEV = 96, 133


class T52Error(ValueError):
    """The file is not a KRC type-52 bin5 file of the expected layout."""


@dataclass(frozen=True)
class T52:
    """A type-52 file: ``common`` (n_case, 96) KRCCOM reals named by ``KRCCOM_REALS``,
    ``lat_deg`` and ``elev_km`` (n_case, n_lat), per output season ``season`` (n_case,
    n_season, 5) DJU5, SUBS, PZREF, TAUD, SUMF, and ``data`` (n_case, n_season, n_lat, 7,
    n24): Ts, Tb, Ta, down solar, down IR, scalars (NDJ4, DTM4, TTA4, ...), (FROST4,
    AFRO4, HEATMM, ...) at KRC's own time order (end of step)."""

    common: NDArray[np.float64]
    lat_deg: NDArray[np.float64]
    elev_km: NDArray[np.float64]
    season: NDArray[np.float64]
    data: NDArray[np.float64]
    header: str

    def value(self, name: str) -> NDArray[np.float64]:
        """One KRCCOM real of every case, e.g. ``t.value("PRES")`` (local pressure, Pa)."""
        return self.common[:, KRCCOM_REALS.index(name)]


def read_t52(path: str | Path) -> T52:
    """Read a KRC type-52 file by its bin5 header."""
    path = Path(path)
    raw = path.read_bytes()
    head = raw[:512].decode("ascii", "replace")
    toks = head.split("<<")[0].split()
    try:
        nd = int(toks[0])
        dims = [int(x) for x in toks[1:1 + nd]]
        word, count, head_len = (int(x) for x in toks[1 + nd:4 + nd])
    except (ValueError, IndexError) as exc:
        raise T52Error(f"{path}: not a bin5 file (header {head[:60]!r})") from exc
    if nd != 5 or word != 5 or dims[1] != 7 or count != int(np.prod(dims)):
        raise T52Error(f"{path}: expected a type-52 array (N24, 7, NLAT, seasons, cases) of float64, "
                       f"found dims {dims} word type {word}")
    if len(raw) < head_len + 8 * count:
        raise T52Error(f"{path}: truncated ({len(raw)} bytes, expected {head_len + 8 * count})")
    n24, _, n_lat, n_seas, n_case = dims
    a = np.frombuffer(raw, dtype="<f8", offset=head_len, count=count).reshape(n_case, n_seas, n_lat, 7, n24)
    flat = a.reshape(n_case, n_seas, -1)
    front = flat[0, 0, :4]
    if int(front[0]) != NWKRC:
        raise T52Error(f"{path}: KRCCOM of {int(front[0])} words, expected {NWKRC} (KRC v4 layout)")
    ndx, nsout = int(front[2]), int(front[3])
    if ndx + nsout != n_seas:
        raise T52Error(f"{path}: {ndx} header and {nsout} output seasons do not make {n_seas}")
    hdr = flat[:, :ndx, :].reshape(n_case, -1)
    com = hdr[:, 4:4 + NWKRC]
    seas = hdr[:, 4 + NWKRC:4 + NWKRC + 5 * nsout].reshape(n_case, 5, nsout).transpose(0, 2, 1)
    return T52(common=com[:, :96].copy(), lat_deg=com[:, _ALAT:_ALAT + n_lat].copy(),
               elev_km=com[:, _ELEV:_ELEV + n_lat].copy(), season=seas.copy(), data=a[:, ndx:].copy(),
               header=head.split("C_END")[0].strip())


def at_csv_hours(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """KRC's end-of-step values (last axis) in the CSVs' order: row 0 is the end of the sol."""
    return np.roll(x, 1, axis=-1)


_PRT_RECORD = re.compile(r"^(?P<ip>[ \d]{6}\d)(?P<frost>[ -]*\d+\.\d{3})(?=\s|$)")
#: The line KRC prints at the end of every case (``krc8.f``: ``Case  N  DTIME: ...``, I3: ``Case100`` from case 100).
_PRT_CASE_END = re.compile(r"^\s*Case\s*(?P<case>\d+)\s+DTIME:")


def read_prt_frost(path: str | Path, n_case: int, n24: int = 96) -> NDArray[np.float64]:
    """The frost amount (kg m^-2) at the ``n24`` print times of the last printed sol of every
    case, (n_case, n24), from KRC's print file of a deck run with LP3 and NMHA = n24
    (``write_deck(..., print_frost=True)``). KRC prints (``tday8.f`` 858, FORMAT
    ``I7, F8.3, 12F8.1``) the print index, the frost and the layer temperatures at those
    times on the last sol of each season; the frost set's amounts were read so
    (``tests/data/krc/frost/README.md`` section 5). A case ends at KRC's ``Case N DTIME:``
    line; the sol read is the case's last complete printed one (KRC printed a season's last
    sol twice in one case of the ``frost_slopes`` set: 81 printed sols for 80 seasons). In
    KRC's time order (end of step)."""
    out: list[list[float]] = []
    last: list[float] | None = None
    run: list[float] = []
    for line in Path(path).read_text(errors="replace").splitlines():
        end = _PRT_CASE_END.match(line)
        if end is not None:
            if last is None:
                raise T52Error(f"{path}: case {end['case']} has no printed sol of {n24} times "
                               "(was the deck run with print_frost?)")
            out.append(last)
            last, run = None, []
            continue
        m = _PRT_RECORD.match(line)
        if m is None:
            continue
        ip = int(m["ip"])
        if ip == 1:
            run = []
        if ip != len(run) + 1:
            continue
        run.append(float(m["frost"]))
        if len(run) == n24:
            last = run
    if len(out) != n_case:
        raise T52Error(f"{path}: {len(out)} cases ended (KRC's 'Case N DTIME:' lines), expected {n_case}")
    return np.array(out, dtype=np.float64)
