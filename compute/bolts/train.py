"""``rocksupport train-bolts``: train the bolt segmenter on simulated scans, on the CPU.

Seeds are disjoint from every evaluation seed (training 1000-1099 by default). Each seed's
labelled ROIs are cached under ``--cache`` so a rerun skips the simulation. Writes the
weights (``--out``) and the model card ``docs/models/bolt-dgcnn.md`` with its loss curve.
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

DEFAULT_OUT = Path(__file__).parent / "weights" / "bolt_dgcnn.pt"
DOCS = Path(__file__).resolve().parents[2] / "docs" / "models"


def _seeds(text: str) -> list[int]:
    """'1000-1039,1050' -> [1000, ..., 1039, 1050]; an InputError names a malformed part."""
    from compute.errors import InputError

    out = []
    for part in text.split(","):
        part = part.strip()
        try:
            if "-" in part:
                a, b = part.split("-")
                if int(b) < int(a):
                    raise ValueError
                out += list(range(int(a), int(b) + 1))
            elif part:
                out.append(int(part))
        except ValueError:
            raise InputError(f"seeds {text!r}: {part!r} is not a seed or a range A-B with A <= B") from None
    if not out:
        raise InputError(f"seeds {text!r}: no seed given")
    return out


def seeds_text(seeds) -> str:
    """[1000, ..., 1039, 1100, 1101] -> '1000-1039,1100-1101': the shortest text ``_seeds``
    reads back as the same list (runs of consecutive seeds as ranges, in the list's order)."""
    from itertools import groupby

    parts = []
    for _, run in groupby(enumerate(map(int, seeds)), lambda t: t[1] - t[0]):
        run = [s for _, s in run]
        parts.append(f"{run[0]}-{run[-1]}" if len(run) > 1 else str(run[0]))
    return ",".join(parts)


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default=str(DEFAULT_OUT), help="weights file to write (default: the committed one)")
    p.add_argument("--seeds", default="1000-1007", help="training simulator seeds, e.g. 1000-1035")
    p.add_argument("--val-seeds", default="1090", help="validation seeds (also disjoint from evaluation)")
    p.add_argument("--epochs", type=int, default=5)
    p.add_argument("--n-points", type=int, default=512, help="points per ROI sample")
    p.add_argument("--batch", type=int, default=32)
    p.add_argument("--lr", type=float, default=2e-3)
    p.add_argument("--neg-ratio", type=float, default=1.5, help="bolt-free ROIs per bolt ROI per epoch")
    p.add_argument("--cache", default=str(Path.home() / ".cache" / "rocksupport" / "bolt_rois"),
                   help="folder for the per-seed labelled ROI cache")
    p.add_argument("--card", default=str(DOCS / "bolt-dgcnn.md"), help="model card to write ('' = none)")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--init", default=None, help="start from these weights (continue a run) instead of at random")
    p.add_argument("--hard-neg-ratio", type=float, default=0.0,
                   help="hard bolt-free ROIs per bolt ROI per epoch, on top of --neg-ratio: ROIs that the "
                        "--init weights label as bar (hard-negative mining; 0: off)")
    p.add_argument("--hard-min-points", type=int, default=5,
                   help="a bolt-free ROI is hard when the --init weights put at least this many of its "
                        "sampled points above the threshold")
    p.add_argument("--hard-pos-ratio", type=float, default=0.0,
                   help="hard bolt ROIs per bolt ROI per epoch: ROIs in which the --init weights label less "
                        "than --hard-pos-recall of the bar samples as bar (0: off)")
    p.add_argument("--hard-pos-recall", type=float, default=0.8)
    p.add_argument("--thin", type=float, default=0.0, metavar="P",
                   help="thinning augmentation: share P of the training samples keep only a random "
                        "--thin-keep share of their ROI's points (eigenvalues recomputed; 0: off)")
    p.add_argument("--thin-keep", default="0.35-1.0", metavar="LO-HI",
                   help="range of the share of points a thinned ROI keeps")
    p.add_argument("--protrusion", action="store_true",
                   help="ROIs also from the protrusion candidates (bolts.protrusion, off by default)")
    p.add_argument("--shotcrete-round", type=float, default=None, metavar="M",
                   help="simulate the drives with this liner rounding (m, as `simulate --shotcrete-round`; "
                        "default: the simulator's, 0.05)")


