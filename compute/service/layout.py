"""EvaluateLayout: the assessment of a proposed bolt layout on a finished job's sets and
planes (``compute.assessment.assess``), with the job's assessment options unless the
request overrides them."""
from __future__ import annotations

import math

from compute import model as m
from compute.service import convert
from compute.service import errors as se


def assessment_config(job_options: dict, req_opts):
    from compute.config import AssessmentConfig
    from compute.errors import InputError

    cfg = AssessmentConfig()
    for k, v in (job_options or {}).get("assessment", {}).items():
        if hasattr(cfg, k):
            setattr(cfg, k, v)
    for k in ("cone_half_angle_deg", "bolt_length_m", "persistence_margin_m"):
        if req_opts is not None and req_opts.HasField(k):
            setattr(cfg, k, getattr(req_opts, k))
    try:
        cfg.validate()
    except InputError as e:
        raise se.invalid(f"EvaluateLayout: {e}") from None
    return cfg


def read_bolts(msgs) -> list[m.Bolt]:
    """Proto bolts -> model bolts; INVALID_ARGUMENT naming the bad bolt."""
    bolts, seen = [], set()
    for i, b in enumerate(msgs):
        missing = [f for f in ("collar", "axis") if not b.HasField(f)]
        if missing:
            raise se.invalid(f"EvaluateLayout: bolt #{i} (id {b.id}) has no {' / '.join(missing)}")
        if b.id in seen:
            raise se.invalid(f"EvaluateLayout: bolt id {b.id} appears twice")
        seen.add(b.id)
        for name in ("head", "centroid"):  # optional for a proposal: default to the collar
            if not b.HasField(name):
                getattr(b, name).CopyFrom(b.collar)
        bolt = convert.from_proto(m.Bolt, b)
        vals = bolt.collar + bolt.axis + [bolt.exposed_length_m] + ([bolt.length_m] if bolt.length_m else [])
        if not all(math.isfinite(v) for v in vals):
            raise se.invalid(f"EvaluateLayout: bolt id {b.id} has a non-finite coordinate or length")
        if math.hypot(*bolt.axis) < 1e-9:
            raise se.invalid(f"EvaluateLayout: bolt id {b.id} has a zero axis")
        bolts.append(bolt)
    return bolts


def evaluate(result: m.Result, job_options: dict, bolt_msgs, req_opts) -> tuple[list[m.Bolt], m.Assessment]:
    from compute.assessment import assess

    if result.sets is None:
        raise se.precondition("EvaluateLayout: this job's result has no joint sets")
    cfg = assessment_config(job_options, req_opts)
    bolts = read_bolts(bolt_msgs)
    outcome = assess(result.sets, result.planes, bolts, cfg)
    for b in bolts:
        o = outcome.per_bolt.get(b.id)
        if o is not None:
            b.crossed_plane_ids = list(o.crossed_plane_ids)
            b.crossed_set_ids = list(o.crossed_set_ids)
            b.inside_cone_set_ids = list(o.inside_cone_set_ids)
    return bolts, outcome.assessment
