import numpy as np
import pytest
from pyproj import CRS

from gisslip import crs as gcrs
from gisslip.errors import CRSError, GisslipError


def test_default_crss_are_the_iau_mars_sphere():
    assert gcrs.DEFAULT_PROJECTED.ellipsoid.semi_major_metre == gcrs.MARS_RADIUS_M
    assert gcrs.GEOGRAPHIC.is_geographic and gcrs.DEFAULT_PROJECTED.is_projected


def test_local_equirectangular_is_true_scale_at_its_parallel():
    crs = gcrs.local_equirectangular(137.4, -4.7)
    x0, y0 = gcrs.from_lonlat(137.4, -4.7, crs)
    x1, _ = gcrs.from_lonlat(137.401, -4.7, crs)
    assert x0 == pytest.approx(0.0, abs=1e-6)
    expected = np.radians(0.001) * gcrs.MARS_RADIUS_M * np.cos(np.radians(4.7))
    assert x1 - x0 == pytest.approx(expected, rel=1e-9)


def test_lonlat_axis_order_is_always_x_equals_lon():
    x, y = gcrs.from_lonlat(10.0, 20.0, gcrs.DEFAULT_PROJECTED)
    assert x == pytest.approx(np.radians(10.0) * gcrs.MARS_RADIUS_M)
    assert y == pytest.approx(np.radians(20.0) * gcrs.MARS_RADIUS_M)
    lon, lat = gcrs.to_lonlat(x, y, gcrs.DEFAULT_PROJECTED)
    assert (float(lon), float(lat)) == pytest.approx((10.0, 20.0))


@pytest.mark.parametrize("earth", ["EPSG:4326", "EPSG:3857", "EPSG:32611", "+proj=longlat +ellps=GRS80"])
def test_earth_crs_is_refused_naming_the_input(earth):
    with pytest.raises(CRSError, match=r"dtm\.tif: field 'crs': .*not Mars") as info:
        gcrs.ensure_mars(earth, source="dtm.tif")
    assert isinstance(info.value, GisslipError)


def test_missing_crs_is_refused():
    with pytest.raises(CRSError, match="no CRS"):
        gcrs.ensure_mars(None, source="poses.csv")


def test_crs_compared_by_definition_not_code():
    a = CRS("IAU_2015:49910")
    b = CRS.from_proj4("+proj=eqc +lat_ts=0 +lat_0=0 +lon_0=0 +x_0=0 +y_0=0 +R=3396190 +units=m +no_defs")
    assert a.to_authority() != b.to_authority()
    assert gcrs.same_crs(a, b)
    assert not gcrs.same_crs(a, gcrs.local_equirectangular(137.4, -4.7))


def test_require_same_crs_names_the_layer_that_differs():
    local = gcrs.local_equirectangular(137.4, -4.7)
    with pytest.raises(CRSError, match="^themis"):
        gcrs.require_same_crs({"dtm": local, "themis": gcrs.DEFAULT_PROJECTED})


def test_geodesic_lengths_agree_across_crs():
    import shapely

    line = shapely.LineString([(137.40, -4.70), (137.41, -4.69), (137.43, -4.69)])
    local = gcrs.local_equirectangular(137.4, -4.7)
    x, y = gcrs.from_lonlat(*np.asarray(line.coords).T, local)
    projected = shapely.LineString(np.c_[x, y])
    a = gcrs.geodesic_lengths_m([line], gcrs.GEOGRAPHIC)[0]
    b = gcrs.geodesic_lengths_m([projected], local)[0]
    assert a == pytest.approx(b, rel=1e-12)
    assert a == pytest.approx(projected.length, rel=1e-3)  # metres are metres near lat_ts
