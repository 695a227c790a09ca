"""Benchmark section for ``rocksupport bench``: the assessment on a drive-like layout of
200 bolts x 300 planes (the viewer re-runs it on every drag event; target <= 20 ms)."""
from __future__ import annotations

import time

from compute.config import AssessmentConfig


def _best_ms(fn, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, (time.perf_counter() - t0) * 1000.0)
    return best


def bench_assessment(n_bolts: int = 200, n_planes: int = 300, repeats: int = 20,
                     margin_m: float = 0.0, with_reference: bool = True) -> dict:
    """Best-of-``repeats`` wall time (ms) of ``assess`` (fast path, including conversion
    from model objects) and, once, of the loop reference on the same layout."""
    from . import assess
    from .layouts import random_layout

    sets, planes, bolts = random_layout(n_bolts, n_planes, seed=1)
    cfg = AssessmentConfig(persistence_margin_m=margin_m)
    out = assess(sets, planes, bolts, cfg)
    row = {
        "name": f"assessment {n_bolts} bolts x {n_planes} planes (margin {margin_m} m)",
        "fast_ms": round(_best_ms(lambda: assess(sets, planes, bolts, cfg), repeats), 3),
        "target_ms": 20.0,
        "crossings": len(out.assessment.crossings),
    }
    if with_reference:
        row["reference_ms"] = round(_best_ms(lambda: assess(sets, planes, bolts, cfg, reference=True), 1), 1)
        row["speedup"] = round(row["reference_ms"] / row["fast_ms"], 1)
    return row


def bench_section(quick: bool = False) -> list[dict]:
    """Rows for the bench registry (``compute/bench.py``): one per configuration."""
    reps = 5 if quick else 20
    return [bench_assessment(repeats=reps, margin_m=0.0), bench_assessment(repeats=reps, margin_m=0.2)]


if __name__ == "__main__":
    for r in bench_section():
        print(r)
