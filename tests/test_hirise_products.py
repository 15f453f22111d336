"""HiRISE products as published, read through GDAL: DTMs with attached and detached PDS3 labels
(equirectangular on the local-radius sphere, polar stereographic), orthoimages as JPEG 2000 files
with their detached labels (8-bit scaled to I/F, CORE_NULL nodata, 1 and 3 bands), the PDS3
projection-offset convention (docs/hirise.md), ``gisslip init`` on them, and bad labels.

The labels are the real ones (``tests/data/pds/``, see SOURCE.md there); the bodies are made
here from the labels: the DTM at its real size (8,252 x 3,504 float32), the orthoimages as
JPEG 2000 files of the top-left part of the product, with LINES/LINE_SAMPLES edited in a copy
of the label (a 1.9-gigapixel JPEG 2000 file takes minutes to encode).
"""

from __future__ import annotations

import gzip
import re
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import rasterio
from conftest import REPO

from gisslip import open_layer
from gisslip.errors import CRSError, InputError, SchemaError
from gisslip.pds3 import PROJECTION_OFFSET_SHIFT, label_geotransform, pds3_label
from gisslip.scene import Scene

DATA = REPO / "tests" / "data" / "pds"
DTEED = "DTEED_029716_1980_029426_1980_A02"
RED = "ESP_022680_1985_RED_A_01_ORTHO"
IRB = "ESP_022746_1985_IRB_C_01_ORTHO"
MISSING = np.frombuffer(bytes.fromhex("FF7FFFFB"), ">u4").view(">f4").astype("<f4")[0]  # 16#FF7FFFFB#
DTM_LINES, DTM_SAMPLES = 8252, 3504


@pytest.fixture(autouse=True)
def _own_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("GISSLIP_CACHE", str(tmp_path / "cache"))  # a fresh view of each label


def set_keyword(text: str, key: str, value: str) -> str:
    """The label with one keyword's value replaced (the keyword's first line; values here are one line)."""
    new, n = re.subn(rf"(?m)^(\s*{re.escape(key)}\s*=\s*)[^\r\n]*", lambda m: m.group(1) + value, text, count=1)
    assert n == 1, key
    return new


def drop_keyword(text: str, key: str) -> str:
    new, n = re.subn(rf"(?m)^\s*{re.escape(key)}\s*=[^\r\n]*\r?\n", "", text, count=1)
    assert n == 1, key
    return new


def dteed_label() -> bytes:
    label = gzip.decompress((DATA / "hirise" / f"{DTEED}.LBL.gz").read_bytes())
    assert len(label) == 14016
    return label


def elevations(rows: slice, cols: int) -> np.ndarray:
    """The DTM body's elevations (m) for some lines: a smooth surface in the label's valid range,
    MISSING_CONSTANT in a margin (the first 40 samples and the last 25 lines)."""
    r = np.arange(rows.start, rows.stop)[:, None].astype(np.float64)
    c = np.arange(cols)[None, :].astype(np.float64)
    z = 916.06 + 0.01 * r + 0.005 * c + 3.0 * np.sin(r / 97.0) * np.cos(c / 53.0)
    z = z.astype("<f4")
    z[:, :40] = MISSING
    z[r[:, 0] >= DTM_LINES - 25] = MISSING
    return z


def write_body(fh, lines: int, samples: int) -> None:
    for start in range(0, lines, 1024):  # a block of lines at a time, each block vectorised
        fh.write(elevations(slice(start, min(start + 1024, lines)), samples).tobytes())


@pytest.fixture(scope="module")
def dteed_attached(tmp_path_factory) -> Path:
    """The DTM as published: its real 14,016-byte label record, then 8,252 x 3,504 PC_REAL elevations."""
    path = tmp_path_factory.mktemp("dteed") / f"{DTEED}.IMG"
    with open(path, "wb") as fh:
        fh.write(dteed_label())
        write_body(fh, DTM_LINES, DTM_SAMPLES)
    assert path.stat().st_size == 14016 * 8253
    return path


@pytest.fixture(scope="module")
def dteed_detached(dteed_attached) -> Path:
    """A detached label of the same product, built from the real label's keywords: ^IMAGE names the
    image file and its second record (the file's first record is the attached label)."""
    text = dteed_label().decode("ascii").rstrip("\0 ")
    text = set_keyword(text, "^IMAGE", f'("{dteed_attached.name}", 2)')
    path = dteed_attached.with_name(f"{DTEED}_detached.LBL")
    path.write_text(text, newline="")
    return path


