"""The pipeline as a list of small stages (PDAL style), each with a typed config.

``run_pipeline(scan, out_dir, config, progress, cancel)`` is the one entry point used by
the CLI (``rocksupport run``), the gRPC service workers and the benchmark. Every stage is
a function ``stage(ctx: Context, cfg) -> None`` that reads and fills fields of ``Context``
and the ``Result`` in it; its wall time lands in ``result.timings_s[name]``.

Coordinates inside ``Context`` are in the *local frame* (input minus ``ctx.offset``);
stages that write results convert back with ``ctx.to_input_frame``.
"""
from __future__ import annotations

import dataclasses
import importlib
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from compute.errors import Cancelled
from compute.model import InputInfo, Result

ProgressFn = Callable[[str, float, str], None]  # (stage, fraction 0..1, message)


@dataclass
class Context:
    """Working state shared by the stages. Arrays: N = processed points, M = cleaned raw."""

    scan_path: Path
    out_dir: Path | None
    progress: ProgressFn
    cancel: Callable[[], bool]
    offset: np.ndarray = field(default_factory=lambda: np.zeros(3))  # (3,) float64, input = local + offset
    fmt: str | None = None
    raw_xyz: np.ndarray | None = None  # (R, 3) float64 local, as read
    raw_intensity: np.ndarray | None = None  # (R,) float32 or None
    clean_xyz: np.ndarray | None = None  # (M, 3) full-resolution cloud after outlier removal
    clean_intensity: np.ndarray | None = None
    outlier_xyz: np.ndarray | None = None  # (O, 3) local: the raw points outlier removal dropped (bolt prefilter)
    xyz: np.ndarray | None = None  # (N, 3) processed cloud (voxelised, floor removed)
    intensity: np.ndarray | None = None  # (N,)
    floor_xyz: np.ndarray | None = None  # (F, 3) points classified as floor
    spacing: float | None = None  # point spacing PS, m
    radius: float | None = None  # support radius r, m
    eigenvalues: np.ndarray | None = None  # (N, 3) l1 >= l2 >= l3
    normals: np.ndarray | None = None  # (N, 3) unit, eigenvector of l3, upward
    planarity: np.ndarray | None = None  # (N,)
    curvature: np.ndarray | None = None  # (N,)
    linearity: np.ndarray | None = None  # (N,)
    set_id: np.ndarray | None = None  # (N,) int32, -1 none
    plane_id: np.ndarray | None = None  # (N,) int32, -1 none
    bolt_id: np.ndarray | None = None  # (N,) int32, -1 none
    result: Result | None = None
    extra: dict[str, Any] = field(default_factory=dict)  # stage-private data passed along

    def to_input_frame(self, p: np.ndarray) -> np.ndarray:
        """Local (..., 3) -> input frame (float64)."""
        return np.asarray(p, dtype=np.float64) + self.offset

    def check_cancel(self) -> None:
        if self.cancel():
            raise Cancelled("job cancelled")


# (name, "module:function", config field name on PipelineConfig)
STAGES: list[tuple[str, str, str]] = [
    ("read", "compute.io:read_stage", "read"),
    ("outliers", "compute.preprocess:outlier_stage", "outliers"),
    ("voxel", "compute.preprocess:voxel_stage", "voxel"),
    ("floor", "compute.preprocess:floor_stage", "floor"),
    ("spacing", "compute.preprocess:spacing_stage", "spacing"),
    ("features", "compute.features:features_stage", "features"),
    ("joint_sets", "compute.joints:sets_stage", "joint_sets"),
    ("joint_planes", "compute.joints:planes_stage", "joint_planes"),
    ("bolts", "compute.bolts:bolts_stage", "bolts"),
    ("assessment", "compute.assessment:assessment_stage", "assessment"),
    ("write", "compute.outputs:write_stage", "write"),
    ("reports", "compute.report:reports_stage", "reports"),
    ("usd", "usd_export:export_stage", "usd"),
]


def _resolve(target: str) -> Callable:
    mod, fn = target.split(":")
    return getattr(importlib.import_module(mod), fn)


def default_config():
    """The full pipeline config (one dataclass per stage, the paper's defaults)."""
    from compute.config import PipelineConfig

    return PipelineConfig()


