"""Warm a long-lived process before its first job.

A fresh Python process pays for its first use of each numba kernel (loading the cached
machine code, ~0.05-0.1 s each, and numba's own start-up, ~1 s), for imports (HDBSCAN's
sklearn, torch, usd-core, matplotlib) and for loading the bolt network: ~5 s of the
structure path on the paper-sized scan and more over the whole pipeline. A service
worker (``compute.service.worker``) therefore runs the whole pipeline once on a small
synthetic drive section (``warm_scan``) while it waits for work, and drops that run as
soon as a job arrives (``cancel``), so a job never waits for more than one stage of it.

The section is sized so that the pipeline takes its large-cloud paths where they differ
(grid k-NN above 50 k voxel centroids, the parallel nearest-mean kernel above 100 k flat
points), while the plane stage runs in-process (below ``parallel_min_points``): its
kernels are then loaded in this process and the plane workers forked later inherit them.
"""
from __future__ import annotations

import logging
import tempfile
import time
from pathlib import Path
from typing import Callable

import numpy as np

log = logging.getLogger("rocksupport.warmup")


BOLT_AREA_DENSITY = 10_000.0  # points per m2 of the back within 0.2 m of a bolt, and on its plate


def warm_scan(seed: int = 0, density: float = 3500.0) -> np.ndarray:
    """Points (N, 3) float64 of a 4 m long, 5 m wide, 3.5 m high box-shaped drive section
    (floor, walls, a stepped flat back, one end face; ``density`` points per m2, 2 mm
    noise; ``BOLT_AREA_DENSITY`` within 0.2 m of each bolt) with four 22 mm bolt bars and
    their plates in the back and 300 isolated points
    in the air (the outlier test's far search), mine-grid-like coordinates."""
    rng = np.random.default_rng(seed)
    L, W, H = 4.0, 5.0, 3.5

    def patch(origin, u, v, a, b, per_m2=None):
        n = int((density if per_m2 is None else per_m2) * a * b)
        s, t = rng.random(n) * a, rng.random(n) * b
        return np.asarray(origin) + s[:, None] * np.asarray(u) + t[:, None] * np.asarray(v)

    parts = [
        patch((0, -W / 2, 0), (1, 0, 0), (0, 1, 0), L, W),  # floor
        patch((0, -W / 2, 0), (1, 0, 0), (0, 0, 1), L, H),  # walls
        patch((0, W / 2, 0), (1, 0, 0), (0, 0, 1), L, H),
        # the back in two parallel faces 3 cm apart, joined by a riser: one component, two
        # planes (the plane split's RANSAC runs)
        patch((0, -W / 2, H), (1, 0, 0), (0, 1, 0), L, W / 2),
        patch((0, 0, H + 0.03), (1, 0, 0), (0, 1, 0), L, W / 2),
        patch((0, 0, H), (1, 0, 0), (0, 0, 1), L, 0.03),
        patch((L, -W / 2, 0), (0, 1, 0), (0, 0, 1), W, H),  # end face
    ]
    for x, y in ((1.0, -1.0), (1.0, 1.0), (3.0, -1.0), (3.0, 1.0)):
        back = H + (0.03 if y > 0 else 0.0)
        # the back around a bolt as densely sampled as a scan whose bars hold this many points
        # (the trained network reads a bar against its surroundings: 3 of these 4 bars are
        # not bar-like to it against 3,500 points per m2)
        near = patch((x - 0.2, y - 0.2, back), (1, 0, 0), (0, 1, 0), 0.4, 0.4, per_m2=max(0.0, BOLT_AREA_DENSITY - density))
        plate = patch((x - 0.075, y - 0.075, back - 0.01), (1, 0, 0), (0, 1, 0), 0.15, 0.15, per_m2=BOLT_AREA_DENSITY)
        ang = rng.random(400) * np.pi  # the scanned side of a 22 mm bar, 0.15 m exposed
        z = back - 0.01 - rng.random(400) * 0.15
        bar = np.stack([x + 0.011 * np.cos(ang), y + 0.011 * np.sin(ang), z], axis=1)
        parts += [near, plate, bar]
    parts.append(rng.random((300, 3)) * [L, W - 1.0, H - 1.0] + [0.0, 0.5 - W / 2, 0.5])  # dust: outliers
    xyz = np.concatenate(parts) + rng.normal(0.0, 0.002, (sum(len(p) for p in parts), 3))
    return xyz + np.array([402310.0, 7005120.0, -1240.0])


def write_warm_scan(path: str | Path, seed: int = 0) -> Path:
    """``warm_scan(seed)`` as a binary PLY scan at ``path`` (x, y, z, intensity 0.5) -> path."""
    from compute.plyio import write_ply

    xyz = warm_scan(seed)
    write_ply(path, {"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2],
                     "intensity": np.full(len(xyz), 0.5, np.float32)})
    return Path(path)


def warm_up(cancel: Callable[[], bool] | None = None, config=None) -> float | None:
    """Run the pipeline once, outputs included, on ``warm_scan`` in a temporary folder.

    -> seconds taken, or None when ``cancel`` returned True (checked between and within
    stages, as for a job) or the run failed (logged; a warm-up never raises)."""
    from compute.errors import Cancelled
    from compute.pipeline import run_pipeline

    t0 = time.perf_counter()
    try:
        with tempfile.TemporaryDirectory(prefix="rocksupport-warmup-") as tmp:
            scan = write_warm_scan(Path(tmp) / "warmup.ply")
            run_pipeline(scan, Path(tmp) / "out", config, cancel=cancel)
    except Cancelled:
        log.info("warm-up dropped after %.1f s: a job arrived", time.perf_counter() - t0)
        return None
    except Exception:  # noqa: BLE001 - the first job then starts cold; it reports its own errors
        log.warning("warm-up failed after %.1f s", time.perf_counter() - t0, exc_info=True)
        return None
    dt = time.perf_counter() - t0
    log.info("warm-up done in %.1f s", dt)
    return dt
