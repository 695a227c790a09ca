"""Distractors that fool naive bolt detectors (filled in phase 2)."""
from __future__ import annotations


def build_distractors(rng, cfg, frame, prof, scene):
    return [], []
