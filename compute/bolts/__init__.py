"""Rock bolt identification: curvature candidates, ROIs from the full-resolution cloud,
a DGCNN segmenter (or a geometric baseline), per-bolt geometry. See docs/models/bolt-dgcnn.md.

The pipeline entry is ``bolts_stage(ctx, cfg)``; torch is imported only when the network runs.
"""


def bolts_stage(ctx, cfg) -> None:
    from compute.bolts.stage import bolts_stage as _stage

    _stage(ctx, cfg)