STAGE_KEYS = ("train_seeds", "val_seeds", "prefilter", "neg_ratio", "protrusion", "shotcrete_round_m")
HARD_KEYS = ("hard_neg_ratio", "hard_min_points", "hard_pos_ratio", "hard_pos_recall")  # a stage recorded without them mined nothing


def _thin(args) -> tuple[float, float, float] | None:
    """(probability, lowest, highest keep share) from --thin / --thin-keep; None when off."""
    from compute.errors import InputError

    p = float(getattr(args, "thin", 0.0) or 0.0)
    if p == 0:
        return None
    try:
        lo, hi = (float(v) for v in str(args.thin_keep).split("-"))
    except ValueError:
        raise InputError(f"--thin-keep={args.thin_keep!r}: expected LO-HI, e.g. 0.35-1.0") from None
    if not (0 < p <= 1 and 0 < lo <= hi <= 1):
        raise InputError(f"--thin={p} / --thin-keep={args.thin_keep}: need 0 < P <= 1 and 0 < LO <= HI <= 1")
    return p, lo, hi


def stages_of(pm: dict) -> list[dict]:
    """Every training run behind the weights whose metadata is ``pm``, oldest first: its
    earlier stages, then its own run. Each stage carries its epochs, lr, history and
    data (``STAGE_KEYS``); a stage recorded before those keys existed inherits them from
    the weights file that carried it (``prefilter`` False: it predates the prefilter)."""
    own = {k: pm.get(k) for k in STAGE_KEYS}
    own["prefilter"] = bool(pm.get("prefilter", False))
    own["shotcrete_round_m"] = float(pm.get("shotcrete_round_m", 0.0))  # not recorded: before the rounded liner
    no_hard = {"hard_neg_ratio": 0.0, "hard_min_points": None, "hard_pos_ratio": 0.0, "hard_pos_recall": None}
    out = []
    for st in list(pm.get("stages") or []):
        out.append({**own, "protrusion": False, **no_hard, **st})  # recorded without it: before it
    out.append({"epochs": pm.get("epochs"), "lr": pm.get("lr"), "history": pm.get("history", []), **own,
                **no_hard, **{k: pm[k] for k in HARD_KEYS if k in pm}})
    return out


def load_model_meta(path) -> dict:
    from compute.bolts.dgcnn import load_model

    return load_model(path)[1]


# ---- data --------------------------------------------------------------------------------
def candidate_key(bcfg) -> str:
    """Short text naming every BoltsConfig field that shapes the ROIs (cache file names)."""
    import hashlib

    fields = ["prefilter", "curvature_percentile", "linearity_percentile", "roi_radius_m",
              "roi_feature_radius_m", "min_component_points", "candidate_link_m", "roi_spacing_m"]
    fields += sorted(k for k in bcfg.__dataclass_fields__ if k.startswith("bar_"))
    if getattr(bcfg, "protrusion", False):  # off: the same ROIs, and key, as before the option existed
        fields += sorted(k for k in bcfg.__dataclass_fields__ if k.startswith("protrusion"))
    text = ",".join(f"{k}={getattr(bcfg, k)!r}" for k in fields)
    return hashlib.sha1(text.encode()).hexdigest()[:10]


