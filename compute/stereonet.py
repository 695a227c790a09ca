"""Lower-hemisphere stereonet of joint-plane poles, set means, set cones and bolt axes.

Projection (unit primitive circle, north up, x = r sin(trend), y = r cos(trend)):
  equal angle (Wulff, default): r = tan((90 - plunge) / 2)
  equal area (Schmidt):         r = sqrt(2) sin((90 - plunge) / 2)
Everything plotted is a line direction taken in its downward sense (orientations are
axial): plane poles, set mean poles, bolt axes; great circles and cones are traced as
lines and clipped to the lower hemisphere.

API: ``render_stereonet(result, projection=..., bolt_colour=..., half_angle=...)`` ->
matplotlib ``Figure`` (Agg, no pyplot state); ``save_stereonet(fig, path)`` (PNG or SVG
by suffix, atomic); ``stereonet_png_bytes(fig)``; the projection helpers ``project``,
``project_vectors``, ``inverse_project``, ``great_circle``, ``small_circle``, ``pole_density``.
"""
from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from compute.errors import InputError
from compute.orientation import line_trend_plunge, plane_basis, trend_plunge_to_vector, unit

PROJECTIONS = {"equal_angle": "equal angle (Wulff)", "equal_area": "equal area (Schmidt)"}
BOLT_COLOURS = {"exposed_length": ("exposed length (cm)", "viridis"),
                "roof_deviation": ("deviation from roof normal (deg)", "plasma")}
# Joint-set palette shared by the stereonet, the report and the USD/GLB/USDZ files (so a set
# has one colour everywhere). No pure red and no grey: red marks out-of-cone bolts and
# unsupported sets, grey is "no set".
SET_COLOURS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#17becf",
               "#bcbd22", "#393b79", "#9c9ede"]
NO_SET_COLOUR = "#999999"
OUTSIDE_COLOUR = "red"  # edge of bolts outside every cone


def _check_projection(projection: str) -> None:
    if projection not in PROJECTIONS:
        raise InputError(f"stereonet: projection={projection!r} (expected one of {', '.join(PROJECTIONS)})")


def project(trend_deg, plunge_deg, projection: str = "equal_angle") -> tuple[np.ndarray, np.ndarray]:
    """Trend/plunge (deg, plunge >= 0 down) -> (x, y) on the unit primitive circle."""
    _check_projection(projection)
    half = np.radians(90.0 - np.asarray(plunge_deg, dtype=np.float64)) / 2.0
    r = np.tan(half) if projection == "equal_angle" else np.sqrt(2.0) * np.sin(half)
    t = np.radians(np.asarray(trend_deg, dtype=np.float64))
    return r * np.sin(t), r * np.cos(t)


def project_vectors(v: np.ndarray, projection: str = "equal_angle") -> tuple[np.ndarray, np.ndarray]:
    """Directions (..., 3), either sense -> (x, y) of their downward sense."""
    return project(*line_trend_plunge(v), projection=projection)


def inverse_project(x, y, projection: str = "equal_angle") -> np.ndarray:
    """(x, y) inside the primitive -> downward unit vectors (..., 3)."""
    _check_projection(projection)
    r = np.clip(np.hypot(x, y), 0.0, 1.0)
    half = np.arctan(r) if projection == "equal_angle" else np.arcsin(r / np.sqrt(2.0))
    plunge = 90.0 - np.degrees(2.0 * half)
    trend = np.degrees(np.arctan2(x, y))
    return trend_plunge_to_vector(trend, plunge)


def _lower_path(v: np.ndarray, projection: str) -> tuple[np.ndarray, np.ndarray]:
    """Trace a closed or open curve of directions v (M, 3) on the lower hemisphere; where
    it passes above the horizon it re-enters on the opposite side, so the polyline is
    broken there (NaN) instead of jumping across the net."""
    up = v[:, 2] > 0
    x, y = project_vectors(v, projection)
    jump = np.nonzero(up[1:] != up[:-1])[0] + 1
    return np.insert(x, jump, np.nan), np.insert(y, jump, np.nan)


