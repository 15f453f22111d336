"""Fixed-width ASCII tables of PDS products, read by their labels' own field definitions.

A PDS character table is a run of fixed-length records; its label says where each field
starts, how long it is, its type, unit and special constants. This module reads the label
(a PDS4 ``.xml`` with ``Table_Character`` / ``Record_Character`` / ``Field_Character``, or a
PDS3 ``.LBL`` with ``OBJECT = TABLE`` whose columns are inline or in a ``^STRUCTURE`` format
file beside it) and converts the table's bytes one field at a time, all rows at once: the
table is a ``(rows, record_bytes)`` array of bytes and a field is a column slice of it.
No byte offset is written here; every one comes from a label.

Numbers are parsed by vector arithmetic on the digit bytes (exact: an integer mantissa over
a power of ten, as ``float()`` rounds it); a field that is not a number, a record that does
not end in its delimiter, or a file shorter or longer than the label's records is a
one-line :class:`~gisslip.errors.SchemaError` naming the file, the field and the row.

Examples
--------
>>> import tempfile, pathlib
>>> d = pathlib.Path(tempfile.mkdtemp())
>>> _ = (d / "t.tab").write_bytes(b" 12, -3.50\\r\\n  7,-999.0\\r\\n")
>>> _ = (d / "t.lbl").write_text('''PDS_VERSION_ID = PDS3
... RECORD_TYPE = FIXED_LENGTH
... RECORD_BYTES = 12
... FILE_RECORDS = 2
... ^TABLE = "t.tab"
... OBJECT = TABLE
...   ROWS = 2
...   ROW_BYTES = 12
...   COLUMNS = 2
...   OBJECT = COLUMN
...     NAME = N
...     DATA_TYPE = ASCII_INTEGER
...     START_BYTE = 1
...     BYTES = 3
...   END_OBJECT = COLUMN
...   OBJECT = COLUMN
...     NAME = T
...     DATA_TYPE = ASCII_REAL
...     START_BYTE = 5
...     BYTES = 6
...     UNIT = KELVIN
...     MISSING_CONSTANT = -999.00
...   END_OBJECT = COLUMN
... END_OBJECT = TABLE
... END''')
>>> table = read_table(d / "t.lbl")
>>> table.data["T"].tolist(), table.units["T"]
([-3.5, nan], 'KELVIN')
"""

from __future__ import annotations

import dataclasses
import gzip
import os
import re
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numba
import numpy as np

from gisslip.errors import InputError, SchemaError

__all__ = ["FieldDef", "TableDef", "ProductLabel", "Table", "read_label", "read_table", "read_table_bytes",
           "read_file_bytes", "read_raw", "parse_numbers", "parse_fields", "format_numbers", "write_table_bytes",
           "field_bytes", "LABEL_MAX_BYTES"]

#: Largest label (PDS3, PDS4 or format file) read, bytes: labels are kilobytes.
LABEL_MAX_BYTES = 4 << 20
_PDS4_NS = "{http://pds.nasa.gov/pds4/pds/v1}"
#: PDS4 Special_Constants that mean "no value" (saturation and the valid range are values).
_MISSING_TAGS = ("missing_constant", "unknown_constant", "invalid_constant", "not_applicable_constant",
                 "error_constant", "high_instrument_saturation", "low_instrument_saturation")
_NUMERIC = {"ASCII_Real": "real", "ASCII_Integer": "integer", "ASCII_NonNegative_Integer": "integer",
            "ASCII_REAL": "real", "ASCII_INTEGER": "integer", "REAL": "real", "INTEGER": "integer"}
_DELIMITERS = {"Carriage-Return Line-Feed": b"\r\n", "Line-Feed": b"\n", "carriage-return line-feed": b"\r\n"}


@dataclasses.dataclass(frozen=True)
class FieldDef:
    """One field of a fixed-width record, as its label defines it.

    ``location`` is the label's 1-based first byte within the record.
    """

    name: str
    location: int
    length: int
    data_type: str
    unit: str | None = None
    description: str = ""
    missing: tuple[str, ...] = ()

    @property
    def kind(self) -> str:
        """``"real"``, ``"integer"`` or ``"string"``."""
        return _NUMERIC.get(self.data_type, "string")


@dataclasses.dataclass(frozen=True)
class TableDef:
    """One table of a product: where it starts in its file and its record layout."""

    name: str
    offset: int
    records: int
    record_length: int
    fields: tuple[FieldDef, ...]
    delimiter: bytes = b"\r\n"

    def field(self, name: str) -> FieldDef:
        for f in self.fields:
            if f.name == name:
                return f
        raise SchemaError(f"no such field in table {self.name!r} (has {[f.name for f in self.fields]})", field=name)