def load_seed(seed: int, cache: Path, bcfg, kind: str = "train", shotcrete_round_m: float | None = None) -> dict:
    """Compact labelled ROIs of one seed: pool xyz/feat/class and ROI member lists (cached).
    ``shotcrete_round_m``: the simulated liner (None: the simulator's default)."""
    import numpy as np

    from compute.bolts.dataset import liner_tag

    # v7: cut from prepared_v4 scans (the liner in the name)
    f = cache / f"{kind}_{seed}{liner_tag(shotcrete_round_m)}_{candidate_key(bcfg)}_v7.npz"
    if f.is_file():
        z = np.load(f, allow_pickle=False)
        d = {k: z[k] for k in z.files}
    else:
        from compute.bolts.dataset import candidate_recall, scan_rois

        s = scan_rois(seed, bcfg, kind, cache=cache, shotcrete_round_m=shotcrete_round_m)
        lens = np.array([len(m) for m in s.rois.members], dtype=np.int64)
        d = {
            "pool_xyz": s.rois.pool_xyz.astype(np.float32), "pool_feat": s.rois.pool_feat,
            "pool_class": s.pool_class.astype(np.int8), "centres": s.rois.centres.astype(np.float32),
            "members": np.concatenate(s.rois.members + [np.zeros(0, np.int64)]).astype(np.int32),
            "lens": lens, "recall": np.array([candidate_recall(s)["recall"] or np.nan]),
        }
        cache.mkdir(parents=True, exist_ok=True)
        tmp = f.with_suffix(".tmp.npz")
        np.savez(tmp, **d)
        tmp.replace(f)
    d["starts"] = np.concatenate([[0], np.cumsum(d["lens"])])
    return d


def _samples(d: dict, radius: float, n: int, voxel: float, rng, rois: list[int],
             thin: tuple[float, float, float] | None = None, feature_radius: float = 0.025):
    """Stack network inputs (B, 6, n) and labels (B, n) for ROI indices ``rois`` of seed data d.

    ``thin`` (probability, lowest and highest keep fraction): with that probability an
    ROI is first thinned to a random share of its points (a scan from farther away) and
    its eigenvalues are computed again (``feature_radius``, m) from the points kept."""
    import numpy as np

    from compute.bolts.roi import normalised_eigenvalues, sample_roi
    from compute.model import CLASS_ID

    xs, ys = [], []
    for r in rois:
        mem = d["members"][d["starts"][r]:d["starts"][r + 1]]
        feat = None
        if thin is not None and thin[0] > 0 and rng.random() < thin[0]:
            kept = mem[rng.random(len(mem)) < rng.uniform(thin[1], thin[2])]
            if len(kept) >= 3:
                mem = kept
                feat = normalised_eigenvalues(d["pool_xyz"][mem], d["pool_xyz"][mem], feature_radius)
        pick = sample_roi(d["pool_xyz"][mem].astype(np.float64), n, voxel, rng)
        sel = mem[pick]
        xyz = (d["pool_xyz"][sel] - d["centres"][r]) / radius
        xs.append(np.concatenate([xyz, d["pool_feat"][sel] if feat is None else feat[pick]], 1).T)
        ys.append((d["pool_class"][sel] == CLASS_ID["bolt"]).astype(np.float32))
    return np.stack(xs).astype(np.float32), np.stack(ys)


def _random_rotations(rng, b: int):
    import numpy as np

    q = rng.normal(size=(b, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], 1).astype(np.float32)


def roi_split(d: dict, min_bar: int = 5):
    """(bolt ROI indices, bolt-free ROI indices) of one seed's data."""
    import numpy as np

    from compute.model import CLASS_ID

    bar = (d["pool_class"] == CLASS_ID["bolt"])[d["members"]]
    per = np.add.reduceat(bar.astype(np.int64), d["starts"][:-1]) if len(bar) else np.zeros(0, np.int64)
    per = np.where(d["lens"] > 0, per, 0)
    return np.flatnonzero(per >= min_bar), np.flatnonzero((per == 0) & (d["lens"] > 0))


# ---- validation --------------------------------------------------------------------------
def val_subset(d: dict, free_per_bolt: float = 3.0, seed: int = 7) -> dict:
    """Seed data d restricted to its bolt ROIs plus a fixed random draw of
    ``free_per_bolt`` bolt-free ROIs per bolt ROI (validation every epoch stays cheap)."""
    import numpy as np

    p, q = roi_split(d)
    rng = np.random.default_rng(seed)
    q = rng.choice(q, min(len(q), int(free_per_bolt * max(len(p), 1))), replace=False)
    keep = np.sort(np.concatenate([p, q]))
    mem = [d["members"][d["starts"][r]:d["starts"][r + 1]] for r in keep]
    out = dict(d)
    out["centres"], out["lens"] = d["centres"][keep], d["lens"][keep]
    out["members"] = np.concatenate(mem + [np.zeros(0, np.int32)])
    out["starts"] = np.concatenate([[0], np.cumsum(out["lens"])])
    return out


