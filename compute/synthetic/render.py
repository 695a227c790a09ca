"""Pictures of a simulated scan: a z-buffered pinhole view from inside the drive.

``python -m compute.synthetic.render SIM_DIR OUT.png [--by class|intensity]`` reads scan.ply,
labels.ply and gt.json and splats every point into a perspective camera placed on the drive
axis, looking along the trend (nearest point per pixel wins), like a scanner's own view.
matplotlib is imported lazily (only for the PNG and the legend).
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

CLASS_RGB = {"rock": (0.62, 0.58, 0.52), "floor": (0.45, 0.36, 0.26), "shotcrete": (0.80, 0.80, 0.86),
             "bolt": (1.0, 0.05, 0.05), "plate_nut": (1.0, 0.75, 0.0), "distractor": (0.1, 0.55, 1.0),
             "face": (0.45, 0.62, 0.45)}


def splat(xyz, cam, look, up, f_px, size, radius: int = 1, near: float = 0.3):
    """Project points (N,3) into a pinhole camera -> (pixel index (M,), point index (M,)) of the
    nearest point per pixel (a ``radius``-pixel square splat). ``size`` = (height, width)."""
    h, w = size
    fwd = look / np.linalg.norm(look)
    right = np.cross(fwd, up)
    right /= np.linalg.norm(right)
    cup = np.cross(right, fwd)
    q = xyz - cam
    zc = q @ fwd
    ok = zc > near
    idx = np.flatnonzero(ok)
    zc = zc[ok]
    u = (q[ok] @ right) / zc * f_px + w / 2
    v = -(q[ok] @ cup) / zc * f_px + h / 2
    best = np.full(h * w, np.inf)
    owner = np.full(h * w, -1, np.int64)
    for du in range(-radius, radius + 1):
        for dv in range(-radius, radius + 1):
            ui = np.round(u).astype(np.int64) + du
            vi = np.round(v).astype(np.int64) + dv
            inside = (ui >= 0) & (ui < w) & (vi >= 0) & (vi < h)
            pix = vi[inside] * w + ui[inside]
            d = zc[inside]
            order = np.lexsort((d, pix))  # nearest first within each pixel
            pix, d, pts = pix[order], d[order], idx[inside][order]
            first = np.r_[True, pix[1:] != pix[:-1]]
            pix, d, pts = pix[first], d[first], pts[first]
            better = d < best[pix]
            best[pix[better]] = d[better]
            owner[pix[better]] = pts[better]
    return owner, best


def render(sim_dir, out_png, by: str = "class", size=(900, 1400), station: int = 0,
           fov_deg: float = 95.0) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from compute.model import CLASS_NAMES, GroundTruth
    from compute.plyio import read_ply

    sim_dir = Path(sim_dir)
    gt = GroundTruth.load(sim_dir / "gt.json")
    scan = read_ply(sim_dir / "scan.ply")
    lab = read_ply(sim_dir / "labels.ply")
    off = np.asarray(gt.frame_offset)
    xyz = np.stack([scan["x"], scan["y"], scan["z"]], 1) - off
    es = np.asarray(gt.drive["axis_direction"])
    st = np.asarray(gt.drive["stations"][station]) - off
    cam = st - 1.5 * es + np.array([0, 0, 0.25])
    h, w = size
    f_px = (w / 2) / np.tan(np.radians(fov_deg / 2))
    owner, depth = splat(xyz, cam, es + np.array([0, 0, 0.05]), np.array([0, 0, 1.0]), f_px, size)
    img = np.ones((h * w, 3))
    hit = owner >= 0
    if by == "class":
        pal = np.array([CLASS_RGB[n] for n in CLASS_NAMES])
        col = pal[lab["class_id"][owner[hit]]]
        shade = 0.55 + 0.45 * np.clip(scan["intensity"][owner[hit]] / 0.6, 0, 1)
        img[hit] = col * shade[:, None]
    else:
        it = scan["intensity"][owner[hit]]
        img[hit] = plt.get_cmap("gray")(np.clip(it / np.quantile(it, 0.995), 0, 1))[:, :3]
    img = img.reshape(h, w, 3)
    fig = plt.figure(figsize=(w / 100, h / 100), dpi=100)
    ax = fig.add_axes([0, 0, 1, 1])
    ax.imshow(img, interpolation="nearest")
    ax.set_axis_off()
    st_ = gt.stats
    title = (f"simulated drive seed {gt.seed} ({gt.drive.get('preset')}), {st_.get('points', 0):,} points, "
             f"{len(gt.bolts)} bolts, {len(gt.distractors)} distractor objects; view from station "
             f"{station}, coloured by {by}")
    ax.text(10, 22, title, color="k" if by == "class" else "w", fontsize=11,
            bbox=dict(facecolor="w" if by == "class" else "k", alpha=0.6, lw=0))
    if by == "class":
        import matplotlib.patches as mpatches

        ax.legend(handles=[mpatches.Patch(color=CLASS_RGB[n], label=n) for n in CLASS_NAMES],
                  loc="lower right", fontsize=10, framealpha=0.8)
    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m compute.synthetic.render", description=__doc__)
    p.add_argument("sim_dir")
    p.add_argument("out_png")
    p.add_argument("--by", choices=("class", "intensity"), default="class")
    p.add_argument("--station", type=int, default=0)
    a = p.parse_args(argv)
    print(render(a.sim_dir, a.out_png, a.by, station=a.station))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
