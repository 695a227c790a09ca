"""A paper-sized stand-in result for viewer timings while no pipeline result of a paper
scan exists: the scan thinned by the viewer's LOD to <= 700 k points, the simulator's sets,
its 196 largest joint faces as square planes (the paper's plane count) and its ground-truth
bolts, written as results.json + points.ply (no USD stage).

    python -m viewer.proxy SIM_DIR OUT_DIR --template RESULT_DIR   (e.g. data/sim_paper_s201)

``--template``: any result folder, whose input block is reused.
"""
from __future__ import annotations

import dataclasses
import json
import pathlib
import time

import numpy as np

from compute.io import read_points
from compute.model import JointSet, Plane, PointCloud
from compute.orientation import normal_to_dip_dd, unit, upward

from .loader import load_result
from .lod import lod_indices
from .shots import gt_bolts


def main(src: str, out: str, template: str) -> None:
    t = time.time()
    xyz = read_points(f"{src}/scan.ply")[0]
    print("read", len(xyz), time.time() - t, flush=True)
    idx, vox = lod_indices(xyz, 700_000)
    xyz = xyz[idx]
    print("thinned", len(xyz), vox, time.time() - t, flush=True)
    g = json.load(open(f"{src}/gt.json"))
    sets = [JointSet(id=s["id"], dip_deg=s["dip_deg"], dip_direction_deg=s["dip_direction_deg"], normal=list(upward(np.array(s["normal"]))),
                     fisher_k=float(s["kappa"]), alpha95_deg=2.0, point_count=0) for s in g["sets"]]
    faces = sorted(g["faces"], key=lambda f: -f["area_m2"])[:196]
    planes = []
    for k, f in enumerate(faces):
        n = upward(unit(np.array(f["normal"])))
        a = unit(np.cross(n, [0, 0, 1.0]) if abs(n[2]) < 0.99 else np.cross(n, [1.0, 0, 0]))
        b = np.cross(n, a)
        h = 0.5 * np.sqrt(f["area_m2"])
        c = np.array(f["centroid"])
        outline = [list(c + h * (sa * a + sb * b)) for sa, sb in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
        dip, dd = normal_to_dip_dd(n)
        planes.append(Plane(id=k, set_id=f["set_id"], centroid=list(c), normal=list(n), dip_deg=float(dip),
                            dip_direction_deg=float(dd), point_count=0, area_m2=float(f["area_m2"]), outline=outline))
    for s in sets:
        s.plane_count = sum(p.set_id == s.id for p in planes)
    tmpl = load_result(template)
    n = len(xyz)
    m1 = np.full(n, -1, np.int32)
    pts = PointCloud(xyz=xyz, set_id=m1.copy(), plane_id=m1.copy(), bolt_id=m1.copy())
    r = dataclasses.replace(tmpl, sets=sets, planes=planes, bolts=gt_bolts(f"{src}/gt.json"), assessment=None, points=pts)
    pathlib.Path(out).mkdir(parents=True, exist_ok=True)
    r.save(f"{out}/results.json"); pts.save(f"{out}/points.ply")
    print("saved", out, len(sets), len(planes), len(r.bolts), time.time() - t)


if __name__ == "__main__":
    import argparse
    ap = argparse.ArgumentParser()
    ap.add_argument("sim")
    ap.add_argument("out")
    ap.add_argument("--template", required=True, help="any result folder (its input block is reused)")
    a = ap.parse_args()
    main(a.sim, a.out, a.template)