def great_circle(normal, projection: str = "equal_angle", n: int = 181) -> tuple[np.ndarray, np.ndarray]:
    """The trace of the plane with unit ``normal`` (3,) (lower hemisphere), n points."""
    nrm = unit(np.asarray(normal, dtype=np.float64))
    helper = np.array([0.0, 0.0, 1.0]) if abs(nrm[2]) < 0.99 else np.array([1.0, 0.0, 0.0])
    a = unit(np.cross(nrm, helper))  # horizontal (strike) unless the plane is ~horizontal
    b = np.cross(nrm, a)
    if b[2] > 0:
        b = -b
    s = np.linspace(0.0, np.pi, n)
    return project_vectors(np.cos(s)[:, None] * a + np.sin(s)[:, None] * b, projection)


def small_circle(axis, half_angle_deg: float, projection: str = "equal_angle",
                 n: int = 181) -> tuple[np.ndarray, np.ndarray]:
    """The cone of ``half_angle_deg`` about ``axis`` (3,), as seen on the lower hemisphere."""
    ax = unit(np.asarray(axis, dtype=np.float64))
    if ax[2] > 0:
        ax = -ax
    e1, e2 = plane_basis(ax)
    h = np.radians(half_angle_deg)
    s = np.linspace(0.0, 2 * np.pi, n)
    v = np.cos(h) * ax + np.sin(h) * (np.cos(s)[:, None] * e1 + np.sin(s)[:, None] * e2)
    return _lower_path(v, projection)


def pole_density(poles: np.ndarray, projection: str = "equal_angle", grid: int = 121,
                 weights: np.ndarray | None = None, sigma: float = 3.0):
    """Pole density on a (grid, grid) mesh in multiples of a uniform distribution (MUD).

    Axial exponential (Fisher) kernel exp(k(|g.p| - 1)) with k = 2 (1 + N / sigma^2)
    (Vollmer's exponential Kamb). poles: (N, 3). Returns X, Y, D (grid, grid); D is NaN
    outside the primitive.
    """
    p = unit(np.asarray(poles, dtype=np.float64).reshape(-1, 3))
    w = np.ones(len(p)) if weights is None else np.asarray(weights, dtype=np.float64)
    xs = np.linspace(-1.0, 1.0, grid)
    X, Y = np.meshgrid(xs, xs)
    inside = X * X + Y * Y <= 1.0
    D = np.full(X.shape, np.nan)
    if len(p) and w.sum() > 0:
        k = 2.0 * (1.0 + len(p) / sigma**2)
        g = inverse_project(X[inside], Y[inside], projection)
        dens = np.exp(k * (np.abs(g @ p.T) - 1.0)) @ w / w.sum()
        D[inside] = dens / ((1.0 - np.exp(-k)) / k)
    return X, Y, D


def _primitive(ax) -> None:
    s = np.linspace(0, 2 * np.pi, 361)
    ax.plot(np.cos(s), np.sin(s), color="black", lw=1.2, zorder=5)
    for deg in range(0, 360, 10):
        t = np.radians(deg)
        L = 0.04 if deg % 90 else 0.07
        ax.plot([np.sin(t), (1 + L) * np.sin(t)], [np.cos(t), (1 + L) * np.cos(t)], color="black", lw=0.8)
    ax.text(0, 1.12, "N", ha="center", va="bottom", fontsize=11, fontweight="bold")
    ax.plot([-0.03, 0.03], [0, 0], color="black", lw=0.8)
    ax.plot([0, 0], [-0.03, 0.03], color="black", lw=0.8)
    ax.set_xlim(-1.2, 1.2)
    ax.set_ylim(-1.2, 1.25)
    ax.set_aspect("equal")
    ax.axis("off")


def set_colour(set_id: int) -> str:
    """Hex colour of joint set ``set_id`` (``NO_SET_COLOUR`` for -1)."""
    return SET_COLOURS[int(set_id) % len(SET_COLOURS)] if set_id >= 0 else NO_SET_COLOUR


def set_colour_rgb(set_id: int) -> tuple[float, float, float]:
    """``set_colour`` as (r, g, b) floats in 0..1 (USD, glTF)."""
    h = set_colour(set_id).lstrip("#")
    return tuple(int(h[i:i + 2], 16) / 255.0 for i in (0, 2, 4))


