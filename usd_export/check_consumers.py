"""``make check-consumers``: does a digital-twin tool open our stage? Imports
``scene.usdc`` into headless Blender (``bpy`` from PyPI in a separate venv, ~370 MB, not
part of ``make test``) and checks plane, bolt and point counts, bolt names, metric
properties and bolt transforms against what ``read_stage`` says the stage holds.

usage: python -m usd_export.check_consumers [SCENE.usdc] [--venv .venv-blender]
Without SCENE a synthetic result (usd_export.sample) is written to a temporary folder.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

BPY_REQUIREMENT = "bpy==4.5.*"
PROBE = Path(__file__).with_name("_blender_probe.py")


def ensure_venv(venv: Path) -> Path:
    """The venv's python with bpy importable (created and installed when missing)."""
    py = venv / "bin" / "python"
    if py.exists() and subprocess.run([py, "-c", "import bpy"], capture_output=True).returncode == 0:
        return py
    print(f"creating {venv} with {BPY_REQUIREMENT} (downloads ~370 MB once)", flush=True)
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    subprocess.run([py, "-m", "pip", "install", "-q", BPY_REQUIREMENT], check=True)
    return py


def expectations(scene: Path) -> dict:
    """What Blender must show for ``scene``: names, counts, metrics and transforms."""
    from pxr import Usd

    from usd_export import read_stage, schema
    from usd_export.geometry import bolt_bar

    r = read_stage(scene)
    stage = Usd.Stage.Open(str(scene))
    offset = np.asarray(stage.GetPrimAtPath(schema.WORLD).GetAttribute(schema.NS + "frameOffset").Get())
    default_len = r.assessment.bolt_length_m if r.assessment else 2.4
    active = [b for b in r.bolts or [] if b.status != "removed"]
    scalar = [f for f in schema.BOLT_FIELDS if not f.kind.endswith("[]")]
    exp = {"planes": sorted(schema.plane_name(p.id) for p in r.planes or []),
           "bolts": [schema.bolt_name(b.id) for b in active],
           "points": 0 if r.points is None else len(r.points),
           "set_id_counts": {}, "bolt_props": {}, "bolt_translate": {}, "bolt_direction": {}, "bolt_height": {},
           "plane_props": {}}
    if r.points is not None:
        ids, counts = np.unique(r.points.set_id, return_counts=True)
        exp["set_id_counts"] = {str(int(i)): int(c) for i, c in zip(ids, counts)}
    for b in active:
        name = schema.bolt_name(b.id)
        exp["bolt_props"][name] = {f.name: getattr(b, f.field) for f in scalar if getattr(b, f.field) is not None}
        bar = bolt_bar(b, default_len)
        exp["bolt_translate"][name] = (bar.mid - offset).tolist()
        exp["bolt_direction"][name] = bar.direction.tolist()
        exp["bolt_height"][name] = bar.length
    for p in r.planes or []:
        exp["plane_props"][schema.plane_name(p.id)] = {
            f.name: getattr(p, f.field) for f in schema.PLANE_FIELDS}
    return exp


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m usd_export.check_consumers", description=__doc__.split("\n\n")[0])
    ap.add_argument("scene", nargs="?", help="scene.usdc to check (default: a synthetic one)")
    ap.add_argument("--venv", default=".venv-blender", help="venv for bpy (default .venv-blender)")
    args = ap.parse_args(argv)
    py = ensure_venv(Path(args.venv))
    with tempfile.TemporaryDirectory(prefix="rs-consumers-") as d:
        if args.scene:
            scene = Path(args.scene)
        else:
            from usd_export import write_stage
            from usd_export.sample import sample_result

            scene = Path(d) / "scene.usdc"
            r = sample_result(n_points=20_000, n_planes=40, n_bolts=25, seed=7)
            write_stage(r, scene)
            print(f"synthetic result: {len(r.points)} points, {len(r.planes)} planes, {len(r.bolts)} bolts "
                  f"at mine-grid offset {r.input.frame_offset}")
        exp = Path(d) / "expected.json"
        exp.write_text(json.dumps(expectations(scene)))
        print(f"importing {scene} into headless Blender ({py})", flush=True)
        return subprocess.run([py, str(PROBE), str(scene), str(exp)]).returncode


if __name__ == "__main__":
    sys.exit(main())