def small_dtm_label(tmp_path: Path, name: str, lines: int, samples: int, **keywords: str) -> Path:
    """A detached DTM label from the DTEED keywords, of another size and/or projection, with its body."""
    text = dteed_label().decode("ascii").rstrip("\0 ")
    edits = {"^IMAGE": f'"{name}.IMG"', "FILE_RECORDS": str(lines), "RECORD_BYTES": str(samples * 4),
             "LINES": str(lines), "LINE_SAMPLES": str(samples), "LINE_LAST_PIXEL": str(lines),
             "SAMPLE_LAST_PIXEL": str(samples), **keywords}
    for key, value in edits.items():
        text = set_keyword(text, key, value)
    label = tmp_path / f"{name}.LBL"
    label.write_text(text, newline="")
    with open(tmp_path / f"{name}.IMG", "wb") as fh:
        write_body(fh, lines, samples)
    return label


def dn_image(bands: int, lines: int, samples: int) -> np.ndarray:
    """8-bit DN with CORE_NULL (0) in a corner and every value 1-255 in use."""
    r, c = np.indices((lines, samples))
    dn = np.stack([(1 + (r * 7 + c * 3 + 40 * b) % 255) for b in range(bands)]).astype(np.uint8)
    dn[:, :10, :12] = 0
    return dn


def write_jp2(path: Path, dn: np.ndarray) -> None:
    with warnings.catch_warnings():  # a JPEG 2000 body without its own georeferencing: the label has it
        warnings.simplefilter("ignore", rasterio.errors.NotGeoreferencedWarning)
        _write_jp2(path, dn)


def _write_jp2(path: Path, dn: np.ndarray) -> None:
    with rasterio.open(path, "w", driver="JP2OpenJPEG", width=dn.shape[2], height=dn.shape[1], count=dn.shape[0],
                       dtype="uint8", QUALITY=100, REVERSIBLE="YES") as ds:  # lossless, as HiRISE's are
        ds.write(dn)


def ortho_label(folder: Path, product: str, lines: int | None = None, samples: int | None = None,
                **keywords: str) -> tuple[Path, np.ndarray]:
    """The real ortho label (sizes edited in a copy when given) and its JPEG 2000 file, named as the label says."""
    text = (DATA / "hirise" / f"{product}.LBL").read_text()
    bands = 3 if "IRB" in product else 1
    real_lines = int(re.search(r"(?m)^\s*LINES\s*=\s*(\d+)", text).group(1))
    if lines is not None:
        edits = {"LINES": str(lines), "LINE_SAMPLES": str(samples), "LINE_LAST_PIXEL": str(lines),
                 "SAMPLE_LAST_PIXEL": str(samples), "RECORD_BYTES": f"{samples} <BYTES>",
                 "FILE_RECORDS": str(lines * bands)}
        for key, value in {**edits, **keywords}.items():
            text = set_keyword(text, key, value)
        assert int(re.search(r"(?m)^\s*FILE_RECORDS\s*=\s*(\d+)", (DATA / "hirise" / f"{product}.LBL").read_text())
                   .group(1)) == bands * real_lines  # the published label: 3 x LINES records for IRB
    label = folder / f"{product}.LBL"
    label.write_text(text)
    dn = dn_image(bands, lines or 64, samples or 30)
    write_jp2(folder / f"{product}.JP2", dn)
    return label, dn


# ----------------------------------------------------------------------------------------
# The projection-offset convention, on every real label
# ----------------------------------------------------------------------------------------
#: (label, SAMPLE_PROJECTION_OFFSET, LINE_PROJECTION_OFFSET, MAP_SCALE m) as the labels give them.
OFFSETS = {
    DTEED: (1864.5, 527163.49999999, 2.0195488956581),
    RED: (15667.5, 4311611.5, 0.25242595366842),
    IRB: (3916.4999999999, 1077902.5, 1.0097038146737),
    "pds_3177": (-6050328.5, -543510.49999999, 1.0113804322107),
    "ESP_013951_1955_RED": (12278395.5, 1872006.5, 0.5),
}
#: GDAL's own tests expect these for its two HiRISE labels, with the shift options at -0.5.
GDAL_TEST_EXPECTS = {
    "pds_3177": (6119184.3590369327, 1.0113804322107001, 0.0, -549696.39009125973, 0.0, -1.0113804322107001),
    "ESP_013951_1955_RED": (-6139197.5, 0.5, 0.0, 936003.0, 0.0, -0.5),
}


