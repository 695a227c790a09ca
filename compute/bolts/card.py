"""The model card docs/models/bolt-dgcnn.md, written by ``rocksupport train-bolts``.

Everything above the line ``<!-- evaluation -->`` is regenerated from the training run;
the held-out evaluation written below it (by hand from ``python -m
compute.bolts.evaluate``) is kept.
"""
from __future__ import annotations

from pathlib import Path

MARK = "<!-- evaluation -->"


def write_card(path: Path, meta: dict, model, bcfg) -> None:
    from compute.atomic import atomic_write_text
    from compute.bolts.train import loss_plot

    import os

    # a run continued with --init carries its earlier stages: render the whole chain
    from compute.bolts.train import seeds_text, stages_of
    from compute.synthetic import SimConfig

    stages = stages_of(meta)
    hist, e0 = [], 0
    for k, st in enumerate(stages):
        for h in st["history"]:
            hist.append({**h, "epoch": e0 + h["epoch"], "stage": k + 1})
        e0 += len(st["history"])
    def cmd(k, st):
        c = (f"    rocksupport train-bolts --seeds {seeds_text(st['train_seeds'])} "
             f"--val-seeds {seeds_text(st['val_seeds'])} --epochs {st['epochs']} --lr {st['lr']}")
        if st.get("neg_ratio") is not None:
            c += f" --neg-ratio {st['neg_ratio']}"
        if st.get("hard_neg_ratio"):
            c += f" --hard-neg-ratio {st['hard_neg_ratio']} --hard-min-points {st['hard_min_points']}"
        if st.get("hard_pos_ratio"):
            c += f" --hard-pos-ratio {st['hard_pos_ratio']} --hard-pos-recall {st['hard_pos_recall']}"
        if st.get("shotcrete_round_m") != SimConfig.shotcrete_round_m:
            c += f" --shotcrete-round {st['shotcrete_round_m']:g}"
        c += " --init <previous weights>" if k else ""
        if not st["prefilter"]:
            return c + "   # curvature ROIs (before the prefilter)"
        return c + (" --protrusion" if st.get("protrusion") else "")

    cmds = "\n".join(cmd(k, st) for k, st in enumerate(stages))

    png = path.resolve().parent.parent / "img" / "bolt-dgcnn-loss.png"  # docs/img/ beside docs/models/
    png.parent.mkdir(parents=True, exist_ok=True)
    loss_plot(hist, png)
    png_link = os.path.relpath(png, path.resolve().parent)
    last = hist[-1]
    n_par = sum(p.numel() for p in model.parameters())
    tail = ""
    old = path.read_text() if path.is_file() else ""
    if MARK in old:
        tail = old.split(MARK, 1)[1]
    seeds = meta["train_seeds"]
    rows = "\n".join(
        f"| {h['stage']} | {h['epoch']} | {h['loss']:.4f} | {h['val_loss']:.4f} | {h.get('val_iou', 0):.3f} | "
        f"{h.get('val_precision', 0):.3f} | {h.get('val_recall', 0):.3f} | {h['seconds']:.0f} |" for h in hist)
    if meta.get("prefilter"):
        cand = ("the bar-piece prefilter, `compute/bolts/prefilter.py`: one ROI per short, straight, "
                "free-standing piece of linear points")
        if meta.get("protrusion"):
            cand += (", and the protrusion candidates, `compute/bolts/protrusion.py`: one ROI per group of "
                     "points standing clear of the surface around them")
    else:
        cand = "the paper's curvature components, every one covered by ROIs"
    mixed = ""
    if meta.get("prefilter") and not all(st["prefilter"] for st in stages):
        mixed = ("Validation columns of the runs before the prefilter were measured on their own (curvature) "
                 "ROIs, so they do not compare with the later rows.\n\n")
    if meta.get("val_all_rois"):
        val_desc = "every ROI of the validation seeds"
    else:
        val_desc = ("every bolt ROI of the validation seeds plus a fixed draw of 3 bolt-free ROIs per bolt ROI "
                    "(so validation precision here is optimistic; the held-out scan scores below count every ROI)")
    hard_desc = ""
    if meta.get("hard_neg_ratio"):
        hard_desc = (f" Hard-negative mining (last run): the --init weights put >= {meta['hard_min_points']} of "
                     f"the {meta['n_points']} samples above the threshold in {meta.get('hard_rois', 0):,} of the "
                     f"{meta.get('mined_rois', 0):,} bolt-free ROIs (rock protrusions and edges, distractors); each "
                     f"epoch adds a draw of {meta.get('hard_per_epoch', 0):,} of them.")
    if meta.get("hard_pos_ratio"):
        hard_desc += (f" Hard positives: {meta.get('hard_pos_rois', 0):,} bolt ROIs in which the --init weights "
                      f"find less than {meta['hard_pos_recall']} of the bar samples; {meta.get('hard_pos_per_epoch', 0):,} "
                      f"of them per epoch on top.")
    text = f"""# Bolt segmenter: a small DGCNN

Per-point bolt-bar / other segmentation of the regions of interest (ROIs) that the
candidate filter ({cand}) cuts from the full-resolution cleaned cloud (`compute/bolts/`).
Weights: `compute/bolts/weights/bolt_dgcnn.pt` ({n_par:,} parameters), trained on
this machine's CPU by {len(stages)} run(s) of `train-bolts`, each continuing from the previous one's weights:

{cmds}

## Model
- Input per ROI: {meta['n_points']} points sampled evenly (one per {meta['sample_voxel_m'] * 1000:.0f} mm cell first) from
  the ROI (sphere of {meta['roi_radius_m']} m); per point xyz minus the ROI centre divided by the radius, and
  the three eigenvalues of the full-resolution covariance within {meta['feature_radius_m']} m divided by their sum.
- Spatial transform net on xyz, three EdgeConv blocks (k = 12, 32 channels; the first on
  the xyz kNN graph, the next two on graphs rebuilt in their own feature space),
  concatenation, a 128-wide embedding max-pooled into a global context, a shared MLP
  (64, 32) and one logit per point; bar points at sigmoid > {bcfg.threshold}.
- Loss: binary cross-entropy with positives weighted by {meta['pos_weight']:.2f} (square root of
  the negative/positive ratio in an epoch's ROIs); plate and nut points are negatives.
- Inference: the same even sampling per ROI, every other ROI point takes its nearest
  sample's probability, overlapping ROIs are averaged.

## Data
- Simulator (`compute.synthetic`), short drives (`SimConfig.small`) scanned at the
  paper-sized preset's density (angular step drawn per seed in 0.10-0.16 deg), all
  distractors on, the sprayed liner rounded at {stages[-1]['shotcrete_round_m']:g} m (`--shotcrete-round`; 0: it copies the
  rock's creases). Last run: training seeds {seeds_text(seeds)} ({len(seeds)} scans), validation seeds
  {seeds_text(meta['val_seeds'])}; both disjoint from the evaluation seeds
  (101, 201-203, 301, ...), which `train-bolts` refuses.
- ROIs: {meta['train_rois']:,} training ROIs, of which {meta['train_bolt_rois']:,} hold a bolt bar
  (>= 5 bar points) and {meta['train_free_rois']:,} none; each epoch uses every bolt ROI and a fresh
  random draw of bolt-free ones.{hard_desc} {meta['val_rois']:,} validation ROIs: {val_desc}.
- Augmentation: a random 3-D rotation per sample (bolts stand in roofs and walls at any
  angle), 4 mm jitter.
- Candidate recall on these scans (bolts with >= 20 raw bar points whose bar lies >= 90 %
  inside the ROIs): {meta['candidate_recall_mean'] if meta['candidate_recall_mean'] is None else f"{meta['candidate_recall_mean']:.3f}"}.

## Training
{len(hist)} epochs in all ({' + '.join(str(st['epochs']) for st in stages)}), batch {meta['batch']}, Adam with a one-cycle schedule per run (max lr {', '.join(str(st['lr']) for st in stages)}),
torch {meta['torch']} (last run on {meta.get('threads', 2)} thread(s)): data {meta['data_seconds'] / 60:.1f} min (simulation + preprocessing + ROI
cutting; scans are cached per seed, so a cached seed costs only the cut), training {sum(h['seconds'] for h in hist) / 60:.1f} min (sum of epoch times).

![loss curve]({png_link})

{mixed}| run | epoch | train loss | val loss | val IoU | val precision | val recall | s |
|---|---|---|---|---|---|---|---|
{rows}

Validation (bar points of the validation ROIs, plate/nut ignored, inference path):
IoU {last.get('val_iou', 0):.3f}, precision {last.get('val_precision', 0):.3f}, recall {last.get('val_recall', 0):.3f}.

{MARK}{tail}"""
    atomic_write_text(path, text)