@dataclasses.dataclass(frozen=True)
class ProductLabel:
    """A product's label: its tables, the file they are in, and the label's identification."""

    path: Path
    table_file: Path
    tables: tuple[TableDef, ...]
    attrs: Mapping[str, str]

    def table(self, which: int | str = 0) -> TableDef:
        if isinstance(which, int):
            return self.tables[which]
        for t in self.tables:
            if t.name == which:
                return t
        raise SchemaError(f"no table {which!r} (has {[t.name for t in self.tables]})", source=self.path)


@dataclasses.dataclass
class Table:
    """A table read: each field's values (float64 for numbers, NaN where missing; ``str``
    arrays for text, blanks stripped), unit and description, and its source.

    ``records`` is the table as a ``(rows, record_length)`` byte array (for fields whose
    text has an inner layout, such as flags or times: see :func:`field_bytes`).
    """

    columns: dict[str, np.ndarray | None]
    units: dict[str, str | None]
    descriptions: dict[str, str]
    source: str
    definition: TableDef
    records: np.ndarray

    def __len__(self) -> int:
        return self.definition.records

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            value = self.columns[name]
        except KeyError:
            raise SchemaError(f"no such field (has {list(self.columns)})", source=self.source, field=name) from None
        if value is None:  # text decoded on first use
            value = self.columns[name] = _text(self.records, self.definition.field(name), self.source, 0)
        return value

    def raw(self, name: str) -> np.ndarray:
        """The ``(rows, length)`` bytes of field ``name``."""
        return field_bytes(self.records, self.definition.field(name))

    @property
    def data(self) -> Any:
        """The columns as a pandas DataFrame (built on each call)."""
        import pandas as pd

        return pd.DataFrame({name: self[name] for name in self.columns})


# --------------------------------------------------------------------------- labels
def _read_label_text(path: Path) -> str:
    try:
        size = path.stat().st_size
    except OSError as exc:
        raise InputError(f"cannot read the label ({exc.strerror or exc})", source=path) from None
    if size > LABEL_MAX_BYTES:
        raise InputError(f"expected a label of at most {LABEL_MAX_BYTES} bytes, found {size}", source=path)
    try:
        return path.read_bytes().decode("utf-8")
    except UnicodeDecodeError:
        raise SchemaError("expected a text label (UTF-8 or ASCII), found other bytes", source=path) from None
    except OSError as exc:
        raise InputError(f"cannot read the label ({exc.strerror or exc})", source=path) from None


def _beside(path: Path, name: str) -> Path | None:
    """``name`` in ``path``'s folder, matched without regard to case (PDS volumes mix it); or None."""
    exact = path.parent / name
    if exact.exists():
        return exact
    try:
        for p in path.parent.iterdir():
            if p.name.lower() in (name.lower(), name.lower() + ".gz"):
                return p
    except OSError:
        return None
    return None


def _positive_int(text: Any, source: object, field: str) -> int:
    try:
        value = int(str(text).strip().split()[0])
    except (ValueError, IndexError):
        raise SchemaError(f"expected a whole number, found {text!r}", source=source, field=field) from None
    if value < 0 or value > 1 << 40:
        raise SchemaError(f"expected a whole number from 0 to 2^40, found {value}", source=source, field=field)
    return value


def _pds4_text(el: Any, tag: str) -> str | None:
    child = el.find(_PDS4_NS + tag)
    return None if child is None or child.text is None else " ".join(child.text.split())


def _pds4_field(el: Any, source: Path) -> FieldDef:
    name = _pds4_text(el, "name") or ""
    if not name:
        raise SchemaError("a Field_Character has no name", source=source, field="Field_Character")
    consts = el.find(_PDS4_NS + "Special_Constants")
    missing = tuple(c.text.strip() for c in (consts if consts is not None else [])
                    if c.tag.removeprefix(_PDS4_NS) in _MISSING_TAGS and c.text and c.text.strip())
    return FieldDef(name=name, location=_positive_int(_pds4_text(el, "field_location"), source, name),
                    length=_positive_int(_pds4_text(el, "field_length"), source, name),
                    data_type=_pds4_text(el, "data_type") or "ASCII_String", unit=_pds4_text(el, "unit"),
                    description=_pds4_text(el, "description") or "", missing=missing)


