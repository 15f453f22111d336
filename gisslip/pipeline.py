"""The whole chain, step by step, into a run folder (``gisslip demo``).

Steps (each a function of data in, data out; each recorded in ``run.json`` with its time):

1. ``footprints``: GTS footprints cast from the poses onto the DTM;
2. ``ti_fits``: GTS series filtered, low-passed, binned, and fitted for TI and albedo;
3. ``match``: drives in sand matched to TI_GTS and TI_THEMIS -> the training table;
4. ``slip_report``: the slip models and the paper's Table II;
5. ``riskmaps``: slip-risk maps for the worst heading and four headings;
6. ``export``: one GeoPackage of the whole run.

A step whose inputs (content hash of the files and the settings) are unchanged since the
last run and whose outputs exist is reused, not recomputed.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import time
import warnings
from collections.abc import Callable, Collection, Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pandas as pd

from gisslip.digest import FileDigests
from gisslip.errors import FitWarning, FootprintClippedWarning, InputError, SchemaError
from gisslip.layer_raster import RasterLayer
from gisslip.memory import peak_rss_mib, reset_peak_rss
from gisslip.overwrite import input_file, key_file, refuse_overwrite
from gisslip.run import RUN_INDEX, read_index, record
from gisslip.scene import MANIFEST_NAME, Scene
from gisslip.site_conditions import site_conditions

__all__ = ["ChainConfig", "run_chain", "file_digest", "other_class_models", "site_conditions", "STEPS",
           "OTHER_TERRAIN_MODEL"]


@dataclasses.dataclass(frozen=True)
class ChainConfig:
    """Settings of the chain (the demo's defaults).

    Parameters
    ----------
    match_distance_m : float
        Farthest GTS footprint a drive may take its TI from, m.
    headings_deg : tuple of float
        Headings of the heading-aware risk maps (plus the worst heading), deg from north.
    slip_limit_pct : float
        Slip limit of the P(slip > limit) band, percent.
    default_model : str
        Model (``table2`` name and mode) used for the risk maps and the viewer.
    models : tuple of str
        The slip models of Table II: ``single`` or ``<K>_expert_<gts|themis>``. The THEMIS
        risk maps use the first THEMIS-gated one (none: no THEMIS maps); ``default_model``
        must be one of them.
    riskmaps, export : bool
        Run those steps (when their modules are installed).
    fig2_examples : int
        Footprints drawn as Fig. 2 plots.
    fit_grid : (int, int)
        Lookup-table size (TI values, albedo values) of the TI fits; 32 x 12 recovers TI
        within 1 % (median) of the finest table at a sixth of the cost.
    fit_ls_rounding_deg : float
        Footprints whose Ls agree to this step share one lookup table (the thermal model is
        evaluated at the rounded Ls; 1 deg of Ls moves a diurnal curve by well under 1 K).
    tau : float
        Visible dust opacity (referenced to 546 Pa) of footprints whose observation table
        has no ``tau`` column.
    tau_table : str or None
        A CSV of the dust opacity per sol (columns ``sol``, ``tau``; a path relative to the
        scene folder): footprints without ``tau`` take it at their sol (linear between the
        table's sols, the nearest end outside them) instead of the constant ``tau``.
    pressure_pa : float or None
        Surface pressure of footprints without ``pressure_pa``; None: from the DTM elevation
        under each footprint (the thermal model's scale-height rule).
    mission : str
        Rover mission whose sol numbers the observations use, for Ls from the sol when the
        observation table has no ``ls_deg`` (``"msl"``: Curiosity; ``"none"``: the table
        must carry ``ls_deg``).
    thermal_spinup : {"fixed-ls", "seasonal"}
        Spin-up of the thermal model behind the fits (``ThermalConfig.spinup``).
    footprint_max_distance_m : float
        The GTS risk map: a cell takes the TI of the nearest same-class footprint within this
        distance, m (farther cells have no GTS TI); an update re-renders this far around a
        footprint that changed.
    uncertainty : bool
        Render the risk maps with every source of uncertainty (``riskmap.render(uncertainty=True)``:
        the slope's, the TI's and the model's parameters'; bands ``slip_q05``, ``slip_q95``,
        ``spread_source``). Off by default: it costs speed (docs/riskmap.md).
    dtm_vertical_precision_m : float
        The DTM's vertical precision, metres (its label or README states it), propagated
        through the plane fit into each cell's slope (with ``uncertainty``).
    themis_ti_error : float
        Relative error of THEMIS TI (Fergason et al. 2006: 20 %); the GTS map's footprints use
        their own intervals (with ``uncertainty``).

    The ``[chain]`` table of a ``scene.toml`` sets any of these by name
    (:meth:`from_mapping`); latitude always comes from the data (each footprint's centre).
    """

    match_distance_m: float = 100.0
    headings_deg: tuple[float, ...] = (0.0, 90.0, 180.0, 270.0)
    slip_limit_pct: float = 30.0
    default_model: str = "two_expert_gts_resampling"
    models: tuple[str, ...] = ("single", "two_expert_themis", "two_expert_gts")
    riskmaps: bool = True
    export: bool = True
    fig2_examples: int = 3
    fit_grid: tuple[int, int] = (32, 12)
    fit_ls_rounding_deg: float = 2.0
    tau: float = 0.5
    tau_table: str | None = None
    pressure_pa: float | None = None
    mission: str = "msl"
    thermal_spinup: Literal["fixed-ls", "seasonal"] = "fixed-ls"
    footprint_max_distance_m: float = 50.0
    uncertainty: bool = False
    dtm_vertical_precision_m: float = 0.2
    themis_ti_error: float = 0.2

    @classmethod
    def from_mapping(cls, settings: Mapping[str, Any], *, source: object = "scene.toml") -> ChainConfig:
        """Settings from a ``[chain]`` table; each value checked, naming the key at fault."""
        known = {f.name: f for f in dataclasses.fields(cls)}
        values: dict[str, Any] = {}
        for key, value in settings.items():
            if key not in known:
                raise SchemaError(f"unknown setting; expected one of {', '.join(sorted(known))}", source=source,
                                  field=f"chain.{key}")
            values[key] = _setting(key, value, source)
        return cls(**values)

    def to_mapping(self) -> dict[str, Any]:
        """The settings as a ``[chain]`` table (``write_manifest(..., chain=...)``)."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(self).items()}


#: The settings each step's cache key holds, by the step's run.json name: a step whose settings
#: changed runs again (``tests/test_chain_settings.py`` changes each and sees its step rerun).
STEP_SETTINGS: dict[str, tuple[str, ...]] = {
    "footprints": ("tau", "tau_table", "pressure_pa", "mission"),
    "ti_fits": ("fit_grid", "fit_ls_rounding_deg", "thermal_spinup", "fig2_examples"),
    "match": ("match_distance_m",),
    "slip_report": ("models",),
    "riskmap_gts": ("default_model", "slip_limit_pct", "footprint_max_distance_m", "uncertainty",
                    "dtm_vertical_precision_m", "themis_ti_error"),
    "riskmaps_themis": ("models", "headings_deg", "slip_limit_pct", "uncertainty", "dtm_vertical_precision_m",
                        "themis_ti_error"),
}
#: Settings that choose whether a step runs at all, in no key.
STEP_SWITCHES = ("riskmaps", "export")


def step_settings(config: ChainConfig, step: str) -> list[Any]:
    """The values of the settings a step's cache key holds (:data:`STEP_SETTINGS`).

    >>> step_settings(ChainConfig(), "match")
    [['match_distance_m', 100.0]]
    """
    values = [[name, getattr(config, name)] for name in STEP_SETTINGS[step]]
    # a dust table by its name: its bytes are a key file, and the key stays the same wherever the scene is
    return [[n, Path(v).name if n == "tau_table" and v is not None else v] for n, v in values]


#: Each setting's check: (kind, lower bound, upper bound, what a user reads in the error).
_SETTING_RULES: dict[str, tuple[str, float, float, str]] = {
    "match_distance_m": ("number", 0.0, math.inf, "a distance in metres > 0"),
    "headings_deg": ("numbers", 0.0, 360.0, "a list of headings in [0, 360) degrees"),
    "slip_limit_pct": ("number", 0.0, 100.0, "a slip limit in (0, 100] percent"),
    "default_model": ("text", 0, 0, "a model name such as 'two_expert_gts_resampling' (MODEL_resampling or "
                                    "MODEL_no_resampling)"),
    "models": ("names", 0, 0, "a list of Table II models, 'single' or '<K>_expert_<gts|themis>'"),
    "riskmaps": ("bool", 0, 0, "true or false"),
    "export": ("bool", 0, 0, "true or false"),
    "fig2_examples": ("count", 0, 1000, "a whole number of figures, 0 or more"),
    "fit_grid": ("numbers", 2, 10_000, "two whole numbers [n_ti, n_albedo], each 2 or more"),
    "fit_ls_rounding_deg": ("number", 0.0, 360.0, "an Ls step in degrees > 0"),
    "tau": ("number", 0.0, 20.0, "a visible dust opacity > 0"),
    "tau_table": ("text", 0, 0, "a CSV path (columns sol, tau)"),
    "pressure_pa": ("number", 0.0, 1e5, "a surface pressure in pascals > 0"),
    "mission": ("choice", 0, 0, "'msl' or 'none'"),
    "thermal_spinup": ("choice", 0, 0, "'fixed-ls' or 'seasonal'"),
    "footprint_max_distance_m": ("number", 0.0, 1e4, "a distance in metres > 0"),
    "uncertainty": ("bool", 0, 0, "true or false"),
    "dtm_vertical_precision_m": ("number", 0.0, 100.0, "a vertical precision in metres > 0"),
    "themis_ti_error": ("number", 0.0, 10.0, "a relative error > 0 (0.2: 20 %)"),
}
_CHOICES = {"mission": ("msl", "none"), "thermal_spinup": ("fixed-ls", "seasonal")}


def _setting(key: str, value: Any, source: object) -> Any:
    kind, lo, hi, words = _SETTING_RULES[key]

    def bad() -> SchemaError:
        return SchemaError(f"expected {words}, found {value!r}", source=source, field=f"chain.{key}")

    def number(v: Any) -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not lo < v <= hi:
            raise bad()
        return float(v)

    if kind == "number":
        return number(value)
    if kind == "numbers":
        if not isinstance(value, list) or not value:
            raise bad()
        if key == "fit_grid":
            if len(value) != 2 or not all(isinstance(v, int) and not isinstance(v, bool) and lo <= v <= hi
                                          for v in value):
                raise bad()
            return (int(value[0]), int(value[1]))
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and lo <= v < hi for v in value):
            raise bad()
        return tuple(float(v) for v in value)
    if kind == "names":
        from gisslip.slip.report import parse_model

        if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
            raise bad()
        try:
            return tuple(parse_model(v).name for v in value)
        except InputError:
            raise bad() from None
    if kind == "count":
        if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
            raise bad()
        return value
    if kind == "bool":
        if not isinstance(value, bool):
            raise bad()
        return value
    if kind == "choice":
        if value not in _CHOICES[key]:
            raise bad()
        return value
    if not isinstance(value, str) or not value.strip():
        raise bad()
    if key == "default_model":
        _check_model_name(value, bad)
    return value


def _check_model_name(name: str, bad: Callable[[], SchemaError]) -> None:
    """``<model>_<mode>``: a Table II model (``single``, ``two_expert_gts``, ...) and a mode."""
    from gisslip.slip.report import MODES, parse_model

    for mode in MODES:
        if name.endswith("_" + mode) and not (mode == "resampling" and name.endswith("_no_resampling")):
            try:
                parse_model(name[: -len(mode) - 1])
            except InputError:
                raise bad() from None
            return
    raise bad()


def file_digest(paths: Any, extra: Any = None, *, digests: FileDigests | None = None) -> str:
    """SHA-256 over the names and SHA-256s of files (sorted), a JSON-able ``extra`` and gisslip's
    version (a step done by another release is done again, not taken from the run folder).
    ``digests`` remembers the files' SHA-256s: a chain's steps hash each file once."""
    from gisslip import __version__

    digests = digests if digests is not None else FileDigests()
    h = hashlib.sha256(__version__.encode())
    for p in sorted(Path(p) for p in paths):
        h.update(str(p.name).encode())
        h.update(bytes.fromhex(digests.hexdigest(p)))
    h.update(json.dumps(extra, sort_keys=True, default=str).encode())
    return h.hexdigest()[:32]


#: The steps of the chain, in order, as ``gisslip run --only/--from`` names them.
STEPS = ("footprints", "ti_fits", "match", "slip_report", "riskmaps", "export")
#: Internal steps (run.json keys) of each named step.
_SUBSTEPS = {"slip_report": ("slip_report", "other_terrain"), "riskmaps": ("riskmaps_themis", "riskmap_gts")}
_ORDER = [sub for n in STEPS for sub in _SUBSTEPS.get(n, (n,))]


class _ChainDone(Exception):
    """Raised by the first step after the last one ``--only`` selected: the chain stops there."""

    def __init__(self, timings: dict[str, float]):
        super().__init__("chain done")
        self.timings = timings


def _selection(only: Sequence[str], from_step: str | None) -> tuple[set[str], set[str]]:
    """(steps to force, steps to leave as they are) of internal names, from --only / --from."""
    for name in [*only, *([from_step] if from_step else [])]:
        if name not in STEPS:
            raise InputError(f"unknown step {name!r}; the steps are {', '.join(STEPS)}", source="--only/--from")
    if only and from_step:
        raise InputError("give --only or --from, not both", source="--from")
    named = set(only) if only else set(STEPS[STEPS.index(from_step):]) if from_step else set()
    chosen = {sub for n in named for sub in _SUBSTEPS.get(n, (n,))}
    if not only:
        return chosen, set()
    every = {sub for n in STEPS for sub in _SUBSTEPS.get(n, (n,))}
    return chosen, every - chosen


class _Steps:
    """Runs steps with timing, progress lines and reuse of unchanged work.

    ``force``: steps run even when their inputs are unchanged; ``keep``: steps not run at all
    (their earlier outputs must exist).
    """

    def __init__(self, out: Path, log: Callable[[str], None], *, force: Collection[str] = frozenset(),
                 keep: Collection[str] = frozenset()):
        self.out, self.log = out, log
        self.force, self.keep = set(force), set(keep)
        self.index = read_index(out)
        self.timings: dict[str, float] = {}
        #: What each step did: "reused" (inputs unchanged), "updated" (some of its items or
        #: blocks kept) or "rerun".
        self.outcomes: dict[str, str] = {}

    def run(self, name: str, key: str, outputs: list[Path], func: Callable[[], dict]) -> dict:
        done = self.index.get("steps", {}).get(name, {})
        if self.keep and self.force and _ORDER.index(name) > max(_ORDER.index(s) for s in self.force):
            raise _ChainDone(self.timings)
        if name in self.keep:
            missing = [p for p in outputs if not p.exists()]
            if missing:
                raise InputError(f"step {name!r} is left out by --only but has not run in this run folder "
                                 f"({missing[0].name} is missing); run it too", source=self.out)
            self.log(f"  {name:<12} kept (not selected)")
            return done.get("summary", {})
        if name not in self.force and done.get("key") == key and all(p.exists() for p in outputs):
            self.log(f"  {name:<12} reused (inputs unchanged)")
            self.timings[name] = 0.0
            self.outcomes[name] = "reused"
            return done.get("summary", {})
        reset_peak_rss()
        started, cpu = time.perf_counter(), _cpu_seconds()
        summary = func() or {}
        seconds = round(time.perf_counter() - started, 2)
        cpu_s = round(_cpu_seconds() - cpu, 2)
        self.timings[name] = seconds
        kept = summary.get("kept", 0) or (summary.get("seconds") or {}).get("reused_blocks", 0)
        self.outcomes[name] = "updated" if kept else "rerun"
        steps = self.index.setdefault("steps", {})
        # the process's own peak while the step ran (dask workers' memory is theirs)
        steps[name] = {"key": key, "seconds": seconds, "cpu_s": cpu_s, "peak_rss_mib": round(peak_rss_mib(), 1),
                       "summary": summary}
        record(self.out, steps=steps, timings_s={name: seconds})
        self.index = read_index(self.out)
        self.log(f"  {name:<12} {seconds:7.2f} s  -> " + ", ".join(str(p) for p in outputs))
        return summary


def _cpu_seconds() -> float:
    """CPU time of this process and of its finished children (Table II's workers), user + system, s."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


#: Files the chain writes at the top of its run folder (the risk maps and the export check their own).
CHAIN_FILES = ("run.json", "footprints.gpkg", "gts_fits.csv", "footprints_ti.gpkg", "training_table.csv",
               "drives_matched.gpkg", "table2.json", "table2.md", "fig7_slip_vs_slope.png", "fig8_experts.png")


def run_chain(scene_path: str | Path, out_dir: str | Path, *, config: ChainConfig | None = None,
              only: Sequence[str] = (), from_step: str | None = None,
              log: Callable[[str], None] = print) -> dict[str, Any]:
    """Run the chain on a scene into ``out_dir`` and return a summary (also in ``run.json``).

    ``config`` None takes the scene's ``[chain]`` settings (:meth:`ChainConfig.from_mapping`).
    ``only`` runs just those steps (of :data:`STEPS`; the earlier ones must have run before,
    the later ones are left as they are; the summary then holds ``timings_s`` and
    ``partial``) and ``from_step`` runs that step and every later one, whatever the step
    cache says.
    """
    from gisslip.runlock import writer_lock

    with writer_lock(out_dir):  # one writer per run folder; a second refuses, naming this one
        try:
            return _run_chain(scene_path, out_dir, config=config, only=only, from_step=from_step, log=log)
        except _ChainDone as done:
            return {"timings_s": done.timings, "partial": True}


@dataclasses.dataclass
class _Chain:
    """What every step of one chain run reads: the scene, its layers, the settings and the step runner."""

    scene: Scene
    out: Path
    config: ChainConfig
    steps: _Steps
    scene_key: str
    #: The SHA-256s of the files the steps read and write, each file hashed once (kept in the run's cache/).
    digests: FileDigests = dataclasses.field(default_factory=FileDigests)
    #: The run index as the run found it (the last update's), and the maps' changes of this one.
    before: dict[str, Any] = dataclasses.field(default_factory=dict)
    map_changes: dict[str, dict[str, float]] = dataclasses.field(default_factory=dict)
    #: The report's figures while worker processes draw them (the maps render meanwhile).
    figures: Any = None

    def layer(self, kind: str) -> Any:
        return self.scene.first(kind)


def _run_chain(scene_path: str | Path, out_dir: str | Path, *, config: ChainConfig | None,
               only: Sequence[str], from_step: str | None, log: Callable[[str], None]) -> dict[str, Any]:
    chain = _start_chain(Path(scene_path).resolve(), Path(out_dir), config, _selection(only, from_step), log)
    try:
        summary = _run_steps(chain)
    except _ChainDone:
        chain.digests.save()  # the steps asked for are done (a failed one saves none: its files stay as they were)
        raise
    finally:  # a step failed (or --only ended the chain) while the figures were drawn: their workers end
        _figures_drawn(chain, wait=False)
    chain.digests.save()
    return summary


def _run_steps(chain: _Chain) -> dict[str, Any]:
    summary: dict[str, Any] = {"footprints": _footprints_step(chain), "ti_fits": _fits_step(chain),
                               "match": _match_step(chain), "table2": _report_step(chain).get("table2", {})}
    _other_terrain_step(chain)
    if chain.config.riskmaps and _has_module("gisslip.riskmap"):
        summary["riskmaps"] = _riskmaps(chain)
    if chain.config.export and _has_module("gisslip.export"):
        summary["export"] = _export_step(chain)
    _figures_drawn(chain)  # drawn while the maps rendered and the export ran (no export: joined here)
    record(chain.out, summary=summary)
    summary["update"] = _finish_update(chain)
    summary["timings_s"] = chain.steps.timings
    return summary


def _finish_update(chain: _Chain) -> dict[str, Any]:
    """The update's record (kept by :func:`gisslip.history.record_update`, which adds the drift
    test, and as run.json's ``last_update``), then run.json's ``generation``, written last: a
    reader that sees it sees every output of the update. A run that reused every step is no
    update: nothing is recorded. (A partial run, ``--only``, records none either.)"""
    from gisslip.incremental import sols_of, update_entry

    if chain.before.get("generation") and all(v == "reused" for v in chain.steps.outcomes.values()):
        chain.steps.log("  nothing changed: the run stays at generation " + str(chain.before["generation"]))
        return {}
    layers = (chain.scene.first(k, required=False) for k in ("poses", "gts_footprints", "drives"))
    sols = sols_of(*(getattr(layer, "data", None) for layer in layers))
    entry = update_entry(chain.before, read_index(chain.out), chain.steps.outcomes,
                         sols, chain.map_changes)
    from gisslip.history import UpdateRecord, load_history, record_update

    record_update(chain.out, UpdateRecord(**entry))  # adds the drift test of the new drives
    entry = load_history(chain.out)[-1].to_json_dict()
    record(chain.out, sols=sols, last_update=entry)
    record(chain.out, generation=entry["update"])
    chain.steps.log(f"  update {entry['update']}: {entry['summary']}")
    return entry


def _start_chain(scene_path: Path, out: Path, config: ChainConfig | None, selection: tuple[set[str], set[str]],
                 log: Callable[[str], None]) -> _Chain:
    """Open the scene, check the settings and the outputs, and record the run's inputs."""
    scene = Scene.open(scene_path)
    if config is None:
        config = ChainConfig.from_mapping(scene.settings, source=scene_path / MANIFEST_NAME
                                          if scene_path.is_dir() else scene_path)
    if config.tau_table is not None and scene.root is not None and not Path(config.tau_table).is_absolute():
        config = dataclasses.replace(config, tau_table=str(scene.root / config.tau_table))
    base_model = config.default_model.removesuffix("_no_resampling").removesuffix("_resampling")
    if base_model not in config.models:
        raise SchemaError(
            f"expected one of the chain's models {list(config.models)} (with _resampling or "
            f"_no_resampling), found {config.default_model!r}",
            source=scene_path,
            field="chain.default_model",
        )
    layer_files = {n: input_file(scene[n]) for n in scene
                   if scene[n].path is not None}  # a warped raster's own file, not its view
    refuse_overwrite([out / name for name in CHAIN_FILES], {f"scene layer {n}": p for n, p in layer_files.items()})
    out.mkdir(parents=True, exist_ok=True)
    warped = {n: {"source": str(lyr.source_path), "view": str(lyr.path), "resampling": lyr.resampling}
              for n, lyr in scene.layers.items() if isinstance(lyr, RasterLayer) and lyr.source_path is not None}
    record(out, scene=str(scene_path), default_model=config.default_model, config=dataclasses.asdict(config),
           warped_layers=warped)
    force, keep = selection
    tau_files = [config.tau_table] if config.tau_table and Path(config.tau_table).is_file() else []
    key_files = [key_file(scene[n]) for n in layer_files]  # a clipped view, not the whole tile under it
    views = [lyr.path for lyr in scene.layers.values() if getattr(lyr, "source_path", None) is not None]
    digests = FileDigests.of_run(out)
    scene_key = file_digest([*key_files, *views, *tau_files],
                            [step_settings(config, "footprints"),
                             sorted((n, w["resampling"]) for n, w in warped.items())], digests=digests)
    steps = _Steps(out, log, force=force, keep=keep)
    return _Chain(scene, out, config, steps, scene_key, digests, before=json.loads(json.dumps(steps.index)))


def _footprints_step(chain: _Chain) -> dict:
    """1. Footprints from poses on the DTM (the observation table says which pose saw what);
    a footprint whose observation, pose, DTM and settings are those of the last update is kept."""
    fp_path = chain.out / "footprints.gpkg"

    def run() -> dict:
        import geopandas as gpd

        from gisslip.footprint import gts_footprints
        from gisslip.incremental import ItemKeys, merge_items, row_keys
        from gisslip.vector_io import write_vector

        obs, dtm = chain.layer("gts_footprints"), chain.layer("hirise_dtm")
        poses = chain.layer("poses").data
        observed = obs.data.drop(columns="geometry")
        caught: list = []

        def cast_some(todo: np.ndarray) -> Any:
            some = observed[todo]
            with warnings.catch_warnings(record=True) as seen:
                warnings.simplefilter("always", FootprintClippedWarning)
                cast = gts_footprints(poses[poses["pose_id"].isin(some["pose_id"])], ground=dtm)
            caught.extend(seen)
            cast = cast[["pose_id", "x", "y", "z", "yaw_deg", "pitch_deg", "roll_deg", "area_m2", "clipped",
                         "sensor_x", "sensor_y", "sensor_z", "geometry"]]
            merged = gpd.GeoDataFrame(some.drop(columns=[c for c in ("area_m2", "clipped") if c in some])
                                      .merge(cast, on="pose_id", how="inner"), geometry="geometry",
                                      crs=chain.scene.crs)
            return site_conditions(merged, dtm, chain.config, source=obs.path)

        c = chain.config
        shared = file_digest([key_file(dtm), *([c.tau_table] if c.tau_table and Path(c.tau_table).is_file() else [])],
                             [c.tau, c.pressure_pa, c.mission], digests=chain.digests)
        inputs = observed.merge(poses.drop(columns="geometry", errors="ignore"), on="pose_id", how="left",
                                suffixes=("", "_pose"))
        keys, items = row_keys(inputs, shared), ItemKeys(chain.out, "footprints")
        merged, counts = merge_items(observed["footprint_id"], keys, items.load(),
                                     lambda: gpd.read_file(fp_path) if fp_path.exists() else None, "footprint_id",
                                     cast_some)
        write_vector(merged, fp_path, layer="gts_footprints")
        items.save(dict(zip(observed["footprint_id"].astype(str), keys, strict=True)))
        scene_shapes = obs.data.set_index("footprint_id").loc[merged["footprint_id"]].geometry
        moved = float(np.max(merged.geometry.hausdorff_distance(scene_shapes, align=False)))
        return {"n": len(merged), "clipped": int(merged["clipped"].sum()),
                "median_area_m2": float(merged["area_m2"].median()),
                "max_shift_vs_scene_m": round(moved, 3), "warnings": len(caught), **counts}

    return chain.steps.run("footprints", chain.scene_key, [fp_path], run)


def _fits_step(chain: _Chain) -> dict:
    """2. TI and albedo per footprint, with the paper's Fig. 2 examples; a footprint whose row
    and GTS samples are those of the last update keeps its fit."""
    fp_path = chain.out / "footprints.gpkg"
    fits_csv, fits_gpkg = chain.out / "gts_fits.csv", chain.out / "footprints_ti.gpkg"
    config, series_layer = chain.config, chain.layer("gts_series")
    settings = [config.fit_grid, config.fit_ls_rounding_deg, config.thermal_spinup]

    def run() -> dict:
        import geopandas as gpd

        from gisslip.incremental import ItemKeys, group_keys, merge_items, row_keys
        from gisslip.thermal.gts import DEFAULT_SITE_ROUNDING, fit_footprints, prepare_bins
        from gisslip.thermal.model import ThermalConfig
        from gisslip.thermal.table import TableGrid
        from gisslip.vector_io import write_csv, write_vector

        footprints, series = gpd.read_file(fp_path), series_layer.data
        rounding = {**DEFAULT_SITE_ROUNDING, "ls_deg": config.fit_ls_rounding_deg}
        dropped: dict[str, int] = {}

        def fit_some(todo: np.ndarray) -> Any:
            some = footprints[todo]
            samples = series[series["footprint_id"].isin(some["footprint_id"])]
            binned = prepare_bins(samples)
            for k, v in binned.attrs.get("dropped", {}).items():
                dropped[k] = dropped.get(k, 0) + int(v)
            with warnings.catch_warnings(record=True):
                warnings.simplefilter("always", FitWarning)
                return fit_footprints(some, samples, binned=binned, site_rounding=rounding,
                                      grid=TableGrid(n_ti=config.fit_grid[0], n_albedo=config.fit_grid[1]),
                                      config=ThermalConfig(spinup=config.thermal_spinup))

        per_footprint = group_keys(series, "footprint_id")
        inputs = footprints.assign(gts_samples=[per_footprint.get(i, "") for i in footprints["footprint_id"]])
        keys, items = row_keys(inputs, file_digest([], settings)), ItemKeys(chain.out, "ti_fits")
        items_before = items.load()
        fitted, counts = merge_items(footprints["footprint_id"], keys, items_before,
                                     lambda: gpd.read_file(fits_gpkg) if fits_gpkg.exists() else None,
                                     "footprint_id", fit_some)
        write_vector(fitted, fits_gpkg, layer="gts_footprints")
        write_csv(fitted.drop(columns="geometry"), fits_csv)
        items.save(dict(zip(footprints["footprint_id"].astype(str), keys, strict=True)))
        kept = set(footprints["footprint_id"][[k == items_before.get(str(i)) for i, k in
                                               zip(footprints["footprint_id"], keys, strict=True)]])
        _plot_fit_examples(fitted, lambda ids: prepare_bins(series[series["footprint_id"].isin(ids)]),
                           chain.out / "figures", config, kept)
        truth = {}
        if "ti_true" in fitted.columns:
            err = np.abs(fitted["ti"] / fitted["ti_true"] - 1.0)
            truth = {"within_15pct": float(np.mean(err <= 0.15)), "median_abs_rel_error": float(np.nanmedian(err))}
        return {"n": len(fitted), "n_fitted": int(np.isfinite(fitted["ti"]).sum()),
                "n_flagged": int((fitted["fit_flags"].fillna("") != "").sum()), "truth": truth,
                "dropped_samples": dropped, **counts}

    key = file_digest([fp_path, series_layer.path], step_settings(config, "ti_fits"),  # the figures' too
                      digests=chain.digests)
    summary = chain.steps.run("ti_fits", key, [fits_gpkg, fits_csv], run)
    record(chain.out, layers={"gts_footprints": {"plugin": "gts_footprints", "path": fits_gpkg.name}},
           files={"gts_fits": fits_csv.name})
    return summary


def _plot_fit_examples(fitted: pd.DataFrame, binned_of: Callable[[Any], pd.DataFrame], figs: Path,
                       config: ChainConfig, kept: Collection[Any] = ()) -> None:
    """The paper's Fig. 2: a few clean fits spread over the TI range, each with its curve
    (``binned_of(ids)``: the binned samples of those footprints). A footprint of ``kept``
    (its fit unchanged since the last update) whose figure exists keeps it; the figures of
    footprints no longer chosen are removed."""
    from gisslip.thermal.gts import plot_fit
    from gisslip.thermal.model import ThermalConfig
    from gisslip.thermal.table import SiteConditions

    ok = fitted[fitted["fit_flags"].fillna("") == ""]
    picks = np.linspace(0, len(ok) - 1, min(config.fig2_examples, len(ok))).astype(int)
    chosen = ok.sort_values("ti").iloc[picks]
    path_of = {i: figs / f"fig2_footprint_{i}.png" for i in chosen["footprint_id"]}
    for old in figs.glob("fig2_footprint_*.png") if figs.is_dir() else ():
        if old not in path_of.values():
            old.unlink()
    chosen = chosen[[not (i in kept and path_of[i].exists()) for i in chosen["footprint_id"]]]
    binned = binned_of(chosen["footprint_id"]) if len(chosen) else pd.DataFrame({"footprint_id": []})
    for _, row in chosen.iterrows():
        site = SiteConditions(lat_deg=float(row["lat_deg"]), ls_deg=float(row["ls_deg"]), tau=float(row["tau"]),
                              elevation_m=float(row["elevation_m"]))
        plot_fit(binned[binned["footprint_id"] == row["footprint_id"]], _scalar_fit(row), site,
                 footprint_id=row["footprint_id"],
                 title=f"GTS footprint {row['footprint_id']} (sol {row['sol']}): TI {row['ti']:.0f}",
                 path=path_of[row["footprint_id"]],
                 config=ThermalConfig(spinup=config.thermal_spinup))


def _match_step(chain: _Chain) -> dict:
    """3. Drives matched to the fitted footprints: the training table."""
    fits_gpkg = chain.out / "footprints_ti.gpkg"
    table_path, drives_path = chain.out / "training_table.csv", chain.out / "drives_matched.gpkg"

    def run() -> dict:
        import geopandas as gpd

        from gisslip.match import match_drives
        from gisslip.vector_io import write_csv, write_vector

        result = match_drives(chain.scene, gpd.read_file(fits_gpkg), max_distance_m=chain.config.match_distance_m)
        write_csv(result.table, table_path)
        write_vector(result.drives, drives_path, layer="drives")
        return {"n_rows": len(result.table), "n_sites": int(result.table["site"].nunique()),
                "excluded_sites": result.excluded_sites.to_dict("records"), "filtered": result.filtered}

    key = file_digest([fits_gpkg, chain.layer("drives").path], step_settings(chain.config, "match"),
                      digests=chain.digests)
    summary = chain.steps.run("match", key, [table_path, drives_path], run)
    record(chain.out, layers={"drives": {"plugin": "drives", "path": drives_path.name}},
           files={"training_table": table_path.name})
    return summary


def _report_step(chain: _Chain) -> dict:
    """4. The slip models and the paper's Table II."""
    out, table_path = chain.out, chain.out / "training_table.csv"

    from gisslip.slip.report import Figures

    def run() -> dict:
        from gisslip.slip.report import parse_model, table2_report

        table = pd.read_csv(table_path)
        result = table2_report(table, out, models=[parse_model(m) for m in chain.config.models], plots=False,
                               show_progress=True)
        chain.figures = Figures.start(table, result, out, workers=1)  # drawn while the maps render, on the other CPU
        return {"table2": json.loads((out / "table2.json").read_text()), "files": sorted(result.files)}

    key = file_digest([table_path], step_settings(chain.config, "slip_report"), digests=chain.digests)
    return chain.steps.run("slip_report", key, [out / "table2.json", out / "table2.md", *Figures.always(out)], run)


def _figures_drawn(chain: _Chain, wait: bool = True) -> None:
    """Wait for the report's figures (drawn while the maps rendered): a figure's error is the chain's;
    with ``wait`` False (a step failed) only for their workers to end."""
    figures, chain.figures = chain.figures, None
    if figures is not None:
        figures.wait() if wait else figures.close()


def _other_terrain_step(chain: _Chain) -> None:
    """Beyond the paper: a slope-only model of the other terrain, so risk maps cover every class."""
    other_model = chain.out / OTHER_TERRAIN_MODEL
    drives_layer = chain.layer("drives")

    def run() -> dict:
        from gisslip.match import SAND_CLASS
        from gisslip.slip import MixtureOfExperts

        drives = drives_layer.data
        other = drives[drives["terrain_class"] != SAND_CLASS]
        model = MixtureOfExperts(n_experts=1).fit(other["slope_deg"], other["slip_pct"])
        model.save(other_model)
        return {"n_drives": len(other), "sigma_pct": float(model.sigmas_[0])}

    chain.steps.run("other_terrain", file_digest([drives_layer.path], digests=chain.digests), [other_model], run)
    models = {p.stem: f"models/{p.name}" for p in sorted((chain.out / "models").glob("*.json"))}
    record(chain.out, models=models, files={"table2_md": "table2.md", "table2_json": "table2.json"})


def _export_step(chain: _Chain) -> dict:
    """6. The GeoPackage of the whole run."""
    out = chain.out
    from gisslip.export.tables import DEFAULT_GPKG_NAME

    gpkg = out / DEFAULT_GPKG_NAME

    def run() -> dict:
        from gisslip.export.update import update_run_export

        # only the tables whose inputs changed, in place; the scene as the chain opened it (not opened again)
        done = update_run_export(out, gpkg, digests=chain.digests, input_scene=chain.scene)
        return {"path": str(gpkg), "bytes": gpkg.stat().st_size, "mode": done.mode,
                "replaced": len(done.replaced), "kept": len(done.kept)}

    key = file_digest([p for p in out.glob("*") if p.suffix in (".gpkg", ".tif", ".csv", ".json") and
                       p.name not in (gpkg.name, RUN_INDEX)], digests=chain.digests)
    summary = chain.steps.run("export", key, [gpkg], run)
    record(out, files={"geopackage": gpkg.name})
    from gisslip.export.stac import STAC_DIR, write_stac

    # the run's STAC catalog, of every product (not cached: it lists what the folder holds), the figures drawn
    _figures_drawn(chain)
    write_stac(out, digests=chain.digests, input_scene=chain.scene)
    record(out, files={"stac_catalog": f"{STAC_DIR}/catalog.json"})
    return summary


#: The run's slope-only model of the terrain other than sand (beyond the paper).
OTHER_TERRAIN_MODEL = "models/other_terrain_single.json"


def other_class_models(classes: Any, model: Any) -> dict[int, Any] | None:
    """``class_models`` of the run's risk maps: the other-terrain model for every class but sand.

    None without a class layer or without the model (a path that does not exist).
    """
    from gisslip.match import SAND_CLASS

    if classes is None or model is None or (isinstance(model, (str, Path)) and not Path(model).exists()):
        return None
    return {c.value: model for c in classes.style.categories if c.value != SAND_CLASS}


def _riskmaps(chain: _Chain) -> dict:
    """Risk maps: the THEMIS-gated model over the whole DTM (worst heading and each heading,
    in one pass over the DTM), and the GTS-gated model near the GTS footprints (worst
    heading). The two TI scales differ (orbital TI reads 400-480 where the GTS reads
    20-150), so each model takes its own TI."""
    from gisslip import riskmap
    from gisslip.incremental import ItemKeys, changed_bounds, footprint_state, kept_old, map_change

    out, config, steps = chain.out, chain.config, chain.steps
    dtm, themis = chain.layer("hirise_dtm"), chain.scene.first("themis_ti", required=False)
    classes = chain.scene.first("terrain_classes", required=False)
    headings = ["worst", *config.headings_deg]
    other = out / OTHER_TERRAIN_MODEL
    other_classes = other_class_models(classes, other)
    themis_models = [m for m in config.models if m.endswith("_themis")]
    # the default map (the GTS-gated one, which the viewer opens with) first: an update has it soonest
    jobs: list[tuple[str, str, Any, list, Path]] = [("riskmap_gts", config.default_model, out / "footprints_ti.gpkg",
                                                     ["worst"], out / "riskmap_gts_worst.tif")]
    if themis_models and themis is not None:
        jobs.append(("riskmaps_themis", f"{themis_models[0]}_resampling", themis.path, headings,
                     out / "riskmap.tif"))
    written: dict[str, dict] = {}
    for step_name, model_name, ti_source, hs, output in jobs:
        model_path = out / "models" / f"{model_name}.json"
        expected = riskmap.output_paths(output, hs)
        class_files = [classes.path, other] if classes is not None and other_classes else []
        # the GTS map's footprints are keyed apart (below: the key's prefix says when a partial update will do)
        ti_key = [] if step_name == "riskmap_gts" else [ti_source]
        key = file_digest([model_path, dtm.path, *class_files, *ti_key],
                          [hs, [b[0] for b in riskmap.BANDS], step_settings(config, step_name)], digests=chain.digests)
        update, footprints = None, None
        if step_name == "riskmap_gts":
            footprints, items = footprint_state(ti_source), ItemKeys(out, step_name)
            done = steps.index.get("steps", {}).get(step_name, {})
            before = items.load()  # none: the map's footprints are not known (a kill mid-render), render all
            if before and str(done.get("key", "")).startswith(key + "-") and all(p.exists() for p in expected):
                update = riskmap.Update(tuple(expected), changed_bounds(before, footprints,
                                                                       config.footprint_max_distance_m + max(dtm.res)))
            key += "-" + file_digest([ti_source], digests=chain.digests)

        def step(model_path=model_path, ti_source=ti_source, hs=hs, output=output, update=update,
                 footprints=footprints, expected=expected):
            if footprints is not None:  # no keys while the map is replaced: a kill here leaves none
                ItemKeys(out, "riskmap_gts").path.unlink(missing_ok=True)
            with kept_old(expected) as old:
                result = riskmap.render(model_path, dtm.path, ti_source, output=output,
                                    classes=classes.path if classes else None, heading=hs if len(hs) > 1 else hs[0],
                                    limit_pct=config.slip_limit_pct,
                                    footprint_max_distance_m=config.footprint_max_distance_m,
                                    class_models=other_classes, update=update, uncertainty=config.uncertainty,
                                    dtm_vertical_precision_m=config.dtm_vertical_precision_m,
                                    ti_rel_error=config.themis_ti_error)
                for path, was in zip(expected, old, strict=True):
                    chain.map_changes[path.stem.replace("riskmap", "slip_risk")] = map_change(was, path)
            if footprints is not None:
                ItemKeys(out, "riskmap_gts").save(footprints)
            return {"model": model_path.stem, "seconds": result.seconds,
                    "flag_counts": {str(k): v for k, v in result.flag_counts.items()}}

        steps.run(step_name, key, expected, step)
        for path in expected:
            written[path.stem.replace("riskmap", "slip_risk")] = {"plugin": "slip_risk", "path": path.name}
    record(out, layers=written)
    return {k: v["path"] for k, v in written.items()}


def _scalar_fit(row: pd.Series):
    """The TIFit of one fitted footprint row (the columns fit_footprints writes)."""
    from gisslip.thermal.fit import TIFit

    return TIFit(ti=float(row["ti"]), albedo=float(row["albedo"]), ti_low=float(row["ti_low"]),
                 ti_high=float(row["ti_high"]), rms_k=float(row["rms_k"]), n_bins=int(row["n_bins"]),
                 n_windows=int(row["n_windows"]), chi2=float("nan"), flags=str(row["fit_flags"] or ""))


def _has_module(name: str) -> bool:
    import importlib.util

    return importlib.util.find_spec(name) is not None