def open_real_label(name: str, folder: Path) -> Path:
    """A real label unchanged, beside a body GDAL can open (of any size: GDAL takes the grid from the label)."""
    if name == DTEED:
        path = folder / f"{DTEED}.IMG"
        with open(path, "wb") as fh:
            fh.write(dteed_label())
            fh.truncate(14016 * 8253)
        return path
    if name in (RED, IRB):
        shutil.copy(DATA / "hirise" / f"{name}.LBL", folder)
        write_jp2(folder / f"{name}.JP2", dn_image(3 if name == IRB else 1, 64, 30))
        return folder / f"{name}.LBL"
    label = shutil.copy(DATA / "gdal" / f"{name}.{'lbl' if name == 'pds_3177' else 'LBL'}", folder)
    if name == "pds_3177":
        (folder / "small.raw").write_bytes(bytes(2) + bytes(range(256)) * 2)  # ^IMAGE at byte 3, 15 x 20
    else:
        from rasterio.transform import from_origin

        with rasterio.open(folder / "byte.tif", "w", driver="GTiff", width=20, height=20, count=1, dtype="uint8",
                           transform=from_origin(0, 20, 1, 1)) as ds:  # GDAL's test body: the label's grid wins
            ds.write(np.full((1, 20, 20), 7, np.uint8))
    return Path(label)


@pytest.mark.parametrize("name", list(OFFSETS))
def test_each_real_label_takes_the_pds3_standards_grid(tmp_path, name):
    """SAMPLE = SAMPLE_PROJECTION_OFFSET + x / MAP_SCALE + 1, pixel (1, 1) centred on sample 1: the grid's
    corner is half a pixel before the offset. GDAL's default reads it so; gisslip pins it."""
    path = open_real_label(name, tmp_path)
    sample, line, res = OFFSETS[name]
    expected = (-(sample + 0.5) * res, res, 0.0, (line + 0.5) * res, 0.0, -res)
    with rasterio.open(path) as ds:
        label = pds3_label(ds, source=path)
        assert ds.driver == "PDS"
        assert np.allclose(ds.transform.to_gdal(), expected, rtol=0, atol=1e-6)  # GDAL's default agrees
    assert PROJECTION_OFFSET_SHIFT == 0.5
    assert np.allclose(label_geotransform(label, source=path), expected, rtol=0, atol=1e-6)
    older = label_geotransform(label, source=path, shift=-0.5)  # the other reading: one pixel up and left
    assert np.allclose(np.subtract(older, expected)[[0, 3]], [res, -res], atol=1e-6)
    if name in GDAL_TEST_EXPECTS:  # GDAL's tests pin the older reading for its HiRISE labels
        assert np.allclose(older, GDAL_TEST_EXPECTS[name], rtol=0, atol=1e-6)


def test_the_two_orthoimages_of_one_dtm_share_their_corner_only_by_the_standard(tmp_path):
    """The evidence of docs/hirise.md: the 0.25 m RED and the 1 m IRB orthoimage of one DTM cover one frame.
    Read by the PDS3 standard their corners coincide; read the older way they are 3 RED pixels apart."""
    corners = {}
    for name in (RED, IRB):
        path = open_real_label(name, tmp_path)
        with rasterio.open(path) as ds:
            label = pds3_label(ds, source=path)
        corners[name] = {shift: np.array(label_geotransform(label, source=path, shift=shift))[[0, 3]]
                         for shift in (0.5, -0.5)}
    assert np.abs(corners[RED][0.5] - corners[IRB][0.5]).max() < 1e-6
    apart = corners[IRB][-0.5] - corners[RED][-0.5]
    assert np.allclose(apart, [3 * OFFSETS[RED][2], -3 * OFFSETS[RED][2]], atol=1e-6)