def _read_pds4(path: Path) -> ProductLabel:
    import xml.etree.ElementTree as ET

    try:
        root = ET.fromstring(_read_label_text(path))
    except ET.ParseError as exc:
        raise SchemaError(f"expected a PDS4 XML label, cannot parse it ({exc})", source=path) from None
    attrs: dict[str, str] = {}
    ident = root.find(f"{_PDS4_NS}Identification_Area/{_PDS4_NS}logical_identifier")
    if ident is not None and ident.text:
        attrs["PRODUCT_ID"] = ident.text.strip().rsplit(":", 1)[-1].upper()
    host = root.find(f"{_PDS4_NS}Observation_Area/{_PDS4_NS}Observing_System/{_PDS4_NS}name")
    if host is not None and host.text:
        attrs["INSTRUMENT_HOST_ID"] = host.text.strip()
    areas = root.findall(f"{_PDS4_NS}File_Area_Observational")
    for area in areas:
        tables = area.findall(f"{_PDS4_NS}Table_Character")
        if not tables:
            continue
        file_name = area.find(f"{_PDS4_NS}File/{_PDS4_NS}file_name")
        if file_name is None or not file_name.text:
            raise SchemaError("a File_Area_Observational has no file_name", source=path, field="file_name")
        defs = []
        for i, t in enumerate(tables):
            rec = t.find(_PDS4_NS + "Record_Character")
            if rec is None:
                raise SchemaError("a Table_Character has no Record_Character", source=path, field="Record_Character")
            fields = tuple(_pds4_field(f, path) for f in rec.findall(_PDS4_NS + "Field_Character"))
            n_declared = _pds4_text(rec, "fields")
            if n_declared is not None and _positive_int(n_declared, path, "fields") != len(fields):
                raise SchemaError(f"the label declares {n_declared} fields but defines {len(fields)}",
                                  source=path, field="fields")
            delim = _pds4_text(t, "record_delimiter") or "Carriage-Return Line-Feed"
            defs.append(TableDef(name=_pds4_text(t, "local_identifier") or f"table{i}",
                                 offset=_positive_int(_pds4_text(t, "offset"), path, "offset"),
                                 records=_positive_int(_pds4_text(t, "records"), path, "records"),
                                 record_length=_positive_int(_pds4_text(rec, "record_length"), path, "record_length"),
                                 fields=fields, delimiter=_DELIMITERS.get(delim, b"\r\n")))
        return ProductLabel(path=path, table_file=path.parent / file_name.text.strip(), tables=tuple(defs),
                            attrs=attrs)
    raise SchemaError("expected a File_Area_Observational with a Table_Character", source=path,
                      field="Table_Character")


_ODL_TOKEN = re.compile(r'/\*.*?\*/|"[^"]*"|\'[^\']*\'|[{}(),=]|<[^>]*>|[^\s{}(),=<"\']+', re.S)


def _odl_statements(text: str, source: Path) -> list[tuple[str, Any]]:
    """``(key, value)`` pairs of a PDS3 label in order (values: str, or a list for sets/sequences)."""
    tokens = [t for t in _ODL_TOKEN.findall(text) if not t.startswith("/*")]
    out: list[tuple[str, Any]] = []
    i = 0
    while i < len(tokens):
        key = tokens[i]
        if key.upper() == "END" and (i + 1 >= len(tokens) or tokens[i + 1] != "="):
            break
        if i + 2 > len(tokens) or tokens[i + 1] != "=":
            raise SchemaError(f"expected 'KEY = value' in the PDS3 label, found {key!r}", source=source, field=key)
        i += 2
        if i < len(tokens) and tokens[i] in "({":
            close = ")" if tokens[i] == "(" else "}"
            values: list[str] = []
            i += 1
            while i < len(tokens) and tokens[i] != close:
                if tokens[i].startswith("<") and values:  # a unit: ("FILE.TAB", 153 <BYTES>)
                    values[-1] += " " + tokens[i]
                elif tokens[i] != ",":
                    values.append(tokens[i].strip("\"'"))
                i += 1
            i += 1
            out.append((key.upper(), values))
            continue
        if i >= len(tokens):
            raise SchemaError("a key with no value at the end of the label", source=source, field=key)
        value = tokens[i].strip("\"'")
        i += 1
        while i < len(tokens) and tokens[i].startswith("<"):  # units: 153 <BYTES>
            value += " " + tokens[i]
            i += 1
        out.append((key.upper(), " ".join(value.split())))
    return out


def _odl_objects(stmts: list[tuple[str, Any]], source: Path) -> dict[str, Any]:
    """Nest OBJECT / END_OBJECT blocks: ``{"KEY": value, "OBJECTS": [(name, {...}), ...]}``."""
    stack: list[dict[str, Any]] = [{"OBJECTS": []}]
    names: list[str] = []
    for key, value in stmts:
        if key == "OBJECT":
            block: dict[str, Any] = {"OBJECTS": []}
            stack[-1]["OBJECTS"].append((str(value), block))
            stack.append(block)
            names.append(str(value))
        elif key == "END_OBJECT":
            if len(stack) == 1:
                raise SchemaError(f"END_OBJECT {value} without its OBJECT", source=source, field="END_OBJECT")
            stack.pop()
            names.pop()
        else:
            stack[-1].setdefault(key, value)
    if len(stack) != 1:
        raise SchemaError(f"OBJECT {names[-1]} is not closed by END_OBJECT", source=source, field=names[-1])
    return stack[0]


