"""Deterministic smooth random fields on regular grids (multi-scale roughness, masks)."""
from __future__ import annotations

import numpy as np


def smooth_field(rng: np.random.Generator, shape: tuple[int, ...], sigma_cells: float) -> np.ndarray:
    """Gaussian-filtered white noise normalised to unit standard deviation, shape ``shape``."""
    from scipy.ndimage import gaussian_filter

    f = gaussian_filter(rng.standard_normal(shape), sigma_cells, mode="wrap")
    sd = f.std()
    return f / (sd if sd > 0 else 1.0)


def multiscale(rng: np.random.Generator, shape: tuple[int, ...], res_m: float,
               bands: list[tuple[float, float]]) -> np.ndarray:
    """Sum of smooth fields: bands = [(wavelength_m, rms_m), ...] -> field (shape) in metres.

    Bands shorter than ~2 grid cells are skipped (they belong to per-point roughness).
    """
    out = np.zeros(shape)
    for wl, rms in bands:
        sig = wl / res_m / 4.0
        if sig < 0.5:
            continue
        out += rms * smooth_field(rng, shape, sig)
    return out


def fraction_mask(field: np.ndarray, fraction: float, soft: float = 0.15) -> np.ndarray:
    """Soft mask in [0, 1] covering about ``fraction`` of a unit-variance field."""
    if fraction <= 0:
        return np.zeros_like(field)
    if fraction >= 1:
        return np.ones_like(field)
    thr = np.quantile(field, 1.0 - fraction)
    return np.clip((field - thr) / soft + 0.5, 0.0, 1.0)