def test_gisslip_keeps_its_convention_when_gdal_is_configured_otherwise(tmp_path):
    path = open_real_label(DTEED, tmp_path)
    sample, line, res = OFFSETS[DTEED]
    options = {"PDS_SampleProjOffset_Shift": "-0.5", "PDS_LineProjOffset_Shift": "-0.5"}
    with rasterio.Env(**options):
        with rasterio.open(path) as ds:
            assert ds.transform.c == pytest.approx(-(sample - 0.5) * res)  # GDAL moved by the options
        layer = open_layer(path, plugin="hirise_dtm")
    assert layer.transform.c == pytest.approx(-(sample + 0.5) * res, abs=1e-6)
    assert layer.transform.f == pytest.approx((line + 0.5) * res, abs=1e-6)
    with rasterio.open(layer.path) as view:  # what every GDAL reader of the layer opens
        assert view.transform == layer.transform


# ----------------------------------------------------------------------------------------
# DTMs
# ----------------------------------------------------------------------------------------
def assert_mars_sphere(crs, radius_m: float) -> None:
    assert crs.ellipsoid.semi_major_metre == pytest.approx(radius_m, abs=1e-3)
    assert crs.ellipsoid.semi_minor_metre == pytest.approx(radius_m, abs=1e-3)


def test_the_dtm_with_its_attached_label_opens_at_its_real_size(dteed_attached):
    layer = open_layer(dteed_attached)  # found by content (PDS3) and name (DTEED)
    assert layer.plugin == "hirise_dtm" and layer.shape == (DTM_LINES, DTM_SAMPLES)
    assert layer.source_path == dteed_attached and layer.user_path == dteed_attached
    assert_mars_sphere(layer.crs, 3_394_839.8133163)  # the label's local radius, not 3,396.19 km
    params = {p.name: p.value for p in layer.crs.coordinate_operation.params}
    assert params["Latitude of 1st standard parallel"] == 15.0 and params["Longitude of natural origin"] == 232.49
    assert layer.res == pytest.approx((2.0195488956581, 2.0195488956581))
    assert layer.nodata == pytest.approx(float(MISSING))
    from rasterio.windows import Window

    got = layer.read(Window(0, DTM_LINES - 100, 100, 100))
    ref = elevations(slice(DTM_LINES - 100, DTM_LINES), DTM_SAMPLES)[:, :100].astype(np.float64)
    ref[ref < -1e30] = np.nan
    assert np.array_equal(np.isnan(got), np.isnan(ref)) and np.nanmax(np.abs(got - ref)) == 0.0
    assert np.isnan(got[:, :40]).all() and np.isnan(got[-25:]).all() and np.isfinite(got[:75, 40:]).all()


def test_a_detached_label_reads_the_same_cells_on_the_same_grid(dteed_attached, dteed_detached):
    attached, detached = open_layer(dteed_attached), open_layer(dteed_detached, plugin="hirise_dtm")
    assert detached.transform == attached.transform and detached.crs == attached.crs
    from rasterio.windows import Window

    win = Window(1000, 4000, 300, 200)
    assert np.array_equal(detached.read(win), attached.read(win), equal_nan=True)


def test_a_polar_stereographic_dtm_is_on_the_polar_sphere(tmp_path):
    label = small_dtm_label(tmp_path, "DTEED_polar", 600, 400, MAP_PROJECTION_TYPE='"POLAR STEREOGRAPHIC"',
                            CENTER_LATITUDE="90.0 <DEG>", CENTER_LONGITUDE="0.0 <DEG>",
                            A_AXIS_RADIUS="3376.2 <KM>", B_AXIS_RADIUS="3376.2 <KM>", C_AXIS_RADIUS="3376.2 <KM>",
                            LINE_PROJECTION_OFFSET="-146000.5 <PIXEL>", SAMPLE_PROJECTION_OFFSET="-2000.5 <PIXEL>")
    layer = open_layer(label)
    assert layer.plugin == "hirise_dtm" and layer.shape == (600, 400)
    assert_mars_sphere(layer.crs, 3_376_200.0)
    op = layer.crs.coordinate_operation
    assert op.method_name.startswith("Polar Stereographic")
    assert {p.name: p.value for p in op.params}["Latitude of standard parallel"] == 90.0
    res = 2.0195488956581
    assert layer.transform.to_gdal() == pytest.approx((2000.0 * res, res, 0.0, -146000.0 * res, 0.0, -res))
    from gisslip.crs import to_lonlat

    lon, lat = to_lonlat(*(layer.transform @ (200, 300)), layer.crs)  # the centre of the grid, on the ground
    assert 84.9 < float(lat) < 85.0 and 0.0 < float(lon) < 90.0
    ref = elevations(slice(0, 600), 400).astype(np.float64)
    assert np.array_equal(layer.read(), np.where(ref < -1e30, np.nan, ref), equal_nan=True)