def _pds3_columns(block: dict[str, Any], source: Path) -> tuple[FieldDef, ...]:
    fields = []
    for kind, col in block["OBJECTS"]:
        if kind != "COLUMN":
            continue
        name = str(col.get("NAME", "")).strip()
        if not name:
            raise SchemaError("a COLUMN has no NAME", source=source, field="NAME")
        missing = tuple(str(col[k]) for k in ("MISSING_CONSTANT", "UNKNOWN_CONSTANT", "INVALID_CONSTANT",
                                              "NOT_APPLICABLE_CONSTANT") if k in col)
        fields.append(FieldDef(name=name, location=_positive_int(col.get("START_BYTE"), source, name),
                               length=_positive_int(col.get("BYTES"), source, name),
                               data_type=str(col.get("DATA_TYPE", "CHARACTER")),
                               unit=None if col.get("UNIT") in (None, "N/A", "NONE") else str(col["UNIT"]),
                               description=" ".join(str(col.get("DESCRIPTION", "")).split()), missing=missing))
    return tuple(fields)


def _pointer(value: Any, label: Path, record_bytes: int) -> tuple[str | None, int]:
    """A PDS3 data pointer as (file name or None for this file, byte offset)."""
    parts = value if isinstance(value, list) else [value]
    name, offset = None, 0
    for p in parts:
        text = str(p)
        if re.fullmatch(r"\d+\s*<BYTES>", text, re.I):
            offset = int(text.split()[0]) - 1
        elif re.fullmatch(r"\d+(\s*<RECORDS>)?", text, re.I):
            offset = (int(text.split()[0]) - 1) * record_bytes
        else:
            name = text
    return name, max(offset, 0)


def _read_pds3(path: Path) -> ProductLabel:
    text = _read_label_text(path)
    top = _odl_objects(_odl_statements(text, path), path)
    record_bytes = _positive_int(top.get("RECORD_BYTES", 0), path, "RECORD_BYTES")
    defs, file_name = [], None
    for name, block in top["OBJECTS"]:
        if not name.endswith("TABLE"):
            continue
        pointer = top.get("^" + name)
        if pointer is None:
            raise SchemaError(f"no pointer ^{name} to the table's data", source=path, field="^" + name)
        table_file, offset = _pointer(pointer, path, record_bytes)
        file_name = table_file or file_name or path.name
        row_bytes = _positive_int(block.get("ROW_BYTES"), path, f"{name}.ROW_BYTES")
        suffix = _positive_int(block.get("ROW_SUFFIX_BYTES", 0), path, f"{name}.ROW_SUFFIX_BYTES")
        fields = _pds3_columns(block, path)
        if "^STRUCTURE" in block:
            fields = fields + _pds3_structure(path, str(block["^STRUCTURE"]), name)
        elif not fields:
            raise SchemaError("the table has neither COLUMN objects nor a ^STRUCTURE", source=path, field=name)
        n_columns = block.get("COLUMNS")
        if fields and n_columns is not None and _positive_int(n_columns, path, "COLUMNS") != len(fields):
            raise SchemaError(f"the label declares {n_columns} columns but its structure defines {len(fields)}",
                              source=path, field=f"{name}.COLUMNS")
        defs.append(TableDef(name=name, offset=offset, records=_positive_int(block.get("ROWS"), path, f"{name}.ROWS"),
                             record_length=row_bytes + suffix, fields=fields))
    if not defs:
        raise SchemaError("expected an OBJECT = ...TABLE in the PDS3 label", source=path, field="OBJECT")
    attrs = {k: str(v) for k, v in top.items() if k != "OBJECTS" and not isinstance(v, list)}
    return ProductLabel(path=path, table_file=path.parent / str(file_name), tables=tuple(defs), attrs=attrs)


class _NeedsPDS4(Exception):
    """A PDS3 ^STRUCTURE file that is not beside its label."""


def _pds3_structure(label: Path, name: str, table: str) -> tuple[FieldDef, ...]:
    fmt = _beside(label, name)
    if fmt is None:
        raise _NeedsPDS4(name)
    text = _read_label_text(fmt)
    block = _odl_objects(_odl_statements(text + "\nEND", fmt), fmt)
    fields = _pds3_columns(block, fmt)
    if not fields:
        raise SchemaError("expected COLUMN objects in the format file", source=fmt, field=table)
    return fields


