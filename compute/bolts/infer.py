"""Run the segmenter over a RoiSet: fixed-size evenly spread samples per ROI, every ROI
point labelled by its nearest sample, probabilities averaged where ROIs overlap."""
from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np

from compute.bolts.roi import RoiSet, sample_roi

DEFAULT_WEIGHTS = Path(__file__).parent / "weights" / "bolt_dgcnn.pt"


def require_weights(path: str) -> None:
    """InputError unless the segmenter weights file ``path`` exists (no torch import)."""
    from compute.errors import InputError

    if not Path(path).is_file():
        raise InputError(f"bolts.weights: no weights file at {path} (train with `rocksupport train-bolts`)")


@lru_cache(maxsize=4)
def cached_model(path: str):
    """(model, meta) loaded once per process from ``path``."""
    from compute.bolts.dgcnn import load_model
    from compute.errors import InputError

    require_weights(path)
    try:
        return load_model(path)
    except Exception as e:  # torch raises many kinds (pickle, zip, key, size mismatch) for a bad file
        why = f"{type(e).__name__}: {str(e).strip().splitlines()[0][:120]}" if str(e).strip() else type(e).__name__
        raise InputError(f"bolts.weights: {path} is not a weights file of `rocksupport train-bolts` "
                         f"({why})") from None


def roi_rng(seed: int, centre, draw: int = 0) -> np.random.Generator:
    """The sampling generator of one ROI: from ``seed`` and the ROI's centre (3,) (local
    frame, to the millimetre), so that an ROI gets the same samples, and its points the
    same probabilities, whatever other ROIs the scan has or in what order. ``draw`` > 0:
    the ROI's further, independent draws (``predict_pool``'s ``draws``)."""
    key = (np.round(np.asarray(centre, dtype=np.float64) * 1000.0).astype(np.int64) & 0x7FFFFFFF).tolist()
    return np.random.default_rng([int(seed), *key] + ([int(draw)] if draw else []))


def predict_pool(model, rois: RoiSet, n_points: int, voxel_m: float, batch: int = 16,
                 seed: int = 0, draws: int = 1, redraw_min_prob: float = 0.5) -> np.ndarray:
    """Bolt probability (U,) per pool point; points in no ROI get 0.

    Per ROI the network sees ``n_points`` evenly spread samples (``sample_roi``, drawn
    with ``roi_rng``: one ROI's samples do not depend on the others); every other ROI point
    takes the probability of its nearest sample; ROIs that overlap are averaged. With
    ``draws`` > 1, an ROI whose first draw gives some point ``redraw_min_prob`` or more is
    sampled ``draws`` times in all and its points take the mean over the draws (one draw
    moves a sparse bar's probabilities by up to ~0.3); ROIs with nothing bar-like, most of
    them, keep their one draw (``predict_pool_reference`` draws every ROI). ``batch`` ROIs
    per forward pass: each ROI's output does not depend on it (eval mode); 16 takes about
    half the time of 64 on two cores (the kNN graphs' (batch, N, N) distance matrices stay
    in cache)."""
    todo = [r for r, mem in enumerate(rois.members) if len(mem)]
    acc = _roi_probs(model, rois, todo, n_points, voxel_m, batch, seed, 0)
    again = [r for r in todo if acc[r].max(initial=0.0) >= redraw_min_prob] if draws > 1 else []
    for k in range(1, draws):
        for r, pr in _roi_probs(model, rois, again, n_points, voxel_m, batch, seed, k).items():
            acc[r] = acc[r] + pr
    for r in again:
        acc[r] = acc[r] / draws
    return _pool_mean(rois, acc)


def predict_pool_reference(model, rois: RoiSet, n_points: int, voxel_m: float, batch: int = 16,
                           seed: int = 0, draws: int = 1) -> np.ndarray:
    """``predict_pool`` drawing every ROI ``draws`` times (no first-draw test)."""
    todo = [r for r, mem in enumerate(rois.members) if len(mem)]
    runs = [_roi_probs(model, rois, todo, n_points, voxel_m, batch, seed, k) for k in range(max(draws, 1))]
    return _pool_mean(rois, {r: sum(run[r] for run in runs) / len(runs) for r in todo})


def _roi_probs(model, rois: RoiSet, todo: list[int], n_points: int, voxel_m: float, batch: int, seed: int,
               draw: int) -> dict[int, np.ndarray]:
    """{ROI: probability (M_r,) of each of its member points} for draw ``draw`` of the ROIs ``todo``."""
    import torch
    from scipy.spatial import cKDTree

    torch.set_num_threads(2)
    out = {}
    with torch.inference_mode():
        for b in range(0, len(todo), batch):
            part = todo[b:b + batch]
            sels = [rois.members[r][sample_roi(rois.pool_xyz[rois.members[r]], n_points, voxel_m,
                                               roi_rng(seed, rois.centres[r], draw))] for r in part]
            x = torch.from_numpy(np.stack([rois.inputs(r, sel) for r, sel in zip(part, sels)]))
            p = torch.sigmoid(model(x)).numpy()
            for r, sel, pr in zip(part, sels, p):
                _, j = cKDTree(rois.pool_xyz[sel]).query(rois.pool_xyz[rois.members[r]], k=1)
                out[r] = pr[j].astype(np.float64)
    return out


def _pool_mean(rois: RoiSet, per_roi: dict[int, np.ndarray]) -> np.ndarray:
    """Pool-point probabilities (U,): the mean over the ROIs holding each point of
    ``per_roi`` {ROI: (M_r,)}; 0 in none."""
    psum = np.zeros(len(rois.pool_idx))
    pcnt = np.zeros(len(rois.pool_idx))
    for r, pr in per_roi.items():
        mem = rois.members[r]
        psum[mem] += pr
        pcnt[mem] += 1.0
    return np.where(pcnt > 0, psum / np.maximum(pcnt, 1), 0.0)