# ----------------------------------------------------------------------------------------
# Orthoimages: JPEG 2000 with the detached label, scaled to I/F, CORE_NULL nodata
# ----------------------------------------------------------------------------------------
def test_the_red_orthoimage_reads_as_i_over_f_with_core_null_as_nodata(tmp_path):
    label, dn = ortho_label(tmp_path, RED, 400, 300)
    layer = open_layer(label)
    assert layer.plugin == "hirise_ortho" and layer.count == 1 and layer.shape == (400, 300)
    with rasterio.open(layer.source_path) as ds:
        assert ds.driver == "PDS" and Path(ds.files[-1]).suffix == ".JP2"
    assert_mars_sphere(layer.crs, 3_394_839.8133163)
    scale, offset = 0.0001823385631070, 0.0778408302886730
    i_over_f = layer.read(scaled=True)
    expected = np.where(dn[0] == 0, np.nan, dn[0] * scale + offset)
    assert np.array_equal(np.isnan(i_over_f), dn[0] == 0) and np.nanmax(np.abs(i_over_f - expected)) < 1e-15
    assert layer.scaled_units == "I/F" and layer.nodata == 0.0
    assert np.array_equal(layer.read(), np.where(dn[0] == 0, np.nan, dn[0]), equal_nan=True)  # DN as stored
    assert layer.info()["bands"][0]["scale"] == scale and layer.info()["bands"][0]["offset"] == offset
    assert layer.band_name(1) == "RED" and layer.descriptions == ("RED (700 nm)",)
    with rasterio.open(layer.path) as view:  # GDAL readers see the scaling and nodata as GDAL metadata
        assert view.scales == (pytest.approx(scale),) and view.offsets == (pytest.approx(offset),)
        assert view.nodata == 0.0 and view.read(1)[0, 0] == 0
    assert layer.transform.to_gdal() == pytest.approx((-3955.009842076805, 0.25242595366842, 0.0,
                                                       1088362.7709482037, 0.0, -0.25242595366842))
    from gisslip.export import export_rasters  # the GeoTIFF export keeps the DN and their scaling

    tif = next(p for p in export_rasters({"ortho": layer}, tmp_path / "tif", cog=True) if p.suffix == ".tif")
    with rasterio.open(tif) as out:
        assert out.scales == (pytest.approx(scale),) and out.offsets == (pytest.approx(offset),)
        assert np.array_equal(out.read(1), dn[0]) and out.nodata == 0.0


def test_the_irb_orthoimage_has_three_named_bands_in_i_over_f(tmp_path):
    label, dn = ortho_label(tmp_path, IRB, 200, 120)
    layer = open_layer(label)
    assert layer.plugin == "hirise_ortho" and layer.count == 3
    assert [layer.band_name(b) for b in (1, 2, 3)] == ["NEAR-INFRARED", "RED", "BLUE-GREEN"]
    assert layer.descriptions == ("NEAR-INFRARED (900 nm)", "RED (700 nm)", "BLUE-GREEN (500 nm)")
    scale, offset = 0.0003672108630710, 0.0461536456823550
    values = layer.read(band=None, scaled=True)
    assert values.shape == (3, 200, 120)
    expected = np.where(dn == 0, np.nan, dn * scale + offset)
    assert np.array_equal(np.isnan(values), dn == 0) and np.nanmax(np.abs(values - expected)) < 1e-15
    assert np.allclose(layer.read(band=2, scaled=True), expected[1], equal_nan=True)
    assert np.array_equal(layer.read(band=3), np.where(dn[2] == 0, np.nan, dn[2]), equal_nan=True)
    assert layer.transform.to_gdal() == pytest.approx((-3955.009842076782, 1.0097038146737, 0.0,
                                                       1088362.7709482254, 0.0, -1.0097038146737))


