"""Colours of the viewer: per-set palette, point classes, scalar colour maps and legends."""
from __future__ import annotations

import numpy as np

from compute.stereonet import NO_SET_COLOUR, SET_COLOURS


def _rgb(hex_colour: str) -> tuple[int, int, int]:
    h = hex_colour.lstrip("#")
    return tuple(int(h[i:i + 2], 16) for i in (0, 2, 4))


# joint-set colours (set id modulo the palette), uint8 RGB: the stereonet's, so that the
# cloud, the plane meshes, the panels, the stereonet image and the GLB/USD all agree
SET_PALETTE = np.array([_rgb(c) for c in SET_COLOURS], dtype=np.uint8)
NO_SET = np.array(_rgb(NO_SET_COLOUR), dtype=np.uint8)
CLASS_COLOURS = {"rock": (150, 150, 150), "set": (120, 160, 210), "plane": (70, 110, 200), "bolt": (255, 200, 0)}
STATUS_COLOURS = {"inside": (40, 190, 80), "outside": (220, 40, 40), "short": (255, 150, 0)}
SELECTED = (255, 230, 0)  # the selected bolt; its crossed planes are highlighted in HIGHLIGHT
HIGHLIGHT = (255, 255, 0)
COLORMAP = "viridis"


def set_colour(set_id: int) -> tuple[int, int, int]:
    return tuple(int(c) for c in (NO_SET if set_id < 0 else SET_PALETTE[set_id % len(SET_PALETTE)]))


def by_set(set_id: np.ndarray) -> np.ndarray:
    """(N,) set ids -> (N, 3) uint8."""
    out = np.tile(NO_SET, (len(set_id), 1))
    ok = set_id >= 0
    out[ok] = SET_PALETTE[set_id[ok] % len(SET_PALETTE)]
    return out


def by_class(set_id: np.ndarray, plane_id: np.ndarray, bolt_id: np.ndarray) -> np.ndarray:
    """Point class from the labels: bolt, joint-plane member, set member, other rock."""
    out = np.tile(np.array(CLASS_COLOURS["rock"], np.uint8), (len(set_id), 1))
    out[set_id >= 0] = CLASS_COLOURS["set"]
    out[plane_id >= 0] = CLASS_COLOURS["plane"]
    out[bolt_id >= 0] = CLASS_COLOURS["bolt"]
    return out


def scalar(values: np.ndarray, lo: float | None = None, hi: float | None = None,
           cmap: str = COLORMAP) -> np.ndarray:
    """Values (N,) -> (N, 3) uint8 on a matplotlib colour map between lo and hi (defaults:
    2nd and 98th percentiles). NaN -> grey."""
    from matplotlib import colormaps

    v = np.asarray(values, dtype=np.float64)
    finite = np.isfinite(v)
    if lo is None or hi is None:
        q = np.percentile(v[finite], [2, 98]) if finite.any() else (0.0, 1.0)
        lo = q[0] if lo is None else lo
        hi = q[1] if hi is None else hi
    t = np.clip((v - lo) / max(hi - lo, 1e-12), 0, 1)
    rgb = (colormaps[cmap](np.where(finite, t, 0.0))[:, :3] * 255).astype(np.uint8)
    rgb[~finite] = NO_SET
    return rgb


def gradient_css(cmap: str = COLORMAP, stops: int = 8) -> str:
    """CSS linear-gradient of a colour map, for a colour-bar legend."""
    from matplotlib import colormaps

    cols = colormaps[cmap](np.linspace(0, 1, stops))[:, :3] * 255
    return "linear-gradient(to right, " + ", ".join(f"rgb({r:.0f},{g:.0f},{b:.0f})" for r, g, b in cols) + ")"


def hex_colour(rgb) -> str:
    return "#%02x%02x%02x" % tuple(int(c) for c in rgb)
