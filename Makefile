# gisslip: the two commands. Both create .venv and install what they need.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
OUT    ?= out
PYTEST_ARGS ?=

.PHONY: demo test lint venv chromium qgis qgis-plugin bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[all]'
	touch $(STAMP)

venv: $(STAMP)

# Debian's Chromium for the viewer's browser tests, when it is missing.
chromium:
	@command -v chromium >/dev/null 2>&1 || command -v chromium-browser >/dev/null 2>&1 || { \
	  echo "make: installing Debian's chromium for the browser tests"; \
	  SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq chromium >/dev/null; }

# Debian's QGIS 3.22 and GDAL 3.6 (ogrinfo/gdalinfo, and validate_gpkg.py from python3-gdal)
# for the export's client tests, and qgis (its qgis_process) for the plugin's, when missing.
qgis:
	@{ command -v ogrinfo >/dev/null 2>&1 && command -v gdalinfo >/dev/null 2>&1 && \
	   [ -x /usr/bin/qgis_process.bin ] && \
	   /usr/bin/python3 -c "import qgis.core, osgeo_utils.samples.validate_gpkg" >/dev/null 2>&1; } || { \
	  echo "make: installing Debian's QGIS and GDAL for the export and plugin tests"; \
	  SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq \
	    --no-install-recommends python3-qgis qgis-providers qgis gdal-bin python3-gdal >/dev/null; }

# The QGIS plugin as the zip *Plugins > Install from ZIP* takes (one top folder, no caches).
PLUGIN_ZIP ?= dist/gisslip_qgis.zip
qgis-plugin:
	@mkdir -p $(dir $(PLUGIN_ZIP))
	@rm -f $(PLUGIN_ZIP)
	$(PYTHON) -c "import pathlib, sys, zipfile; root = pathlib.Path('qgis_plugin'); \
	  files = sorted(p for p in (root / 'gisslip_qgis').rglob('*') if p.is_file() and '__pycache__' not in p.parts); \
	  z = zipfile.ZipFile(sys.argv[1], 'w', zipfile.ZIP_DEFLATED); \
	  [z.write(p, p.relative_to(root).as_posix()) for p in files]; z.close()" $(PLUGIN_ZIP)
	@echo "make: $(PLUGIN_ZIP)"

demo: $(STAMP)
	$(VENV)/bin/gisslip demo --out $(OUT) $(DEMO_ARGS)

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/mypy

# lint and types first: a finding fails the run before the tests start
test: $(STAMP) chromium qgis
	$(VENV)/bin/ruff check .
	$(VENV)/bin/mypy
	GISSLIP_REQUIRE_BROWSER=1 GISSLIP_REQUIRE_QGIS=1 GISSLIP_NO_SKIPS=1 $(PY) -m pytest -q -n 2 --dist loadgroup $(PYTEST_ARGS)

bench: $(STAMP)
	for b in benchmarks/bench_*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

clean:
	rm -rf $(OUT) .pytest_cache benchmarks/results