def point_metrics(model, data: list[dict], bcfg, n: int, voxel: float) -> dict:
    """Pool-level bar IoU/precision/recall with the inference path (plate/nut ignored)."""
    import numpy as np

    from compute.bolts.infer import predict_pool
    from compute.bolts.roi import RoiSet
    from compute.model import CLASS_ID

    inter = pred_n = true_n = union = 0
    for d in data:
        members = [d["members"][d["starts"][r]:d["starts"][r + 1]].astype(np.int64) for r in range(len(d["lens"]))]
        rois = RoiSet(d["centres"].astype(np.float64), bcfg.roi_radius_m, np.arange(len(d["pool_xyz"])),
                      d["pool_xyz"].astype(np.float64), d["pool_feat"], members)
        p = predict_pool(model, rois, n, voxel) > bcfg.threshold
        keep = d["pool_class"] != CLASS_ID["plate_nut"]
        t = (d["pool_class"] == CLASS_ID["bolt"]) & keep
        p = p & keep
        inter += int((p & t).sum())
        union += int((p | t).sum())
        pred_n += int(p.sum())
        true_n += int(t.sum())
    return {"iou": inter / max(union, 1), "precision": inter / max(pred_n, 1), "recall": inter / max(true_n, 1)}


# ---- hard-negative mining ------------------------------------------------------------------
def mine_hard(model, data: list[dict], items: list[tuple[int, int]], n: int, voxel: float, radius: float,
              threshold: float = 0.5, batch: int = 64, seed: int = 3, bar_recall: bool = False):
    """Per ROI ``(seed index, ROI index)`` of ``items``: how many of its ``n`` evenly spread
    samples the model puts above ``threshold`` (one fixed draw, no augmentation) -> (len(items),);
    with ``bar_recall`` the share of its bar samples above ``threshold`` instead (float)."""
    import numpy as np
    import torch

    rng = np.random.default_rng(seed)
    out = np.zeros(len(items), dtype=np.float64 if bar_recall else np.int64)
    model.eval()
    with torch.inference_mode():
        for b in range(0, len(items), batch):
            part = items[b:b + batch]
            xy = [_samples(data[i], radius, n, voxel, rng, [r]) for i, r in part]
            x, y = np.concatenate([a for a, _ in xy]), np.concatenate([c for _, c in xy])
            p = torch.sigmoid(model(torch.from_numpy(x))).numpy() > threshold
            if bar_recall:
                out[b:b + len(part)] = (p & (y > 0.5)).sum(1) / np.maximum((y > 0.5).sum(1), 1)
            else:
                out[b:b + len(part)] = p.sum(1)
    return out


