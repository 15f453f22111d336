"""The on-disk cache folder: lookup tables, warped raster views (content-addressed, so a
stale entry is never read)."""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["default_cache_dir"]


def default_cache_dir() -> Path:
    """``$GISSLIP_CACHE`` if set, else ``~/.cache/gisslip``."""
    env = os.environ.get("GISSLIP_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "gisslip"