def test_gdals_fake_hirise_label_has_no_map_and_is_refused_naming_the_object(tmp_path):
    label = shutil.copy(DATA / "gdal" / "fake_hirise.lbl", tmp_path)
    write_jp2(tmp_path / "fake_hirise.jp2", np.full((1, 1, 1), 10, np.uint8))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rasterio.errors.NotGeoreferencedWarning)
        with rasterio.open(label) as ds:  # GDAL reads it, without a grid
            assert ds.driver == "PDS" and pds3_label(ds, source=label)["UNCOMPRESSED_FILE"]["IMAGE"]["CORE_NULL"] == 0
        with pytest.raises(SchemaError, match="fake_hirise.lbl: field 'IMAGE_MAP_PROJECTION'"):  # not a map
            open_layer(label, plugin="hirise_ortho")


# ----------------------------------------------------------------------------------------
# gisslip init
# ----------------------------------------------------------------------------------------
def gisslip(*args, env_cache: Path):
    import os

    return subprocess.run([sys.executable, "-m", "gisslip.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=300, env=dict(os.environ, GISSLIP_PROGRESS="0", GISSLIP_CACHE=str(env_cache)))


def test_init_takes_a_published_dtm_and_its_orthoimage(tmp_path):
    """A DTM of the orthoimages' own grid (its label from the DTEED keywords with the ortho labels'
    projection: 2 m posting, the IRB's frame), and the RED orthoimage over it."""
    data = tmp_path / "data"
    data.mkdir()
    dtm = small_dtm_label(data, "DTEEC_022680_1985_022746_1985_A01", 200, 150,
                          CENTER_LONGITUDE="77.44 <DEG>", MAP_SCALE="2.0194076293474 <METERS/PIXEL>",
                          SAMPLE_PROJECTION_OFFSET="1958.0 <PIXEL>", LINE_PROJECTION_OFFSET="538951.0 <PIXEL>")
    ortho, _ = ortho_label(data, RED, 1600, 1200)
    proc = gisslip("init", tmp_path / "scene", "--dtm", dtm, "--ortho", ortho, env_cache=tmp_path / "cache")
    assert proc.returncode == 0, proc.stderr
    assert str(dtm.resolve()) in proc.stdout and str(ortho.resolve()) in proc.stdout
    scene = Scene.open(tmp_path / "scene")
    assert scene["ortho"].source_path.resolve() == ortho.resolve() and scene["ortho"].scaled_units == "I/F"
    assert scene["dtm"].source_path.resolve() == dtm.resolve()
    assert scene["dtm"].transform.c == pytest.approx(scene["ortho"].transform.c, abs=1e-6)  # one frame
    assert_mars_sphere(scene.crs, 3_394_839.8133163)
    info = gisslip("info", ortho, env_cache=tmp_path / "cache")
    assert info.returncode == 0 and f"({ortho})" in info.stdout, info.stderr
    assert "RED (700 nm) [DN; x 0.000182338563 + 0.0778408303 = I/F]" in info.stdout


# ----------------------------------------------------------------------------------------
# Bad labels: one line naming the file and the keyword
# ----------------------------------------------------------------------------------------
BAD_DTM = [
    ("no-line-offset", lambda t: drop_keyword(t, "LINE_PROJECTION_OFFSET"), SchemaError, "LINE_PROJECTION_OFFSET"),
    ("no-sample-offset", lambda t: drop_keyword(t, "SAMPLE_PROJECTION_OFFSET"), SchemaError,
     "SAMPLE_PROJECTION_OFFSET"),
    ("scale-not-a-number", lambda t: set_keyword(t, "MAP_SCALE", '"TWO" <METERS/PIXEL>'), SchemaError, "MAP_SCALE"),
    ("negative-scale", lambda t: set_keyword(t, "MAP_SCALE", "-2.0 <METERS/PIXEL>"), SchemaError, "MAP_SCALE"),
    ("rotated", lambda t: set_keyword(t, "MAP_PROJECTION_ROTATION", "12.0 <DEG>"), SchemaError,
     "MAP_PROJECTION_ROTATION"),
    ("earth-radius", lambda t: set_keyword(set_keyword(set_keyword(t, "A_AXIS_RADIUS", "6378.137 <KM>"),
                                                       "B_AXIS_RADIUS", "6378.137 <KM>"),
                                           "C_AXIS_RADIUS", "6378.137 <KM>"), CRSError, "A_AXIS_RADIUS"),
    ("moon", lambda t: set_keyword(t, "TARGET_NAME", '"MOON"'), CRSError, "TARGET_NAME"),
    ("no-centre-latitude", lambda t: drop_keyword(t, "CENTER_LATITUDE"), SchemaError, "CENTER_LATITUDE"),
    ("centre-longitude-junk", lambda t: set_keyword(t, "CENTER_LONGITUDE", "EAST <DEG>"), SchemaError,
     "CENTER_LONGITUDE"),
    ("too-few-lines-in-the-file", lambda t: set_keyword(set_keyword(t, "LINES", "900"), "FILE_RECORDS", "900"),
     SchemaError, r"\^IMAGE"),
]


@pytest.mark.parametrize("edit, error, keyword", [c[1:] for c in BAD_DTM], ids=[c[0] for c in BAD_DTM])
def test_a_bad_dtm_label_is_one_line_naming_the_file_and_keyword(tmp_path, edit, error, keyword):
    label = small_dtm_label(tmp_path, "DTEED_bad", 300, 200)
    label.write_text(edit(label.read_text()), newline="")
    with pytest.raises(error, match=rf"DTEED_bad\.LBL: field '{keyword}'") as info:
        open_layer(label, plugin="hirise_dtm")
    assert "\n" not in str(info.value)


BAD_ORTHO = [
    ("label-larger-than-the-jp2", {}, "LINES"),
    ("scaling-zero", {"SCALING_FACTOR": "0.0"}, "SCALING_FACTOR"),
    ("core-null-text", {"CORE_NULL": '"NONE"'}, "CORE_NULL"),
    ("two-filters-for-three-bands", {"FILTER_NAME": '("RED", "BLUE-GREEN")'}, "FILTER_NAME"),
]


@pytest.mark.parametrize("keywords, keyword", [c[1:] for c in BAD_ORTHO], ids=[c[0] for c in BAD_ORTHO])
def test_a_bad_ortho_label_is_one_line_naming_the_file_and_keyword(tmp_path, keywords, keyword):
    if keywords:
        label, _ = ortho_label(tmp_path, IRB, 80, 60, **keywords)
    else:  # the real label, byte for byte, beside a JPEG 2000 file smaller than it says
        label, _ = ortho_label(tmp_path, IRB)
    with pytest.raises(SchemaError, match=rf"{IRB}\.LBL: field '{keyword}'") as info:
        open_layer(label)
    assert "\n" not in str(info.value)


def test_init_reports_a_bad_label_in_one_line(tmp_path):
    label = small_dtm_label(tmp_path, "DTEED_bad", 300, 200)
    label.write_text(drop_keyword(label.read_text(), "LINE_PROJECTION_OFFSET"), newline="")
    proc = gisslip("init", tmp_path / "scene", "--dtm", label, env_cache=tmp_path / "cache")
    assert proc.returncode == 1 and not (tmp_path / "scene" / "scene.toml").exists()
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "DTEED_bad.LBL" in lines[0] and "LINE_PROJECTION_OFFSET" in lines[0], proc.stderr


def test_a_label_gdal_cannot_read_names_the_file(tmp_path):
    label = tmp_path / "DTEED_junk.LBL"
    label.write_text("PDS_VERSION_ID = PDS3\r\nOBJECT = IMAGE\r\n  LINES = 'x'\r\nEND\r\n")
    with pytest.raises(InputError, match="DTEED_junk.LBL"):
        open_layer(label, plugin="hirise_dtm")


@pytest.mark.filterwarnings("ignore::rasterio.errors.NotGeoreferencedWarning")  # a label left without its grid
@pytest.mark.filterwarnings("ignore:invalid value encountered in cast:RuntimeWarning")  # cells of a junk SAMPLE_TYPE
def test_damaged_labels_open_or_fail_with_a_gisslip_error_naming_the_file(tmp_path):
    """Forty labels, each with one line of the real keywords removed or its value replaced by junk:
    each opens on the right grid or fails as a GisslipError naming the label, never another exception."""
    from gisslip.crs import same_crs
    from gisslip.errors import GisslipError

    label = small_dtm_label(tmp_path, "DTEED_fuzz", 120, 80)
    ref = open_layer(label, plugin="hirise_dtm")
    text = label.read_text()
    lines = text.splitlines(keepends=True)
    keyed = [i for i, line in enumerate(lines) if re.match(r"\s*[A-Z_^]+\s*=", line)]
    rng = np.random.default_rng(23)
    junk = ['"', "(1, 2", "16#ZZ#", "-", "1e999", "<KM>", "= =", "END", '"A" "B"']
    for trial in range(40):
        i = int(rng.choice(keyed))
        damaged = list(lines)
        if trial % 2:
            damaged[i] = ""
        else:
            key = damaged[i].split("=")[0]
            damaged[i] = f"{key}= {junk[trial // 2 % len(junk)]}\r\n"
        path = tmp_path / f"DTEED_fuzz_{trial}.LBL"
        path.write_text("".join(damaged), newline="")
        try:
            layer = open_layer(path, plugin="hirise_dtm")
            values = layer.read()
        except GisslipError as exc:
            assert path.name in str(exc) and "\n" not in str(exc), str(exc)
        else:  # a line that did not matter: the same grid, sphere, projection and cells
            assert layer.transform == ref.transform and same_crs(layer.crs, ref.crs), lines[i]
            assert np.array_equal(values, ref.read(), equal_nan=True), lines[i]


def test_a_product_read_window_by_window_keeps_one_dataset_a_thread_and_still_pickles(tmp_path):
    import pickle
    import threading

    from rasterio.windows import Window

    label, dn = ortho_label(tmp_path, IRB, 256, 128)
    layer = open_layer(label)
    strips = [layer.read(Window(0, r, 128, 64), band=None) for r in range(0, 256, 64)]
    assert np.array_equal(np.concatenate(strips, axis=1), np.where(dn == 0, np.nan, dn), equal_nan=True)
    first = layer._readers.ds
    assert not first.closed and layer.read(Window(0, 0, 8, 8)).shape == (8, 8) and layer._readers.ds is first
    seen = []
    worker = threading.Thread(target=lambda: seen.append((layer.read(Window(0, 0, 4, 4)), layer._readers.ds)))
    worker.start()
    worker.join()
    assert seen[0][1] is not first and np.array_equal(seen[0][0], layer.read(Window(0, 0, 4, 4)), equal_nan=True)
    again = pickle.loads(pickle.dumps(layer))  # open datasets stay behind
    assert "_readers" not in again.__dict__
    assert np.array_equal(again.read(band=None), layer.read(band=None), equal_nan=True)


def test_a_changed_image_file_gets_a_new_view_never_the_stale_one(tmp_path):
    import os

    label, dn = ortho_label(tmp_path, RED, 64, 48)
    before = open_layer(label)
    write_jp2(tmp_path / f"{RED}.JP2", 255 - dn)
    os.utime(tmp_path / f"{RED}.JP2", ns=(1, 1))  # whatever its time: the size, time and name make the key
    after = open_layer(label)
    assert after.path != before.path and after.source_path == before.source_path
    assert np.array_equal(after.read(), np.where(dn[0] == 255, np.nan, 255.0 - dn[0]), equal_nan=True)
    with rasterio.open(after.path) as view:
        assert view.tags()["PDS3_FILES_KEY"] in after.path.name  # the view's bytes change with its files


def test_gdals_hirise_labels_open_as_layers_where_their_bodies_fit(tmp_path):
    """pds_3177's IMAGE object is GDAL's small 8-bit one, which its body holds: it opens, on the DTM
    label's grid and sphere. ESP_013951's JPEG 2000 is GDAL's 20 x 20 byte.tif: refused, naming LINES."""
    path = open_real_label("pds_3177", tmp_path)
    layer = open_layer(path, plugin="hirise_ortho")
    sample, line, res = OFFSETS["pds_3177"]
    assert layer.shape == (20, 15) and layer.transform.to_gdal() == pytest.approx(
        (-(sample + 0.5) * res, res, 0.0, (line + 0.5) * res, 0.0, -res))
    assert_mars_sphere(layer.crs, 3_396_036.0)
    cells = np.tile(np.arange(256), 2)[:300].reshape(20, 15).astype(float)
    assert layer.nodata == 0.0  # GDAL's PDS default for 8 bits (the label gives no CORE_NULL)
    assert np.array_equal(layer.read(), np.where(cells == 0, np.nan, cells), equal_nan=True)
    with pytest.raises(SchemaError, match="ESP_013951_1955_RED.LBL: field 'LINES': the label says 67,395"):
        open_layer(open_real_label("ESP_013951_1955_RED", tmp_path), plugin="hirise_ortho")
