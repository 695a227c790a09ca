"""Run the segmenter over a RoiSet: every ROI point labelled (fixed-size chunks covering
all points), probabilities averaged where ROIs overlap."""
from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np

from compute.bolts.roi import RoiSet, cover_chunks

DEFAULT_WEIGHTS = Path(__file__).parent / "weights" / "bolt_dgcnn.pt"


@lru_cache(maxsize=4)
def cached_model(path: str):
    """(model, meta) loaded once per process from ``path``."""
    from compute.bolts.dgcnn import load_model
    from compute.errors import InputError

    if not Path(path).is_file():
        raise InputError(f"bolts.weights: no weights file at {path} (train with `rocksupport train-bolts`)")
    return load_model(path)


def predict_pool(model, rois: RoiSet, n_points: int, batch: int = 64, seed: int = 0) -> np.ndarray:
    """Bolt probability (U,) per pool point; points in no ROI get 0."""
    import torch

    torch.set_num_threads(2)
    rng = np.random.default_rng(seed)
    jobs = []  # (roi, pool indices of the chunk)
    for r, mem in enumerate(rois.members):
        if len(mem) == 0:
            continue
        for c in cover_chunks(len(mem), n_points, rng):
            jobs.append((r, mem[c]))
    psum = np.zeros(len(rois.pool_idx))
    pcnt = np.zeros(len(rois.pool_idx))
    with torch.inference_mode():
        for b in range(0, len(jobs), batch):
            part = jobs[b:b + batch]
            x = torch.from_numpy(np.stack([rois.inputs(r, sel) for r, sel in part]))
            p = torch.sigmoid(model(x)).numpy()
            for (r, sel), pr in zip(part, p):
                u, first = np.unique(sel, return_index=True)  # padded repeats count once
                np.add.at(psum, u, pr[first])
                np.add.at(pcnt, u, 1.0)
    return np.where(pcnt > 0, psum / np.maximum(pcnt, 1), 0.0)
