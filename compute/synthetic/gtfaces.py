"""Ground-truth faces and sets from the labelled rock mesh.

A face is one connected patch of triangles that lie on the same joint; a joint exposed in
two separate places gives two faces. Face ids are the ``plane_id`` labels of the points.
"""
from __future__ import annotations

import numpy as np

from compute.model import GTFace, GTSet
from compute.orientation import normal_to_dip_dd, orientation_tensor_mean, upward
from compute.synthetic.joints import JointPlanes
from compute.synthetic.mesh import triangle_areas


def face_components(vertices: np.ndarray, triangles: np.ndarray, joint: np.ndarray) -> np.ndarray:
    """Per triangle face id (T,) int32 (-1 where joint == -1); ids ordered by first triangle."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    sel = np.flatnonzero(joint >= 0)
    out = np.full(len(triangles), -1, np.int32)
    if not len(sel):
        return out
    nv = len(vertices)
    keys = joint[sel, None].astype(np.int64) * nv + triangles[sel]  # (n,3) node per vertex+joint
    uniq, inv = np.unique(keys.ravel(), return_inverse=True)
    inv = inv.reshape(-1, 3)
    rows = np.concatenate([inv[:, 0], inv[:, 1]])
    cols = np.concatenate([inv[:, 1], inv[:, 2]])
    g = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(len(uniq), len(uniq)))
    _, lab = connected_components(g, directed=False)
    comp = lab[inv[:, 0]]
    _, first = np.unique(comp, return_index=True)
    order = np.argsort(first)  # components numbered by their first triangle: deterministic
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    out[sel] = rank[comp]  # every component holds a triangle, so labels are 0..n-1
    return out


def build_faces(vertices, triangles, face_id, joint, planes: JointPlanes) -> list[GTFace]:
    """GTFace per face id: exposed area, area-weighted centroid, joint normal, extent."""
    sel = np.flatnonzero(face_id >= 0)
    if not len(sel):
        return []
    area = triangle_areas(vertices, triangles[sel])
    cen = vertices[triangles[sel]].mean(axis=1)
    fid = face_id[sel]
    order = np.argsort(fid, kind="stable")
    fid, area, cen, tsel = fid[order], area[order], cen[order], sel[order]
    bounds = np.flatnonzero(np.diff(fid)) + 1
    starts = np.concatenate([[0], bounds])
    ends = np.concatenate([bounds, [len(fid)]])
    faces = []
    lnorm, lset = planes.layer_normal(), planes.layer_set()
    for a, b in zip(starts, ends):
        j = int(joint[tsel[a]])
        n = upward(lnorm[j])
        w = area[a:b]
        c = (cen[a:b] * w[:, None]).sum(0) / w.sum()
        pts = vertices[np.unique(triangles[tsel[a:b]])] - c
        pts = pts - np.outer(pts @ n, n)
        if len(pts) >= 3:
            _, _, vt = np.linalg.svd(pts, full_matrices=False)
            proj = pts @ vt[:2].T
            extent = float((proj.max(0) - proj.min(0)).max())
        else:
            extent = 0.0
        faces.append(GTFace(id=int(fid[a]), set_id=int(lset[j]), centroid=c.tolist(),
                            normal=n.tolist(), area_m2=float(w.sum()), extent_m=extent))
    return faces


def faces_mean(faces) -> np.ndarray | None:
    """Area-weighted orientation-tensor mean (3,) upward of GT faces (``normal``, ``area_m2``);
    None for no face. The sampled orientation of a set (``build_sets``); ``score`` takes it
    over the faces the scanner hit too."""
    if not faces:
        return None
    return orientation_tensor_mean(np.array([f.normal for f in faces], dtype=np.float64),
                                   np.array([f.area_m2 for f in faces], dtype=np.float64))


def build_sets(fabric, faces: list[GTFace]) -> list[GTSet]:
    """Set orientation actually sampled: area-weighted orientation-tensor mean of its faces."""
    out = []
    for k, spec in enumerate(fabric):
        m = faces_mean([f for f in faces if f.set_id == k])
        if m is None:
            from compute.orientation import dip_dd_to_normal

            m = dip_dd_to_normal(spec.dip_deg, spec.dip_direction_deg)
        dip, dd = normal_to_dip_dd(m)
        out.append(GTSet(id=k, dip_deg=float(dip), dip_direction_deg=float(dd), normal=m.tolist(),
                         kappa=spec.kappa, spacing_m=spec.spacing_m,
                         persistence_m=spec.persistence_m, nominal_dip_deg=spec.dip_deg,
                         nominal_dip_direction_deg=spec.dip_direction_deg))
    return out
