"""Run folders: what ``gisslip demo --out DIR`` (and each step) writes, and how to read it back.

A run folder holds the outputs of one chain and a ``run.json`` index of them::

    DIR/run.json             index: the scene, every output layer, models, timings
    DIR/footprints.gpkg      GTS footprints with their TI fits (layer ``gts_footprints``)
    DIR/gts_fits.csv         the same fits as a table
    DIR/drives_matched.gpkg  drives in sand with matched TI_GTS / TI_THEMIS (layer ``drives``)
    DIR/training_table.csv   the slip-model training table
    DIR/table2.md, table2.json, models/*.json, figures/*.png   the slip report
    DIR/riskmap_*.tif        slip-risk maps (plugin ``slip_risk``)
    DIR/gisslip_run.gpkg     everything in one GeoPackage

``run.json`` is shaped::

    {"gisslip_version": "...", "scene": "/abs/path/to/scene",
     "layers": {NAME: {"plugin": PLUGIN, "path": "relative/path", ...}},
     "models": {MODEL: "models/MODEL.json"}, "default_model": MODEL,
     "files": {KEY: "relative/path"}, "timings_s": {STEP: seconds}}

Every update of ``run.json`` is atomic, so a failed step leaves the earlier index intact.
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path
from typing import Any

from gisslip._atomic import write_text_atomic
from gisslip.errors import InputError, SchemaError
from gisslip.layer import Layer, plugins
from gisslip.limits import RUN_INDEX_MAX, read_text_capped
from gisslip.scene import Scene, check_layer_entry, plugin_for

__all__ = ["Run", "RUN_INDEX", "record"]

RUN_INDEX = "run.json"


def read_index(run_dir: Path) -> dict[str, Any]:
    path = run_dir / RUN_INDEX
    if not path.exists():
        return {}
    try:
        index = json.loads(read_text_capped(path, RUN_INDEX_MAX, "run index"))
    except ValueError as exc:
        raise InputError(f"malformed run index ({exc})", source=path) from None
    except OSError as exc:
        raise InputError(f"cannot read the run index ({exc.strerror})", source=path) from None
    _check_index(index, path)
    return index


def _check_index(index: Any, path: Path) -> None:
    """Refuse a run index whose entries have the wrong types (before any of them is used)."""
    if not isinstance(index, dict):
        raise SchemaError(f"expected a JSON object, found {type(index).__name__}", source=path)
    for key in ("layers", "models", "files", "timings_s"):
        if key in index and not isinstance(index[key], dict):
            raise SchemaError(f"expected an object, found {type(index[key]).__name__}", source=path, field=key)
    for name, entry in index.get("layers", {}).items():
        check_layer_entry(entry, path, f"layers.{name}")
    for key in ("models", "files"):
        for name, rel in index.get(key, {}).items():
            if not isinstance(rel, str) or not rel:
                raise SchemaError(f"expected a relative path, found {rel!r}", source=path, field=f"{key}.{name}")
    for key in ("scene", "default_model"):
        if index.get(key) is not None and not isinstance(index[key], str):
            raise SchemaError(f"expected text, found {index[key]!r}", source=path, field=key)


def record(run_dir: str | os.PathLike[str], *, layers: dict[str, dict[str, Any]] | None = None,
           models: dict[str, str] | None = None, files: dict[str, str] | None = None,
           timings_s: dict[str, float] | None = None, **fields: Any) -> Path:
    """Merge entries into ``run_dir/run.json`` (atomically) and return its path.

    Paths are stored relative to the run folder.
    """
    from gisslip import __version__

    run_dir = Path(run_dir)
    index = read_index(run_dir)
    index["gisslip_version"] = __version__
    for key, value in (("layers", layers), ("models", models), ("files", files), ("timings_s", timings_s)):
        if value:
            index.setdefault(key, {}).update(value)
    index.update(fields)
    run_dir.mkdir(parents=True, exist_ok=True)
    return write_text_atomic(run_dir / RUN_INDEX, json.dumps(index, indent=2, default=str) + "\n")


@dataclasses.dataclass(frozen=True)
class Run:
    """A run folder, read back: its scene (with the run's own layers added) and outputs."""

    root: Path
    index: dict[str, Any]

    @classmethod
    def open(cls, run_dir: str | os.PathLike[str]) -> Run:
        from gisslip.runlock import reader_lock

        root = Path(run_dir)
        if not (root / RUN_INDEX).exists():
            raise InputError(f"not a gisslip run folder (no {RUN_INDEX}); make one with `gisslip demo --out DIR`",
                             source=root)
        with reader_lock(root):  # waits while another process writes the run (its own steps pass)
            return cls(root=root, index=read_index(root))

    @property
    def scene_path(self) -> Path | None:
        scene = self.index.get("scene")
        return Path(scene) if scene else None

    def input_scene(self, opened: Scene | None = None) -> Scene | None:
        """The input scene (None without one): ``opened`` when given, else opened from :attr:`scene_path`."""
        if opened is not None:
            return opened
        return Scene.open(self.scene_path) if self.scene_path else None

    def run_layers(self) -> dict[str, Layer]:
        """The layers the run wrote (footprints with fits, matched drives, risk maps, ...)."""
        out: dict[str, Layer] = {}
        registry = plugins()  # read once for every layer
        for name, entry in self.index.get("layers", {}).items():
            options = {k: v for k, v in entry.items() if k not in ("plugin", "path")}
            out[name] = plugin_for(entry, self.root / RUN_INDEX, f"layers.{name}", registry).open(
                self.root / entry["path"], name=name, **options)
        return out

    def scene(self, input_scene: Scene | None = None) -> Scene:
        """The run's scene: the input scene's layers, with run layers added (same name: the run's wins).

        ``input_scene``: the run's input scene (at :attr:`scene_path`) when the caller has it
        open (the chain, which opens it once a run rather than once a product).
        """
        base = self.input_scene(input_scene)
        layers = dict(base.layers) if base else {}
        layers.update(self.run_layers())
        crs = base.crs if base else None
        return Scene.from_layers(layers, crs, name=base.name if base else self.root.name)

    def path(self, key: str) -> Path:
        """A file the run recorded under ``files`` (e.g. ``"training_table"``)."""
        files = self.index.get("files", {})
        if key not in files:
            raise InputError(f"the run recorded no file {key!r}; it has {sorted(files)}", source=self.root / RUN_INDEX)
        return self.root / files[key]

    @property
    def models(self) -> dict[str, Path]:
        return {name: self.root / p for name, p in self.index.get("models", {}).items()}

    def model(self, name: str | None = None):
        """Load a fitted slip model (the run's default one when ``name`` is None)."""
        from gisslip.slip import MixtureOfExperts

        name = name or self.index.get("default_model")
        models = self.models
        if name not in models:
            raise InputError(f"no model {name!r} in the run; models: {sorted(models)}", source=self.root / RUN_INDEX)
        return MixtureOfExperts.load(models[name])

    def _repr_html_(self) -> str:
        """Jupyter's view: the steps and their times, the run's layers, its first risk map."""
        from gisslip.notebook import run_html

        return run_html(self)
