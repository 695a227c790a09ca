"""``rocksupport run SCAN -o OUT``: the whole pipeline on one scan, with a progress display."""
from __future__ import annotations

import argparse

# stages owned by later modules: run only when their module and function exist
OPTIONAL = ("bolts", "assessment", "reports", "usd")


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("scan", help="scan file (PLY, PCD, XYZ/TXT, LAS/LAZ, E57)")
    p.add_argument("-o", "--out", required=True, help="output folder (results.json, points.ply, ...)")
    p.add_argument("--config", help="options JSON: {stage: {option: value}} (see compute/config.py)")
    p.add_argument("--no-bolts", action="store_true", help="skip bolt detection and the assessment")
    p.add_argument("--no-floor", action="store_true", help="skip floor removal")
    p.add_argument("--stop-after", metavar="STAGE", help="stop after this stage (e.g. joint_planes)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress display")


def available(target: str) -> bool:
    """Whether a stage's 'module:function' exists (imports the module to find out)."""
    import importlib
    import importlib.util

    mod, fn = target.split(":")
    try:
        if importlib.util.find_spec(mod) is None:
            return False
        return hasattr(importlib.import_module(mod), fn)
    except ImportError:
        return False


def read_config(path: str | None):
    """PipelineConfig from an options JSON file {stage: {option: value}} (None: the
    defaults); an InputError names an unreadable file, a non-object or a bad option.
    Shared by ``rocksupport run --config`` and the bolt tools (evaluate, verify)."""
    import json
    from pathlib import Path

    from compute.errors import InputError
    from compute.pipeline import config_from_dict

    opts = {}
    if path:
        try:
            opts = json.loads(Path(path).read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
            raise InputError(f"--config {path}: cannot read options ({e})") from None
        if not isinstance(opts, dict):
            raise InputError(f"--config {path}: expected a JSON object {{stage: {{option: value}}}}")
    try:
        return config_from_dict(opts)
    except InputError as e:
        raise InputError(f"--config {path}: {e}") from None


def build_config(args):
    from compute.pipeline import STAGES

    cfg = read_config(args.config)
    notes = []
    if args.no_bolts:
        cfg.bolts.enabled = cfg.assessment.enabled = False
    if args.no_floor:
        cfg.floor.enabled = False
    for _, _, cfg_name in STAGES:  # validate the stages that will run
        sub = getattr(cfg, cfg_name)
        if getattr(sub, "enabled", True) and hasattr(sub, "validate"):
            sub.validate()
    for name, target, cfg_name in STAGES:
        sub = getattr(cfg, cfg_name)
        if name in OPTIONAL and getattr(sub, "enabled", True) and not available(target):
            sub.enabled = False
            notes.append(f"stage {name} is not available yet ({target}); skipped")
    return cfg, notes


class _Progress:
    """A tqdm bar over the stages; the fraction inside a stage moves it smoothly."""

    def __init__(self, stages: list[str], quiet: bool):
        self.stages, self.bar = stages, None
        if not quiet:
            from tqdm import tqdm

            self.bar = tqdm(total=len(stages), unit="stage", bar_format=
                            "{l_bar}{bar}| {n:.1f}/{total} [{elapsed}<{remaining}] {postfix}")

    def __call__(self, stage: str, fraction: float, msg: str) -> None:
        if self.bar is None:
            return
        i = self.stages.index(stage) if stage in self.stages else 0
        self.bar.n = min(len(self.stages), i + max(0.0, min(1.0, fraction)))
        self.bar.set_description(stage)
        self.bar.set_postfix_str(msg[:60], refresh=False)
        self.bar.refresh()

    def close(self):
        if self.bar is not None:
            self.bar.close()


def main(args) -> int:
    from pathlib import Path

    from compute.pipeline import STAGES, run_pipeline

    cfg, notes = build_config(args)
    for n in notes:
        print(f"rocksupport run: {n}")
    names = [n for n, _, c in STAGES if getattr(getattr(cfg, c), "enabled", True)]
    if args.stop_after:
        if args.stop_after not in names:
            from compute.errors import InputError

            raise InputError(f"--stop-after {args.stop_after!r}: not one of {', '.join(names)}")
        names = names[: names.index(args.stop_after) + 1]
    bar = _Progress(names, args.quiet)
    try:
        result, _ = run_pipeline(args.scan, args.out, cfg, progress=bar, stop_after=args.stop_after)
    finally:
        bar.close()
    out = Path(args.out)
    print(f"scan: {args.scan}  ({result.input.points_raw:,} raw -> {result.input.points_processed or 0:,} processed points)")
    if result.sets is not None:
        print(f"joint sets: {len(result.sets)}")
        for s in result.sets:
            k = "-" if s.plane_fisher_k is None else f"{s.plane_fisher_k:.0f}"
            a95 = "-" if s.plane_alpha95_deg is None else f"{s.plane_alpha95_deg:.1f}"
            print(f"  set {s.id}: {s.dip_deg:5.1f}/{s.dip_direction_deg:05.1f}  K={k} a95={a95} (from planes)  "
                  f"planes={s.plane_count}  points={s.point_count:,}")
    if result.planes is not None:
        print(f"joint planes: {len(result.planes)}")
    if result.bolts is not None:
        print(f"bolts: {len(result.bolts)}")
    for m in result.messages:
        print(f"note: {m}")
    print("timings (s): " + ", ".join(f"{k} {v:.2f}" for k, v in result.timings_s.items()))
    if (out / "results.json").exists():
        print(f"outputs in {out}/: " + ", ".join(sorted(p.name for p in out.iterdir() if not p.name.startswith("."))))
    return 0
