"""Support assessment: which bolts sit inside which joint-set cones, and which joint
planes each bolt's embedded bar crosses.

Public API (used by the pipeline, the viewer's what-if path and the gRPC EvaluateLayout):

``assess(sets, planes, bolts, config=AssessmentConfig(), *, reference=False) -> AssessmentOutcome``
    Pure function over ``compute.model`` objects (lists of ``JointSet``, ``Plane``,
    ``Bolt``; input frame). Returns ``AssessmentOutcome`` with ``.assessment`` (the
    ``compute.model.Assessment`` block: cone half-angle, bolt length, persistence margin,
    bolts outside all cones, unsupported sets, per-set bolt and crossing counts, every
    ``Crossing`` with beta = 90 - psi and depth along the bar) and ``.per_bolt``
    ({bolt id: ``BoltOutcome``} with crossed_plane_ids / crossed_set_ids /
    inside_cone_set_ids and psi per set). Removed bolts (status "removed") are ignored.
    ``reference=True`` runs the plain loop implementation instead of the vectorised one.
``apply_assessment(result, outcome) -> Result``
    Writes an outcome into a ``Result`` in place (assessment block and per-bolt lists).
``assess_result(result, config=AssessmentConfig()) -> AssessmentOutcome``
    ``assess`` on a result's own sets/planes/bolts followed by ``apply_assessment``.
``assessment_stage(ctx, cfg)``
    The pipeline stage (``compute.pipeline.STAGES``).

Definitions: see ``compute.assessment.core`` (tests) and ``compute.assessment.geometry``
(bar segment, outlines). Bolt length = ``Bolt.length_m`` when set, else
``config.bolt_length_m``; the embedded bar is (length - exposed length) from the collar.
"""
from __future__ import annotations

from compute.config import AssessmentConfig
from compute.model import Bolt, JointSet, Plane, Result

from .geometry import bolt_arrays, choose_origin, plane_arrays, set_arrays
from .outcome import AssessmentOutcome, BoltOutcome, apply_assessment, build_outcome

__all__ = ["assess", "assess_result", "apply_assessment", "assessment_stage",
           "AssessmentOutcome", "BoltOutcome"]


def assess(sets: list[JointSet] | None, planes: list[Plane] | None, bolts: list[Bolt] | None,
           config: AssessmentConfig | None = None, *, reference: bool = False) -> AssessmentOutcome:
    """Cone and crossing tests for a bolt layout (see the module docstring)."""
    config = config if config is not None else AssessmentConfig()
    config.validate()
    sets, planes, bolts = list(sets or []), list(planes or []), list(bolts or [])
    origin = choose_origin(planes, bolts)
    sa = set_arrays(sets)
    pa = plane_arrays(planes, origin)
    ba = bolt_arrays(bolts, origin, config.bolt_length_m)
    if reference:
        from .reference import raw_tests_reference as run
    else:
        from .core import raw_tests as run
    raw = run(ba, sa, pa, float(config.persistence_margin_m))
    return build_outcome(raw, sa, pa, ba, origin, config)


def assess_result(result: Result, config: AssessmentConfig | None = None) -> AssessmentOutcome:
    """Assess ``result``'s own layout and write the answer into it (in place)."""
    outcome = assess(result.sets, result.planes, result.bolts, config)
    apply_assessment(result, outcome)
    return outcome


def assessment_stage(ctx, cfg: AssessmentConfig) -> None:
    """Pipeline stage: fills ``result.assessment`` and the per-bolt lists.

    Needs joint sets and bolts; when either stage produced nothing (None), the
    assessment stays absent and a message says why. Missing planes only skip crossings.
    """
    r = ctx.result
    missing = [name for name, v in (("joint sets", r.sets), ("bolts", r.bolts)) if v is None]
    if missing:
        r.messages.append(f"assessment skipped: no {' and no '.join(missing)} in the result")
        return
    if r.planes is None:
        r.messages.append("assessment: no joint planes, so no crossing test")
    outcome = assess_result(r, cfg)
    a = outcome.assessment
    ctx.progress("assessment", 1.0, f"{len(a.bolts_outside_all_cones)} bolts outside all cones, "
                                     f"{len(a.unsupported_set_ids)} unsupported sets, {len(a.crossings)} crossings")