# modules a later stage imports that take seconds to import (fast_hdbscan pulls in sklearn
# and scipy.stats, ~3 s here): imported in a background thread while the read stage, which
# is file I/O on one core, runs (stage config field -> module)
PREFETCH = {"joint_sets": "fast_hdbscan"}


def _prefetch_imports(cfg):
    """Start importing ``PREFETCH``'s modules of the enabled stages in a daemon thread ->
    the thread (None: nothing to import); an import error is left to the stage that needs
    the module. ``run_pipeline`` joins it before that stage, so the imports are done
    before anything forks (the joint-plane workers)."""
    import threading

    names = [m for stage, m in PREFETCH.items() if getattr(getattr(cfg, stage, None), "enabled", True)]

    def work():
        for m in names:
            try:
                importlib.import_module(m)
            except Exception:  # the stage reports it
                pass

    if not names:
        return None
    t = threading.Thread(target=work, name="rocksupport-prefetch", daemon=True)
    t.start()
    return t


def run_pipeline(
    scan: str | Path,
    out_dir: str | Path | None,
    config=None,
    progress: ProgressFn | None = None,
    cancel: Callable[[], bool] | None = None,
    stop_after: str | None = None,
) -> tuple[Result, Context]:
    """Run every stage on ``scan``; write outputs into ``out_dir`` (None: write nothing)."""
    cfg = config if config is not None else default_config()
    if out_dir is not None and Path(out_dir).exists() and not Path(out_dir).is_dir():
        from compute.errors import InputError

        raise InputError(f"output folder {out_dir}: exists and is not a folder")
    names = [n for n, _, _ in STAGES]
    if getattr(cfg.bolts, "enabled", True) and stop_after not in names[:names.index("bolts")]:
        from compute.bolts.stage import check_models

        check_models(cfg.bolts, load=False)  # a mistyped weights path fails now, not minutes later
    ctx = Context(
        scan_path=Path(scan),
        out_dir=None if out_dir is None else Path(out_dir),
        progress=progress or (lambda s, f, m: None),
        cancel=cancel or (lambda: False),
    )
    ctx.result = Result(input=InputInfo(path=str(scan), points_raw=0))
    prefetch = _prefetch_imports(cfg)
    t_all = time.perf_counter()
    for name, target, cfg_name in STAGES:
        stage_cfg = getattr(cfg, cfg_name, None)
        if stage_cfg is not None and getattr(stage_cfg, "enabled", True) is False:
            continue
        if out_dir is None and name in ("write", "reports", "usd"):
            continue
        ctx.check_cancel()
        ctx.progress(name, 0.0, "start")
        t0 = time.perf_counter()
        if prefetch is not None and name in PREFETCH:
            prefetch.join()
        _resolve(target)(ctx, stage_cfg)
        ctx.result.timings_s[name] = round(time.perf_counter() - t0, 4)
        ctx.progress(name, 1.0, "done")
        if name == stop_after:
            break
    ctx.result.timings_s["total"] = round(time.perf_counter() - t_all, 4)
    if ctx.out_dir is not None and "write" in ctx.result.timings_s:
        # re-save so results.json carries the final timings (reports/usd ran after write)
        ctx.result.save(ctx.out_dir / "results.json")
    return ctx.result, ctx


def config_from_dict(d: dict):
    """PipelineConfig from a nested dict {stage: {field: value}}; unknown keys are errors."""
    from compute.config import PipelineConfig, typed_option
    from compute.errors import InputError

    cfg = PipelineConfig()
    stages = {f.name for f in dataclasses.fields(cfg)}
    for stage, values in (d or {}).items():
        if stage not in stages:  # not hasattr: 'validate' or '__class__' is no stage
            raise InputError(f"options: unknown stage {stage!r}")
        if not isinstance(values, dict):
            raise InputError(f"options: {stage} must be an object {{option: value}}, not {values!r}")
        sub = getattr(cfg, stage)
        names = {f.name: f for f in dataclasses.fields(sub)}
        for k, v in values.items():
            if k not in names:
                raise InputError(f"options: unknown option {stage}.{k}")
            setattr(sub, k, typed_option(f"{stage}.{k}", names[k].type, v))
        if hasattr(sub, "validate"):
            sub.validate()
    return cfg
