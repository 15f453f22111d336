"""Validate a STAC catalog with pystac against the JSON schemas kept in the repository, offline.

``tests/data/stac/schemas/`` holds each schema at the path of its URI (``https://`` + path; a
``.gz`` file gzipped, SOURCE.md says where each came from). The validator's schema cache is
filled from there, and any other URI is refused rather than fetched, so a test cannot pass
by reaching the network, nor fail for the lack of it.
"""

from __future__ import annotations

import gzip
import json
from pathlib import Path
from typing import Any

from conftest import REPO

SCHEMAS = REPO / "tests" / "data" / "stac" / "schemas"


def local_schemas() -> dict[str, dict[str, Any]]:
    out = {}
    for path in sorted(SCHEMAS.rglob("*.json*")):
        text = gzip.decompress(path.read_bytes()).decode() if path.suffix == ".gz" else path.read_text()
        rel = path.relative_to(SCHEMAS).as_posix().removesuffix(".gz")
        out[f"https://{rel}"] = json.loads(text)
    return out


def offline_validator():
    from pystac.validation.stac_validator import JsonSchemaSTACValidator

    class OfflineValidator(JsonSchemaSTACValidator):
        def __init__(self) -> None:
            super().__init__(allow_list=[])  # nothing is fetched
            self.schema_cache = local_schemas()

    return OfflineValidator()


def validate_catalog(catalog_json: Path) -> list[str]:
    """Validate the catalog's and every item's file as written (pystac finds the items); the schema
    URIs the objects were checked against."""
    import pystac
    from pystac.validation import validate_dict

    validator = offline_validator()
    checked: list[str] = list(validate_dict(json.loads(catalog_json.read_text()), validator=validator))
    catalog = pystac.Catalog.from_file(str(catalog_json))
    for item in catalog.get_items(recursive=True):
        path = Path(str(item.get_self_href()))
        checked += validate_dict(json.loads(path.read_text()), validator=validator, href=str(path))
    return checked
