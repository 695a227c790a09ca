"""Runs INSIDE the Blender venv (``bpy`` only; no RockSupport imports): import a stage
headless with ``bpy.ops.wm.usd_import`` and compare what Blender made of it with the
expectations written by ``usd_export.check_consumers``. Prints one line per check and
exits 1 if any failed.

usage: python _blender_probe.py SCENE.usdc EXPECTED.json
"""
import json
import math
import sys
import time

import bpy


def main(scene: str, expected_path: str) -> int:
    exp = json.load(open(expected_path))
    bpy.ops.wm.read_factory_settings(use_empty=True)
    t0 = time.perf_counter()
    res = bpy.ops.wm.usd_import(filepath=scene, attr_import_mode="ALL", import_points=True, import_shapes=True)
    print(f"blender {bpy.app.version_string}: usd_import {res} in {time.perf_counter() - t0:.2f} s")
    objs = bpy.data.objects
    failures = []

    def check(ok: bool, what: str) -> None:
        print(("ok   " if ok else "FAIL ") + what)
        if not ok:
            failures.append(what)

    planes = sorted(o.name for o in objs if o.name.startswith("Plane_") and o.type == "MESH")
    bolts = sorted(o.name for o in objs if o.name.startswith("Bolt_") and o.type == "MESH")
    check(planes == exp["planes"], f"plane meshes: {len(planes)} (expected {len(exp['planes'])}), names kept")
    check(bolts == sorted(exp["bolts"]), f"bolt meshes: {len(bolts)} (expected {len(exp['bolts'])}), names kept")
    scan = objs.get("Scan")
    n = len(scan.data.points) if scan is not None and scan.type == "POINTCLOUD" else -1
    check(n == exp["points"], f"scan point cloud: {n} points (expected {exp['points']})")
    if scan is not None and n > 0:
        names = {a.name for a in scan.data.attributes}
        check({"setId", "planeId", "boltId"} <= names, f"point attributes setId/planeId/boltId present ({sorted(names)})")
        counts = {}
        for v in scan.data.attributes["setId"].data:
            counts[str(v.value)] = counts.get(str(v.value), 0) + 1
        check(counts == exp["set_id_counts"], "per-point setId values survive (counts per set)")

    def same(a, b) -> bool:
        if isinstance(b, list):
            a = list(a)
            return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
        if isinstance(b, float):
            return math.isclose(float(a), b, rel_tol=1e-12, abs_tol=1e-12)
        return a == b

    bad_props, bad_xf = [], []
    for name, want in exp["bolt_props"].items():
        o = objs.get(name)
        if o is None:
            continue
        for k, v in want.items():
            if k not in o.data.keys() or not same(o.data[k], v):
                bad_props.append(f"{name}.{k}")
        m = o.matrix_world
        t = exp["bolt_translate"][name]
        z_axis = [m[0][2], m[1][2], m[2][2]]
        d = exp["bolt_direction"][name]
        zs = [v.co.z for v in o.data.vertices]
        if (math.dist([m[0][3], m[1][3], m[2][3]], t) > 1e-3 or sum(a * b for a, b in zip(z_axis, d)) < 1 - 1e-6
                or abs(max(zs) - min(zs) - exp["bolt_height"][name]) > 1e-3):
            bad_xf.append(name)
    n_props = sum(len(v) for v in exp["bolt_props"].values())
    check(not bad_props, f"bolt metric properties survive: {n_props - len(bad_props)}/{n_props} {bad_props[:5]}")
    check(not bad_xf, f"bolt transforms (midpoint within 1 mm, axis, bar length): {len(bolts) - len(bad_xf)}/{len(bolts)} {bad_xf[:5]}")
    bad_planes = [name for name, want in exp["plane_props"].items()
                  if objs.get(name) is None or any(not same(objs[name].data.get(k), v) for k, v in want.items())]
    check(not bad_planes, f"plane metric properties survive: {len(exp['plane_props']) - len(bad_planes)}/{len(exp['plane_props'])}")
    print("check-consumers (blender):", "PASSED" if not failures else f"FAILED {len(failures)} checks")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[-2], sys.argv[-1]))
