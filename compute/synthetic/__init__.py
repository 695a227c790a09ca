"""Synthetic terrestrial-laser-scan simulator of a bolted mine drive, with ground truth.

``simulate(SimConfig.small(seed=1))`` -> ``SimOutput``; ``write_sim(folder, sim)`` writes
scan.ply, labels.ply and gt.json. See docs/ground-truth.md.
"""
from compute.synthetic.config import (BEDDING_FABRIC, FABRICS, PAPER_FABRIC, JointSetSpec,
                                      SimConfig)
from compute.synthetic.simulate import SimOutput, simulate, write_sim

__all__ = ["SimConfig", "JointSetSpec", "PAPER_FABRIC", "BEDDING_FABRIC", "FABRICS",
           "simulate", "write_sim", "SimOutput"]