# ---- training ----------------------------------------------------------------------------
def train(train_data: list[dict], val_data: list[dict], bcfg, epochs: int, n: int, batch: int, lr: float,
          neg_ratio: float, voxel: float = 0.01, seed: int = 0, log=print, on_epoch=None, init=None,
          hard_neg_ratio: float = 0.0, hard_min_points: int = 5, stats: dict | None = None,
          hard_pos_ratio: float = 0.0, hard_pos_recall: float = 0.8,
          thin: tuple[float, float, float] | None = None):
    """Train a BoltDGCNN; returns (model, history list of per-epoch dicts, pos_weight).
    ``on_epoch(model, hist, pos_weight)`` runs after every epoch (checkpoints).

    With ``hard_neg_ratio`` > 0 (needs ``init``) the bolt-free ROIs that the initial weights
    label as bar (>= ``hard_min_points`` samples above 0.5: rock protrusions, edges,
    distractors) are mined once before the first epoch, and every epoch adds a draw of
    ``hard_neg_ratio`` x (bolt ROIs) of them to the usual random draw; ``stats`` (a dict)
    receives the mining counts. ``hard_pos_ratio`` likewise adds bolt ROIs in which the
    initial weights find less than ``hard_pos_recall`` of the bar samples. ``thin``: the
    thinning augmentation of ``_samples`` (None: off)."""
    import numpy as np
    import torch

    from compute.bolts.dgcnn import BoltDGCNN, weighted_bce
    from compute.model import CLASS_ID

    rng = np.random.default_rng(seed)
    torch.manual_seed(seed)
    splits = [roi_split(d) for d in train_data]
    pos = [(i, r) for i, (p, _) in enumerate(splits) for r in p]
    neg = [(i, r) for i, (_, q) in enumerate(splits) for r in q]
    bar = sum(int((d["pool_class"] == CLASS_ID["bolt"]).sum()) for d in train_data)
    # positive weight from the share of bar points in a sampled epoch's ROIs
    probe = [pos[j] for j in rng.choice(len(pos), min(len(pos), 200), replace=False)]
    frac = np.mean([_samples(train_data[i], bcfg.roi_radius_m, n, voxel, rng, [r])[1].mean() for i, r in probe])
    n_neg = int(min(len(neg), neg_ratio * len(pos)))
    if (hard_neg_ratio > 0 or hard_pos_ratio > 0) and not init:
        from compute.errors import InputError

        flag = "--hard-neg-ratio" if hard_neg_ratio > 0 else "--hard-pos-ratio"
        raise InputError(f"{flag} needs --init (the weights that mine the hard ROIs)")
    if init:
        from compute.bolts.dgcnn import load_model

        model = load_model(init)[0]
    else:
        model = BoltDGCNN()
    hard, n_hard = [], 0
    if hard_neg_ratio > 0:
        t0 = time.perf_counter()
        cnt = mine_hard(model, train_data, neg, n, voxel, bcfg.roi_radius_m, bcfg.threshold)
        hard = [neg[j] for j in np.flatnonzero(cnt >= hard_min_points)]
        n_hard = int(round(hard_neg_ratio * len(pos))) if hard else 0
        log(f"hard negatives: {len(hard)} of {len(neg)} bolt-free ROIs with >= {hard_min_points} samples "
            f"labelled bar ({n_hard}/epoch, {time.perf_counter() - t0:.0f} s)")
        if stats is not None:
            stats.update(hard_rois=len(hard), hard_per_epoch=n_hard, mined_rois=len(neg),
                         mined_hist={str(k): int(np.sum(cnt >= k)) for k in (1, 5, 20, 50)},
                         mine_seconds=time.perf_counter() - t0)
    hard_pos, n_hard_pos = [], 0
    if hard_pos_ratio > 0:
        rec = mine_hard(model, train_data, pos, n, voxel, bcfg.roi_radius_m, bcfg.threshold, bar_recall=True)
        hard_pos = [pos[j] for j in np.flatnonzero(rec < hard_pos_recall)]
        n_hard_pos = int(round(hard_pos_ratio * len(pos))) if hard_pos else 0
        log(f"hard positives: {len(hard_pos)} of {len(pos)} bolt ROIs with bar recall < {hard_pos_recall} "
            f"({n_hard_pos}/epoch)")
        if stats is not None:
            stats.update(hard_pos_rois=len(hard_pos), hard_pos_per_epoch=n_hard_pos)
    # from the random draw only: the hard ROIs do not shift the balance towards recall
    frac_epoch = frac * len(pos) / (len(pos) + n_neg)
    pos_weight = float(np.clip((1 - frac_epoch) / max(frac_epoch, 1e-6), 1.0, 50.0) ** 0.5)
    log(f"train: {len(pos)} bolt ROIs, {len(neg)} bolt-free ROIs ({n_neg}/epoch), {bar} bar points; "
        f"pos_weight {pos_weight:.2f}")
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    steps = epochs * -(-(len(pos) + n_neg + n_hard + n_hard_pos) // batch)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=lr, total_steps=max(steps, 1), pct_start=0.15)
    hist = []
    for ep in range(epochs):
        t0 = time.perf_counter()
        model.train()
        items = pos + [neg[j] for j in rng.choice(len(neg), n_neg, replace=False)]
        for mined, k in ((hard, n_hard), (hard_pos, n_hard_pos)):  # the hard ROIs' draws on top
            if k:
                items += [mined[j] for j in rng.choice(len(mined), k, replace=k > len(mined))]
        order = rng.permutation(len(items))
        tot, cnt = 0.0, 0
        for b in range(0, len(order), batch):
            part = [items[j] for j in order[b:b + batch]]
            xs, ys = [], []
            for i in sorted({i for i, _ in part}):
                x, y = _samples(train_data[i], bcfg.roi_radius_m, n, voxel, rng, [r for k, r in part if k == i],
                                thin=thin, feature_radius=bcfg.roi_feature_radius_m)
                xs.append(x)
                ys.append(y)
            x, y = np.concatenate(xs), np.concatenate(ys)
            rot = _random_rotations(rng, len(x))
            x[:, :3] = np.einsum("bij,bjn->bin", rot, x[:, :3]) + rng.normal(0, 0.004, x[:, :3].shape)
            opt.zero_grad()
            loss = weighted_bce(model(torch.from_numpy(x)), torch.from_numpy(y), pos_weight)
            loss.backward()
            opt.step()
            sched.step()
            tot += loss.item() * len(x)
            cnt += len(x)
        model.eval()
        vm = point_metrics(model, val_data, bcfg, n, voxel) if val_data else {}
        h = {"epoch": ep + 1, "loss": tot / max(cnt, 1), "seconds": time.perf_counter() - t0, **{f"val_{k}": v for k, v in vm.items()}}
        with torch.no_grad():
            vl, vn = 0.0, 0
            for d in val_data:
                p, _ = roi_split(d)
                vr = np.random.default_rng(1)
                for b in range(0, len(p), batch):
                    x, y = _samples(d, bcfg.roi_radius_m, n, voxel, vr, list(p[b:b + batch]))
                    vl += weighted_bce(model(torch.from_numpy(x)), torch.from_numpy(y), pos_weight).item() * len(x)
                    vn += len(x)
            h["val_loss"] = vl / max(vn, 1)
        hist.append(h)
        log("epoch {epoch:2d}  loss {loss:.4f}  val_loss {val_loss:.4f}  val IoU {iou:.3f} P {p:.3f} R {r:.3f}  "
            "({seconds:.0f} s)".format(iou=h.get("val_iou", float("nan")), p=h.get("val_precision", float("nan")),
                                       r=h.get("val_recall", float("nan")), **h))
        if on_epoch is not None:
            on_epoch(model, hist, pos_weight)
    return model, hist, pos_weight


def loss_plot(hist: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ep = [h["epoch"] for h in hist]
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.4))
    ax[0].plot(ep, [h["loss"] for h in hist], "o-", label="train")
    ax[0].plot(ep, [h["val_loss"] for h in hist], "s-", label="validation (bolt ROIs)")
    ax[0].set_xlabel("epoch")
    ax[0].set_ylabel("weighted BCE")
    ax[0].legend()
    for k, lab in (("val_iou", "IoU"), ("val_precision", "precision"), ("val_recall", "recall")):
        ax[1].plot(ep, [h.get(k) for h in hist], "o-", label=lab)
    ax[1].set_xlabel("epoch")
    ax[1].set_ylabel("validation, bar points")
    ax[1].set_ylim(0, 1)
    ax[1].legend()
    fig.tight_layout()
    from compute.atomic import atomic_path

    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)