def _pds3_with_pds4_fields(path: Path, structure: str) -> ProductLabel:
    """A PDS3 label whose format file is absent: its tables' columns from the PDS4 label beside it,
    each table's rows and record bytes checked against both labels."""
    xml = next((p for p in (path.with_suffix(".xml"), path.with_suffix(".XML")) if p.exists()), None)
    if xml is None:
        raise SchemaError(f"the column definitions are in the format file {structure}, which is not beside the "
                          "label, and no PDS4 .xml label is there either; put either one beside it",
                          source=path, field="^STRUCTURE")
    pds4 = _read_pds4(xml)
    text = _read_label_text(path)
    top = _odl_objects(_odl_statements(text, path), path)
    tables = [(n, b) for n, b in top["OBJECTS"] if n.endswith("TABLE")]
    if len(tables) != len(pds4.tables):
        raise SchemaError(f"the PDS3 label has {len(tables)} tables, its PDS4 label {xml.name} {len(pds4.tables)}",
                          source=path, field="OBJECT")
    record_bytes = _positive_int(top.get("RECORD_BYTES", 0), path, "RECORD_BYTES")
    defs = []
    for (name, block), t4 in zip(tables, pds4.tables, strict=True):
        _, offset = _pointer(top.get("^" + name, "1"), path, record_bytes)
        rows = _positive_int(block.get("ROWS"), path, f"{name}.ROWS")
        length = (_positive_int(block.get("ROW_BYTES"), path, f"{name}.ROW_BYTES")
                  + _positive_int(block.get("ROW_SUFFIX_BYTES", 0), path, f"{name}.ROW_SUFFIX_BYTES"))
        for what, a, b in (("ROWS", rows, t4.records), ("ROW_BYTES", length, t4.record_length),
                           ("offset", offset, t4.offset)):
            if a != b:
                raise SchemaError(f"the PDS3 label says {a}, its PDS4 label {xml.name} says {b}", source=path,
                                  field=f"{name}.{what}")
        defs.append(dataclasses.replace(t4, name=name))
    attrs = {k: str(v) for k, v in top.items() if k != "OBJECTS" and not isinstance(v, list)}
    return ProductLabel(path=path, table_file=pds4.table_file, tables=tuple(defs), attrs={**pds4.attrs, **attrs})


def read_label(path: str | os.PathLike[str]) -> ProductLabel:
    """Read a product's label: a PDS4 ``.xml`` or a PDS3 ``.LBL`` (columns inline or in its
    ``^STRUCTURE`` file; if that file is absent, the PDS4 label beside it gives the columns).

    Raises
    ------
    gisslip.errors.SchemaError
        A label that cannot be parsed or defines no character table, or a PDS3 label whose
        format file and PDS4 twin are both absent.
    """
    path = Path(path)
    head = _read_label_text(path)[:512].lstrip()
    if head.startswith("<?xml") or head.startswith("<"):
        return _read_pds4(path)
    if "PDS_VERSION_ID" not in head and "ODL_VERSION_ID" not in head:
        raise SchemaError("expected a PDS3 label (PDS_VERSION_ID = PDS3) or a PDS4 XML label", source=path,
                          field="PDS_VERSION_ID")
    try:
        return _read_pds3(path)
    except _NeedsPDS4 as missing:
        return _pds3_with_pds4_fields(path, str(missing))


# --------------------------------------------------------------------------- conversion
def field_bytes(records: np.ndarray, f: FieldDef) -> np.ndarray:
    """The ``(rows, length)`` byte columns of field ``f`` in a ``(rows, record_length)`` array."""
    return records[:, f.location - 1:f.location - 1 + f.length]


_POW10 = 10.0 ** np.arange(23)
# Byte classes of a decimal number: 0 digit, 1 blank, 2 point, 3 minus, 4 plus, 5 anything else.
_CLASS = np.full(256, 5, np.uint8)
_CLASS[48:58], _CLASS[32], _CLASS[46], _CLASS[45], _CLASS[43] = 0, 1, 2, 3, 4
_IS_DIGIT = (_CLASS == 0).astype(np.uint8)
_DIGIT = np.where(_CLASS == 0, np.arange(256) - 48, 0).astype(np.int64)
_MUL = np.where(_CLASS == 0, 10, 1).astype(np.int64)
# States: 0 leading blanks, 1 after the sign, 2 integer digits, 3 after the point, 4 trailing
# blanks, 5 not a number. _NEXT[state, class] is the next state.
_NEXT = np.array([[2, 0, 3, 1, 1, 5], [2, 5, 3, 5, 5, 5], [2, 4, 3, 5, 5, 5], [3, 4, 5, 5, 5, 5],
                  [5, 4, 5, 5, 5, 5], [5, 5, 5, 5, 5, 5]], np.uint8).ravel()