def render_stereonet(result, projection: str = "equal_angle", bolt_colour: str = "exposed_length",
                     half_angle: float | None = None, density: bool = True, title: str | None = None,
                     figsize=(9.6, 6.8)):
    """Stereonet of ``result`` (a ``compute.model.Result``) as a matplotlib ``Figure``.

    half_angle: cone half-angle (deg); None -> the result's assessment value, else 15.
    Cone membership of each bolt is recomputed here for that half-angle.
    """
    _check_projection(projection)
    if bolt_colour not in BOLT_COLOURS:
        raise InputError(f"stereonet: bolt_colour={bolt_colour!r} (expected one of {', '.join(BOLT_COLOURS)})")
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    from compute.assessment import assess
    from compute.config import AssessmentConfig

    sets, planes = result.sets or [], result.planes or []
    bolts = [b for b in (result.bolts or []) if b.status != "removed"]
    if half_angle is None:
        half_angle = result.assessment.cone_half_angle_deg if result.assessment else 15.0
    cones = assess(sets, [], bolts, AssessmentConfig(cone_half_angle_deg=half_angle)).per_bolt

    fig = Figure(figsize=figsize, dpi=100)
    ax = fig.add_axes([0.0, 0.02, 0.56, 0.88])
    _primitive(ax)
    handles = []
    density_label = None
    if planes:
        normals = np.array([p.normal for p in planes], dtype=np.float64)
        if density and len(planes) >= 3:
            X, Y, D = pole_density(normals, projection)
            top = np.nanmax(D)
            if np.isfinite(top) and top > 1.0:
                levels = np.linspace(1.0, top, 7)
                filled = ax.contourf(X, Y, D, levels=levels, cmap="Greys", alpha=0.45, zorder=1)
                filled.set_gid("pole-density")
                ax.contour(X, Y, D, levels=levels, colors="0.45", linewidths=0.5, zorder=1)
                density_label = f"pole density, contours 1 to {top:.1f} x uniform (step {levels[1] - levels[0]:.1f})"
        sid = np.array([p.set_id for p in planes])
        x, y = project_vectors(normals, projection)
        for s in sorted(set(sid.tolist())):
            m = sid == s
            ax.scatter(x[m], y[m], s=14, color=set_colour(s), edgecolors="none", zorder=3,
                       gid=f"poles-set-{s}")
    n_in = {s.id: 0 for s in sets}
    for o in cones.values():
        for s in o.inside_cone_set_ids:
            n_in[s] += 1
    for s in sets:
        c = set_colour(s.id)
        gx, gy = great_circle(s.normal, projection)
        ax.plot(gx, gy, color=c, lw=1.6, zorder=4, gid=f"great-circle-{s.id}")
        cx, cy = small_circle(s.normal, half_angle, projection)
        unsupported = n_in[s.id] == 0
        ax.plot(cx, cy, color=c, lw=1.3, ls="--" if unsupported else "-", zorder=4, gid=f"cone-{s.id}")
        px, py = project_vectors(np.asarray(s.normal), projection)
        ax.scatter([px], [py], s=90, marker="s", color=c, edgecolors="black", linewidths=1.0, zorder=6,
                   gid=f"mean-pole-{s.id}")
        # set number beside its mean pole, pushed inwards near the primitive
        r = float(np.hypot(px, py))
        ox, oy = (-px / r * 0.09, -py / r * 0.09) if r > 0.8 else (0.075, 0.075)
        ax.text(px + ox, py + oy, str(s.id), fontsize=9, fontweight="bold", color="black", ha="center",
                va="center", zorder=8, gid=f"mean-pole-label-{s.id}",
                bbox=dict(boxstyle="round,pad=0.15", fc="white", ec=c, lw=1.0, alpha=0.85))
        nplanes = sum(1 for p in planes if p.set_id == s.id)
        label = (f"Set {s.id}  {s.dip_deg:02.0f}/{s.dip_direction_deg:03.0f}  planes N={nplanes}, "
                 f"bolts in cone {n_in[s.id]}" + ("  (unsupported)" if unsupported else ""))
        handles.append(Line2D([], [], color=c, marker="o", lw=1.6, ls="--" if unsupported else "-", label=label))
    outside = 0
    if bolts:
        label, cmap = BOLT_COLOURS[bolt_colour]
        axes = np.array([b.axis for b in bolts], dtype=np.float64)
        bx, by = project_vectors(axes, projection)
        if bolt_colour == "exposed_length":
            val = np.array([b.exposed_length_m * 100.0 for b in bolts], dtype=np.float64)
        else:
            val = np.array([np.nan if b.roof_deviation_deg is None else b.roof_deviation_deg for b in bolts],
                           dtype=np.float64)
        out = np.array([cones[b.id].outside_all_cones for b in bolts])
        outside = int(out.sum())
        proposed = np.array([b.status == "proposed" for b in bolts])
        finite = val[np.isfinite(val)]
        vmin, vmax = (float(finite.min()), float(finite.max())) if len(finite) else (0.0, 1.0)
        if vmax <= vmin:
            vmax = vmin + 1.0
        sc = None
        for mask, marker, gid in ((~proposed, "^", "bolts"), (proposed, "D", "bolts-proposed")):
            if not mask.any():
                continue
            sc = ax.scatter(bx[mask], by[mask], c=val[mask], cmap=cmap, vmin=vmin, vmax=vmax, marker=marker,
                            s=46, edgecolors=np.where(out[mask], OUTSIDE_COLOUR, "black").tolist(),
                            linewidths=np.where(out[mask], 1.8, 0.6), zorder=7, plotnonfinite=True, gid=gid)
        cax = fig.add_axes([0.6, 0.08, 0.022, 0.34])
        fig.colorbar(sc, cax=cax).set_label(label, fontsize=9)
        handles.append(Line2D([], [], ls="", marker="^", mfc="0.8", mec="black", ms=8, label="bolt (as built)"))
        if proposed.any():
            handles.append(Line2D([], [], ls="", marker="D", mfc="0.8", mec="black", ms=7, label="bolt (proposed)"))
        handles.append(Line2D([], [], ls="", marker="^", mfc="0.8", mec=OUTSIDE_COLOUR, mew=1.8, ms=8,
                              label=f"bolt outside all cones (N={outside})"))
    if planes:
        handles.append(Line2D([], [], ls="", marker="o", mfc="0.5", mec="none", ms=5,
                              label="plane pole (colour = set)"))
    handles.append(Line2D([], [], ls="", marker="s", mfc="white", mec="black", ms=8, label="set mean pole (set no.)"))
    handles.append(Line2D([], [], color="black", lw=1.6, label="set mean plane (great circle)"))
    handles.append(Line2D([], [], color="black", lw=1.3, label=f"cone {half_angle:g}° about set pole"
                          + ("; dashed: no bolt inside" if sets else "")))
    if density_label:
        from matplotlib.patches import Patch

        handles.append(Patch(facecolor="0.75", edgecolor="0.45", lw=0.5, label=density_label))
    fig.legend(handles=handles, loc="upper left", bbox_to_anchor=(0.55, 0.95), fontsize=8, frameon=False,
               title="sets: dip/dip direction (deg)" if sets else None, title_fontsize=8,
               alignment="left")
    head = title or "Lower hemisphere, " + PROJECTIONS[projection]
    fig.text(0.02, 0.97, head, fontsize=12, fontweight="bold", va="top")
    fig.text(0.02, 0.925, f"poles N={len(planes)}   sets N={len(sets)}   bolts N={len(bolts)}"
             f"   outside all cones N={outside}", fontsize=9, va="top")
    return fig


def stereonet_png_bytes(fig, dpi: int = 100) -> bytes:
    """PNG bytes of a stereonet figure (for the viewer and data URIs)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def save_stereonet(fig, path: str | Path, dpi: int = 100) -> None:
    """Write ``fig`` atomically as PNG or SVG (by the file suffix)."""
    from compute.atomic import atomic_path

    path = Path(path)
    fmt = path.suffix.lower().lstrip(".")
    if fmt not in ("png", "svg"):
        raise InputError(f"stereonet: {path}: unsupported image format {fmt!r} (png or svg)")
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            fig.savefig(f, format=fmt, dpi=dpi)