def main(args: argparse.Namespace) -> int:
    import numpy as np
    import torch

    from compute.bolts.dataset import liner_m
    from compute.bolts.dgcnn import save_model
    from compute.config import BoltsConfig
    from compute.errors import InputError

    torch.set_num_threads(args.threads)
    seeds, val_seeds = _seeds(args.seeds), _seeds(args.val_seeds)
    thin = _thin(args)  # a bad --thin-keep fails now, before minutes of data loading
    from compute.bolts.evaluate import EVAL_SEEDS

    clash = (set(seeds) | set(val_seeds)) & set(EVAL_SEEDS)
    if clash:
        raise InputError(f"--seeds/--val-seeds overlap the evaluation seeds {sorted(clash)}")
    if set(seeds) & set(val_seeds):
        raise InputError("--seeds and --val-seeds overlap")
    if args.epochs < 1:
        raise InputError(f"--epochs={args.epochs} must be >= 1")
    bcfg = BoltsConfig(protrusion=bool(getattr(args, "protrusion", False)))
    liner = liner_m(getattr(args, "shotcrete_round", None))
    cache = Path(args.cache)
    t0 = time.perf_counter()
    tr = []
    for s in seeds:
        tr.append(load_seed(s, cache, bcfg, shotcrete_round_m=liner))
        print(f"seed {s}: {len(tr[-1]['lens'])} ROIs ({time.perf_counter() - t0:.0f} s)", flush=True)
    # the prefilter leaves ~10 bolt-free ROIs per bolt ROI: validate on every ROI then
    va = [load_seed(s, cache, bcfg, shotcrete_round_m=liner) for s in val_seeds]
    va = va if bcfg.prefilter else [val_subset(d) for d in va]
    t_data = time.perf_counter() - t0
    t1 = time.perf_counter()
    pos = sum(len(roi_split(d)[0]) for d in tr)
    neg = sum(len(roi_split(d)[1]) for d in tr)
    recall = [float(d["recall"][0]) for d in tr + va if np.isfinite(d["recall"][0])]

    earlier_stages = []
    if args.init:
        pm = load_model_meta(args.init)
        earlier_stages = stages_of(pm)

    def meta_of(hist, pw):
        return {
            "n_points": args.n_points, "sample_voxel_m": 0.01, "roi_radius_m": bcfg.roi_radius_m,
            "feature_radius_m": bcfg.roi_feature_radius_m, "train_seeds": seeds, "val_seeds": val_seeds,
            "train_rois": int(sum(len(d["lens"]) for d in tr)), "train_bolt_rois": int(pos),
            "train_free_rois": int(neg), "val_rois": int(sum(len(d["lens"]) for d in va)),
            "epochs": args.epochs, "epochs_done": len(hist), "init": args.init,
            "stages": earlier_stages, "batch": args.batch, "lr": args.lr,
            "pos_weight": pw, "history": list(hist), "data_seconds": t_data,
            "train_seconds": time.perf_counter() - t1,
            "candidate_recall_mean": float(np.mean(recall)) if recall else None, "torch": str(torch.__version__),
            "threads": args.threads, "prefilter": bool(bcfg.prefilter), "val_all_rois": bool(bcfg.prefilter),
            "protrusion": bool(bcfg.prefilter and bcfg.protrusion),
            "neg_ratio": args.neg_ratio, "hard_neg_ratio": args.hard_neg_ratio,
            "hard_min_points": args.hard_min_points if args.hard_neg_ratio > 0 else None,
            "hard_pos_ratio": args.hard_pos_ratio,
            "hard_pos_recall": args.hard_pos_recall if args.hard_pos_ratio > 0 else None, **mine_stats,
            "thin": list(thin) if thin else None,
            "candidate_key": candidate_key(bcfg), "shotcrete_round_m": liner,
        }

    def checkpoint(model, hist, pw):  # a usable weights file after every epoch
        save_model(model, args.out, meta_of(hist, pw))

    mine_stats: dict = {}
    model, hist, pw = train(tr, va, bcfg, args.epochs, args.n_points, args.batch, args.lr, args.neg_ratio,
                            log=lambda m: print(m, flush=True), on_epoch=checkpoint, init=args.init,
                            hard_neg_ratio=args.hard_neg_ratio, hard_min_points=args.hard_min_points,
                            stats=mine_stats, hard_pos_ratio=args.hard_pos_ratio,
                            hard_pos_recall=args.hard_pos_recall, thin=thin)
    t_train = time.perf_counter() - t1
    meta = meta_of(hist, pw)
    save_model(model, args.out, meta)
    print(f"wrote {args.out} ({Path(args.out).stat().st_size / 1e6:.2f} MB); data {t_data:.0f} s, "
          f"training {t_train:.0f} s")
    if args.card:
        from compute.bolts.card import write_card

        write_card(Path(args.card), meta, model, bcfg)
        print(f"wrote {args.card}")
    return 0
