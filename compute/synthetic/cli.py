"""``rocksupport simulate OUT``: generate a synthetic scan with ground truth into OUT."""
from __future__ import annotations

import argparse


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("out", metavar="OUT", help="output folder (scan.ply, labels.ply, gt.json)")
    p.add_argument("--seed", type=int, default=0, help="random seed (same seed, same bytes on one machine)")
    p.add_argument("--preset", choices=("small", "paper"), default="small",
                   help="small: <1 M points in seconds; paper: ~21 M points, ~115 bolts")
    p.add_argument("--fabric", choices=("paper", "bedding"), default="paper",
                   help="joint sets: paper Scan-1 (6 sets) or bedding (flat bedding + cross set)")
    p.add_argument("--no-bolts", action="store_true", help="no rock bolts")
    p.add_argument("--no-distractors", action="store_true", help="no duct, cables, pipes, mesh ...")
    p.add_argument("--open-end", action="store_true", help="no closed face at the far end")
    p.add_argument("--shotcrete", type=float, metavar="F", help="shotcrete share 0..1 (1: no bare rock)")
    p.add_argument("--shotcrete-round", type=float, metavar="M",
                   help="the spray rounds the liner's edges at this scale (default 0.05; 0: the "
                        "liner copies the rock's creases, the default before 2026-12-18)")
    p.add_argument("--length", type=float, metavar="M", help="drive length (m)")
    p.add_argument("--width", type=float, metavar="M", help="drive width (m)")
    p.add_argument("--height", type=float, metavar="M", help="drive height to the crown (m)")
    p.add_argument("--trend", type=float, metavar="DEG", help="drive azimuth (deg)")
    p.add_argument("--stations", type=int, metavar="N", help="number of scanner stations")
    p.add_argument("--step", type=float, metavar="DEG", help="scanner angular step (deg)")
    p.add_argument("--noise", type=float, metavar="M", help="range noise sigma (m)")
    p.add_argument("--offset", type=float, nargs=3, metavar=("E", "N", "Z"),
                   help="mine-grid offset added to all coordinates")


def config_from_args(args):
    from compute.synthetic.config import FABRICS, SimConfig

    over = {"fabric": FABRICS[args.fabric], "bolts": not args.no_bolts,
            "distractors": not args.no_distractors, "closed_face": not args.open_end}
    for opt, key in (("shotcrete", "shotcrete_fraction"), ("shotcrete_round", "shotcrete_round_m"),
                     ("length", "length_m"), ("width", "width_m"), ("height", "height_m"), ("trend", "trend_deg"),
                     ("stations", "stations"), ("step", "angular_step_deg"),
                     ("noise", "range_noise_m"), ("offset", "offset")):
        val = getattr(args, opt)
        if val is not None:
            over[key] = tuple(val) if opt == "offset" else val
    if args.length is not None and args.preset == "small":
        over.setdefault("bolted_to_m", max(args.length - 2.0, 1.0))
    maker = SimConfig.paper if args.preset == "paper" else SimConfig.small
    return maker(seed=args.seed, **over)


def main(args) -> int:
    import time
    from pathlib import Path

    from compute.errors import InputError
    from compute.synthetic.simulate import simulate, write_sim

    if Path(args.out).exists() and not Path(args.out).is_dir():
        raise InputError(f"output folder {args.out}: exists and is not a folder")
    cfg = config_from_args(args)
    t0 = time.perf_counter()
    sim = simulate(cfg)
    t1 = time.perf_counter()
    paths = write_sim(args.out, sim)
    t2 = time.perf_counter()
    st = sim.gt.stats
    cc = st["class_counts"]
    print(f"simulated {cfg.name} drive, seed {cfg.seed}: {st['points']:,} points "
          f"({st['mixed_pixels']:,} mixed pixels), {st['bolts']} bolts, "
          f"{len(sim.gt.sets)} sets, {st['faces']} faces "
          f"({sum(f.area_m2 > 0.5 for f in sim.gt.faces)} over 0.5 m2)")
    print("  classes: " + ", ".join(f"{k} {v:,}" for k, v in cc.items()))
    print("  times: " + ", ".join(f"{k} {v:.1f}s" for k, v in sim.timings.items())
          + f", write {t2 - t1:.1f}s")
    for k, p in paths.items():
        print(f"  {k}: {p}")
    return 0