def parse_numbers(cols: np.ndarray, *, integer: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Parse fixed-width decimal numbers, all rows at once.

    Parameters
    ----------
    cols : ndarray of uint8, shape (rows, width)
        The field's bytes: optional blanks, an optional sign, digits with at most one
        decimal point (none when ``integer``), optional blanks.

    Returns
    -------
    values : ndarray of float64
    ok : ndarray of bool
        False where the bytes are not such a number (values there are NaN).

    Notes
    -----
    One pass over the field's byte positions (a handful), every row at once, through a
    small state machine (``_NEXT``); the mantissa is an integer, divided once by a power
    of ten, so the value is the one ``float()`` gives. The field is copied to a contiguous
    ``(rows, width)`` block first, so each byte position is read with a stride of ``width``.

    Examples
    --------
    >>> v, ok = parse_numbers(np.frombuffer(b" -3.50 12.5  1.2.3", np.uint8).reshape(3, 6))
    >>> v.tolist(), ok.tolist()
    ([-3.5, 12.5, nan], [True, True, False])
    """
    c = np.ascontiguousarray(cols, np.uint8)
    rows = c.shape[0]
    state = np.zeros(rows, np.uint8)
    negative = np.zeros(rows, bool)
    mantissa = np.zeros(rows, np.int64)
    n_digits = np.zeros(rows, np.uint8)
    frac = np.zeros(rows, np.uint8)
    for j in range(c.shape[1]):
        b = c[:, j]
        cls = _CLASS[b]
        state = _NEXT[state * 6 + cls]
        mantissa *= _MUL[b]
        mantissa += _DIGIT[b]
        is_digit = _IS_DIGIT[b]
        n_digits += is_digit
        frac += is_digit & (state == 3)
        negative |= cls == 3
    ok = (state >= 2) & (state <= 4) & (n_digits > 0) & (n_digits <= 18)
    if integer:
        ok &= (frac == 0) & ~(c == 46).any(axis=1)
    values = mantissa.astype(np.float64)
    values /= _POW10[np.minimum(frac, 22)]
    np.negative(values, out=values, where=negative)
    values[~ok] = np.nan
    return values, ok


@numba.njit(cache=True, nogil=True)
def _parse_fields(records, starts, widths, integer, values, ok):  # pragma: no cover - compiled
    """:func:`parse_numbers` of several fields of every record, compiled: the same state
    machine and the same exact integer-mantissa arithmetic. The records are read in file
    order (row by row, the fields of a row together), so memory is read once, in sequence."""
    pow10 = 10.0 ** np.arange(23)
    for i in range(records.shape[0]):
        for k in range(starts.size):
            state, negative, mantissa, n_digits, frac, dots = 0, False, 0, 0, 0, 0
            for j in range(starts[k], starts[k] + widths[k]):
                b = records[i, j]
                if 48 <= b <= 57:
                    cls = 0
                elif b == 32:
                    cls = 1
                elif b == 46:
                    cls = 2
                    dots += 1
                elif b == 45:
                    cls = 3
                    negative = True
                elif b == 43:
                    cls = 4
                else:
                    cls = 5
                state = _NEXT[state * 6 + cls]
                if cls == 0:
                    if n_digits < 18:
                        mantissa = mantissa * 10 + (b - 48)
                    n_digits += 1
                    if state == 3:
                        frac += 1
            good = 2 <= state <= 4 and 0 < n_digits <= 18 and not (integer[k] and dots)
            ok[k, i] = good
            if good:
                v = mantissa / pow10[min(frac, 22)]
                values[k, i] = -v if negative else v
            else:
                values[k, i] = np.nan


def parse_fields(records: np.ndarray, fields: Iterable[FieldDef]) -> tuple[np.ndarray, np.ndarray]:
    """:func:`parse_numbers` of numeric ``fields`` of a ``(rows, record_length)`` byte array,
    compiled: ``values`` and ``ok`` of shape ``(len(fields), rows)``."""
    fs = list(fields)
    values = np.empty((len(fs), records.shape[0]), np.float64)
    ok = np.empty((len(fs), records.shape[0]), np.bool_)
    if fs:
        _parse_fields(np.ascontiguousarray(records), np.array([f.location - 1 for f in fs], np.int64),
                      np.array([f.length for f in fs], np.int64), np.array([f.kind == "integer" for f in fs]),
                      values, ok)
    return values, ok


def format_numbers(values: Any, width: int, decimals: int = 0, *, zero_pad: bool = False) -> np.ndarray:
    """Fixed-width, right-aligned decimal text of ``values``, all rows at once (the inverse of
    :func:`parse_numbers`): a ``(rows, width)`` uint8 array.

    Raises
    ------
    ValueError
        A value that is not finite or does not fit in ``width``.

    Examples
    --------
    >>> format_numbers([-3.5, 279.64, 0.0], 7, 2).view("S7").ravel().tolist()
    [b'  -3.50', b' 279.64', b'   0.00']
    """
    v = np.asarray(values, np.float64).ravel()
    if not np.isfinite(v).all():
        raise ValueError("cannot write a value that is not finite")
    scaled = np.rint(np.abs(v) * 10.0 ** decimals).astype(np.int64)
    point = width - 1 - decimals if decimals else width  # columns of the integer part
    int_part = scaled // 10 ** decimals
    n_int = 1 + (int_part[:, None] >= 10 ** np.arange(1, 19)).sum(axis=1)
    negative = (v < 0) & (scaled > 0)
    if ((n_int + negative) > point).any():
        raise ValueError(f"a value does not fit in {width} characters with {decimals} decimals")
    out = np.full((len(v), width), 32, np.uint8)
    rest = scaled.copy()
    for j in range(width - 1, -1, -1):
        if decimals and j == point:
            out[:, j] = 46
            continue
        digit = (rest % 10).astype(np.uint8) + 48
        k = point - j  # 1 for the units column, 2 for tens, ...
        show = zero_pad | (j > point) | (k <= n_int)
        out[:, j] = np.where(show, digit, 32)
        rest //= 10
    sign_at = np.clip(point - n_int - 1, 0, width - 1)
    out[np.flatnonzero(negative), sign_at[negative]] = 45
    return out


def write_table_bytes(columns: Mapping[str, Any], t: TableDef, template: bytes, *,
                      decimals: Mapping[str, int] | None = None, rows: int | None = None) -> np.ndarray:
    """A table's records, ``(rows, record_length)`` bytes: ``template`` (one record, with its
    separators and delimiter) repeated, each field of ``columns`` written in its place.

    Numbers are right-aligned with ``decimals[name]`` decimals (default 2 for reals, 0 for
    integers; NaN is written as the field's first missing constant); text is right-aligned.
    """
    n = t.records if rows is None else rows
    rec = np.frombuffer(template, np.uint8)
    if rec.size != t.record_length:
        raise ValueError(f"the template record has {rec.size} bytes, the table {t.record_length}")
    out = np.tile(rec, (n, 1))
    for name, values in columns.items():
        f = t.field(name)
        cols = field_bytes(out, f)
        if f.kind == "string":
            text = np.asarray(values).astype(f"S{f.length}")
            cols[:] = np.char.rjust(text, f.length).view(np.uint8).reshape(n, f.length)
            continue
        v = np.asarray(values, np.float64)
        if f.missing:
            v = np.where(np.isfinite(v), v, float(f.missing[0]))
        d = (decimals or {}).get(name, 2 if f.kind == "real" else 0)
        cols[:] = format_numbers(np.broadcast_to(v, (n,)), f.length, d)
    return out


def _missing_mask(values: np.ndarray, cols: np.ndarray, f: FieldDef, extra: Iterable[str]) -> np.ndarray:
    miss = np.zeros(len(values), dtype=bool)
    for const in (*f.missing, *extra):
        try:
            miss |= values == float(const)
        except ValueError:  # a text constant: compare the stripped bytes
            miss |= np.char.strip(np.ascontiguousarray(cols).view(f"S{f.length}").ravel()) == const.encode()
    return miss


def _text(records: np.ndarray, f: FieldDef, source: str, first_row: int) -> np.ndarray:
    cols = field_bytes(records, f)
    raw = np.ascontiguousarray(cols).view(f"S{f.length}").ravel()
    if (cols > 126).any():
        bad = int(np.flatnonzero((cols > 126).any(axis=1))[0])
        raise SchemaError(f"expected ASCII text, found byte values above 126 in row {first_row + bad + 1}",
                          source=source, field=f.name)
    return np.strings.strip(raw.astype(f"U{f.length}"))


def _numbers(records: np.ndarray, fs: list[FieldDef], source: str, first_row: int,
             missing: Iterable[str]) -> dict[str, np.ndarray]:
    values, ok = parse_fields(records, fs)
    out = {}
    for k, f in enumerate(fs):
        if not ok[k].all():
            bad = int(np.flatnonzero(~ok[k])[0])
            found = bytes(field_bytes(records, f)[bad]).decode("ascii", "replace")
            raise SchemaError(f"expected an {f.data_type} of {f.length} bytes, found {found!r} in row "
                              f"{first_row + bad + 1} (of {len(records)} read)", source=source, field=f.name)
        v = values[k]
        v[_missing_mask(v, field_bytes(records, f), f, missing)] = np.nan
        out[f.name] = v
    return out


def _check_layout(t: TableDef, source: str) -> None:
    for f in t.fields:
        if f.location < 1 or f.length < 1 or f.location - 1 + f.length > t.record_length:
            raise SchemaError(f"field bytes {f.location}-{f.location + f.length - 1} lie outside the "
                              f"{t.record_length}-byte record", source=source, field=f.name)


def read_table_bytes(data: bytes | memoryview | np.ndarray, t: TableDef, *, source: str = "table",
                     missing: Iterable[str] = (), fields: Iterable[str] | None = None,
                     first_row: int = 0, eager_text: bool = True) -> Table:
    """Convert a table's bytes (exactly ``records x record_length``) by its definition ``t``.

    Parameters
    ----------
    missing : iterable of str
        More constants meaning "no value" besides the label's own (e.g. ``"-999.00"``).
    fields : iterable of str, optional
        Only these fields (default all).
    first_row : int
        Row number of the first record, for messages.
    eager_text : bool
        Decode the text fields now (default); if False, on first use (``table[name]``).
    """
    _check_layout(t, source)
    buf = np.frombuffer(data, np.uint8) if not isinstance(data, np.ndarray) else data.reshape(-1)
    expected = t.records * t.record_length
    if buf.size != expected:
        what = "shorter" if buf.size < expected else "longer"
        raise SchemaError(f"the table is {what} than its label says: expected {t.records} records of "
                          f"{t.record_length} bytes ({expected} bytes), found {buf.size} bytes", source=source,
                          field=t.name)
    records = buf.reshape(t.records, t.record_length)
    if t.delimiter and t.records:
        tail = records[:, t.record_length - len(t.delimiter):]
        wrong = ~(tail == np.frombuffer(t.delimiter, np.uint8)).all(axis=1)
        if wrong.any():
            row = int(np.flatnonzero(wrong)[0])
            raise SchemaError(f"record {first_row + row + 1} does not end in its delimiter "
                              f"{t.delimiter!r} after {t.record_length} bytes: the label's record length "
                              "does not match the table", source=source, field=t.name)
    wanted = None if fields is None else set(fields)
    chosen = [f for f in t.fields if wanted is None or f.name in wanted]
    extra = tuple(missing)
    numbers = _numbers(records, [f for f in chosen if f.kind != "string"], source, first_row, extra)
    texts = {f.name: _text(records, f, source, first_row) for f in chosen if f.kind == "string" and eager_text}
    columns = {f.name: numbers[f.name] if f.name in numbers else texts.get(f.name) for f in chosen}
    return Table(columns=columns, units={f.name: f.unit for f in chosen},
                 descriptions={f.name: f.description for f in chosen}, source=source, definition=t,
                 records=records)


def _table_path(label: ProductLabel) -> Path:
    found = _beside(label.path, label.table_file.name)
    if found is None:
        raise InputError(f"the table file {label.table_file.name} named by the label is not beside it",
                         source=label.path, field="file_name")
    return found


def read_file_bytes(label: ProductLabel) -> tuple[bytes, str]:
    """The whole table file of ``label`` (a ``.gz`` one decompressed) and its name; it must
    hold every table of the label and nothing more."""
    path = _table_path(label)
    try:
        blob = gzip.decompress(path.read_bytes()) if path.suffix.lower() == ".gz" else path.read_bytes()
    except (OSError, EOFError, gzip.BadGzipFile) as exc:
        raise InputError(f"cannot read the table ({exc})", source=path) from None
    end = max(x.offset + x.records * x.record_length for x in label.tables)
    if len(blob) != end:
        what = "shorter" if len(blob) < end else "longer"
        raise SchemaError(f"the file is {what} than its label says: expected {end} bytes, found {len(blob)}",
                          source=path, field=label.tables[-1].name)
    return blob, str(path)


def read_raw(label: ProductLabel, t: TableDef, blob: bytes | None = None) -> tuple[bytes, str]:
    """The bytes of table ``t`` of ``label`` and the table file's name (``blob``: the file's
    bytes if already read by :func:`read_file_bytes`)."""
    if blob is None:
        blob, source = read_file_bytes(label)
    else:
        source = str(_table_path(label))
    return blob[t.offset:t.offset + t.records * t.record_length], source


def read_table(label: str | os.PathLike[str] | ProductLabel, table: int | str = 0, *, missing: Iterable[str] = (),
               fields: Iterable[str] | None = None) -> Table:
    """Read one table of a product by its label (see :func:`read_label`, :func:`read_table_bytes`)."""
    lab = label if isinstance(label, ProductLabel) else read_label(label)
    t = lab.table(table)
    data, source = read_raw(lab, t)
    return read_table_bytes(data, t, source=source, missing=missing, fields=fields)
