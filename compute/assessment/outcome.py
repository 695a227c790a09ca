"""The assessment's answer: the ``Assessment`` block plus per-bolt lists, built the same
way from the raw test results of either implementation (fast or reference)."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from compute.config import AssessmentConfig
from compute.model import Assessment, Crossing, Result

from .geometry import BoltArrays, PlaneArrays, SetArrays


@dataclass
class BoltOutcome:
    """One active bolt: ids of crossed planes/sets (crossed planes in order of depth),
    sets whose cone holds it, and psi (deg, axial angle between axis and each set pole)."""

    bolt_id: int
    crossed_plane_ids: list[int] = field(default_factory=list)
    crossed_set_ids: list[int] = field(default_factory=list)
    inside_cone_set_ids: list[int] = field(default_factory=list)
    psi_deg: dict[int, float] = field(default_factory=dict)

    @property
    def outside_all_cones(self) -> bool:
        return not self.inside_cone_set_ids


@dataclass
class AssessmentOutcome:
    """``assessment``: the results-contract block; ``per_bolt``: active bolts by id
    (removed bolts are absent)."""

    assessment: Assessment
    per_bolt: dict[int, BoltOutcome]


@dataclass
class RawTests:
    """Raw output of the cone and crossing tests over B bolts, S sets, P planes.

    psi: (B, S) deg; cross_bolt, cross_plane: (K,) indices into the bolt/plane arrays;
    depth: (K,) m along the bar from the collar; beta: (K,) deg; point: (K, 3) local frame.
    """

    psi: np.ndarray
    cross_bolt: np.ndarray
    cross_plane: np.ndarray
    depth: np.ndarray
    beta: np.ndarray
    point: np.ndarray


def build_outcome(raw: RawTests, sa: SetArrays, pa: PlaneArrays, ba: BoltArrays,
                  origin: np.ndarray, config: AssessmentConfig) -> AssessmentOutcome:
    half = config.cone_half_angle_deg
    inside = raw.psi <= half  # (B, S)
    set_ids = sa.ids.tolist()
    per_bolt: dict[int, BoltOutcome] = {}
    for i, bid in enumerate(ba.ids.tolist()):
        per_bolt[bid] = BoltOutcome(
            bolt_id=bid,
            inside_cone_set_ids=[set_ids[j] for j in np.nonzero(inside[i])[0]],
            psi_deg={set_ids[j]: round(float(raw.psi[i, j]), 6) for j in range(len(set_ids))},
        )
    order = np.lexsort((raw.depth, ba.ids[raw.cross_bolt])) if len(raw.depth) else np.zeros(0, int)
    crossings: list[Crossing] = []
    point = raw.point + origin
    for k in order:
        b, p = int(raw.cross_bolt[k]), int(raw.cross_plane[k])
        bid, pid, sid = int(ba.ids[b]), int(pa.ids[p]), int(pa.set_ids[p])
        crossings.append(Crossing(bolt_id=bid, plane_id=pid, set_id=sid,
                                  beta_deg=round(float(raw.beta[k]), 6),
                                  depth_m=round(float(raw.depth[k]), 6),
                                  point=[float(c) for c in point[k]]))
        ob = per_bolt[bid]
        ob.crossed_plane_ids.append(pid)
        if sid not in ob.crossed_set_ids:
            ob.crossed_set_ids.append(sid)
    for ob in per_bolt.values():
        ob.crossed_set_ids.sort()
    per_set = {str(s): int(inside[:, j].sum()) for j, s in enumerate(set_ids)}
    per_set_cross = {str(s): 0 for s in set_ids}
    for c in crossings:
        per_set_cross[str(c.set_id)] = per_set_cross.get(str(c.set_id), 0) + 1
    assessment = Assessment(
        cone_half_angle_deg=float(half),
        bolt_length_m=float(config.bolt_length_m),
        persistence_margin_m=float(config.persistence_margin_m),
        bolts_outside_all_cones=sorted(b for b, o in per_bolt.items() if o.outside_all_cones),
        unsupported_set_ids=[s for s in set_ids if per_set[str(s)] == 0],
        per_set_bolt_count=per_set,
        crossings=crossings,
        per_set_crossing_count=per_set_cross,
    )
    return AssessmentOutcome(assessment, per_bolt)


def apply_assessment(result: Result, outcome: AssessmentOutcome) -> Result:
    """Write ``outcome`` into ``result`` in place (``result.assessment`` and each bolt's
    crossed_plane_ids / crossed_set_ids / inside_cone_set_ids; removed bolts get empty
    lists) and return ``result``."""
    result.assessment = outcome.assessment
    for b in result.bolts or []:
        o = outcome.per_bolt.get(b.id) if b.status != "removed" else None
        b.crossed_plane_ids = list(o.crossed_plane_ids) if o else []
        b.crossed_set_ids = list(o.crossed_set_ids) if o else []
        b.inside_cone_set_ids = list(o.inside_cone_set_ids) if o else []
    return result
