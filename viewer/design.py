"""The viewer's what-if model: the bolt layout, its undo/redo history and its assessment.

No GUI code here: the viser app and the XR page both drive a :class:`DesignModel` and
listen to its changes, and the tests drive it directly. Bolts are ``compute.model.Bolt``
objects in the input frame; ``scene`` coordinates are input minus ``origin``.
"""
from __future__ import annotations

import copy
import dataclasses
import threading
import time
from typing import Callable

import numpy as np

from compute.config import AssessmentConfig
from compute.errors import InputError
from compute.model import Assessment, Bolt, Result
from compute.orientation import dip_dd_to_normal, trend_plunge_to_vector, unit

from .geometry import make_bolt, rotate_z_by_quat
from .surface import Surface

Evaluator = Callable[[list, list, list, AssessmentConfig], object]  # -> AssessmentOutcome
DEFAULT_EXPOSED_M = 0.15  # protrusion given to a new bolt


def local_evaluator(sets, planes, bolts, config):
    """The assessment in this process (compute.assessment.assess)."""
    from compute.assessment import assess

    return assess(sets, planes, bolts, config)


def scene_origin(xyz: np.ndarray) -> np.ndarray:
    """Scene origin (input frame): the cloud's bounding-box centre rounded to 1 m."""
    return np.round(0.5 * (xyz.min(axis=0) + xyz.max(axis=0)))


@dataclasses.dataclass
class Counts:
    """Summary of one layout's assessment."""

    bolts: int
    outside_all_cones: int
    unsupported_set_ids: list[int]
    per_set_bolt_count: dict[str, int]
    per_set_crossing_count: dict[str, int]


class DesignModel:
    """Layout + history + assessment over one result. Thread-safe (one lock)."""

    def __init__(self, result: Result, config: AssessmentConfig | None = None,
                 evaluator: Evaluator | None = None, origin=None):
        if result.points is None:
            raise InputError("viewer: the result has no point cloud")
        self.result = result
        self.config = config or AssessmentConfig()
        self.evaluate_fn = evaluator or local_evaluator
        self.sets = list(result.sets or [])
        self.planes = list(result.planes or [])
        self.plane_by_id = {p.id: p for p in self.planes}
        self.set_by_id = {s.id: s for s in self.sets}
        pts = result.points
        self.origin = np.asarray(origin if origin is not None else scene_origin(pts.xyz), dtype=np.float64)
        self.surface = Surface(pts.xyz - self.origin, pts.set_id, pts.plane_id, pts.bolt_id)
        self.base: list[Bolt] = [dataclasses.replace(b, status="asBuilt") for b in (result.bolts or [])]
        self.base_ids = {b.id for b in self.base}
        self.layout: list[Bolt] = copy.deepcopy(self.base)
        self._undo: list[list[Bolt]] = []
        self._redo: list[list[Bolt]] = []
        self._next_id = max([b.id for b in self.base], default=-1) + 1
        self.lock = threading.RLock()
        self.listeners: list[Callable[[str], None]] = []
        self.eval_ms = 0.0
        self.base_outcome = self._evaluate(self.base)
        self.outcome = self.base_outcome
        self._apply(self.outcome)

    # ---- assessment ----------------------------------------------------------------
    def _evaluate(self, bolts: list[Bolt]):
        t = time.perf_counter()
        out = self.evaluate_fn(self.sets, self.planes, bolts, self.config)
        self.eval_ms = (time.perf_counter() - t) * 1e3
        return out

    def _apply(self, outcome) -> None:
        for b in self.layout:
            o = outcome.per_bolt.get(b.id) if b.status != "removed" else None
            b.crossed_plane_ids = list(o.crossed_plane_ids) if o else []
            b.crossed_set_ids = list(o.crossed_set_ids) if o else []
            b.inside_cone_set_ids = list(o.inside_cone_set_ids) if o else []

    @property
    def assessment(self) -> Assessment:
        return self.outcome.assessment

    def counts(self, which: str = "proposal") -> Counts:
        """Summary counts of the as-built layout (``"asBuilt"``) or the current proposal."""
        out = self.base_outcome if which == "asBuilt" else self.outcome
        a = out.assessment
        return Counts(len(out.per_bolt), len(a.bolts_outside_all_cones), list(a.unsupported_set_ids),
                      dict(a.per_set_bolt_count), dict(a.per_set_crossing_count))

    def _changed(self, what: str) -> None:
        self.outcome = self._evaluate(self.active())
        self._apply(self.outcome)
        for fn in list(self.listeners):
            fn(what)

    # ---- queries -------------------------------------------------------------------
    def active(self) -> list[Bolt]:
        return [b for b in self.layout if b.status != "removed"]

    def bolt(self, bolt_id: int) -> Bolt:
        for b in self.layout:
            if b.id == bolt_id:
                return b
        raise KeyError(f"no bolt {bolt_id}")

    def length(self, b: Bolt) -> float:
        return b.length_m if b.length_m is not None else self.config.bolt_length_m

    def to_scene(self, p) -> np.ndarray:
        return np.asarray(p, dtype=np.float64) - self.origin

    def to_input(self, p) -> np.ndarray:
        return np.asarray(p, dtype=np.float64) + self.origin

    @property
    def modified(self) -> bool:
        return any(b.status != "asBuilt" for b in self.layout) or bool(self._undo)

    # ---- history -------------------------------------------------------------------
    def _push(self) -> None:
        self._undo.append(copy.deepcopy(self.layout))
        self._redo.clear()

    def undo(self) -> bool:
        with self.lock:
            if not self._undo:
                return False
            self._redo.append(self.layout)
            self.layout = self._undo.pop()
            self._changed("undo")
            return True

    def redo(self) -> bool:
        with self.lock:
            if not self._redo:
                return False
            self._undo.append(self.layout)
            self.layout = self._redo.pop()
            self._changed("redo")
            return True

    @property
    def can_undo(self) -> bool:
        return bool(self._undo)

    @property
    def can_redo(self) -> bool:
        return bool(self._redo)

    # ---- edits ---------------------------------------------------------------------
    def _replace(self, new: Bolt) -> None:
        self.layout = [new if b.id == new.id else b for b in self.layout]

    def _placed(self, template: Bolt, collar_scene, axis, *, snap: bool, exposed=None,
                length=None, status=None) -> Bolt:
        """``template`` re-placed with its collar at (or snapped onto the rock at) collar_scene."""
        p = np.asarray(collar_scene, dtype=np.float64)
        q, n = self.surface.snap(p)
        if snap:
            p = q
        st = status or "proposed"  # a moved as-built bolt keeps its id, status proposed
        return make_bolt(template.id, self.to_input(p), axis,
                         template.exposed_length_m if exposed is None else exposed,
                         length_m=template.length_m if length is None else length,
                         surface_normal=n, status=st, template=template)

    def move_bolt(self, bolt_id: int, collar_scene, axis=None, *, snap: bool = True,
                  record: bool = True) -> Bolt:
        """Move a bolt's collar to ``collar_scene`` (snapped onto the rock unless snap=False),
        optionally with a new axis (collar -> into rock). ``record=False`` inside a drag
        gesture whose start was recorded with :meth:`begin_gesture`."""
        with self.lock:
            b = self.bolt(bolt_id)
            if b.status == "removed":
                raise InputError(f"bolt {bolt_id} is removed")
            if record:
                self._push()
            new = self._placed(b, collar_scene, b.axis if axis is None else unit(axis), snap=snap)
            self._replace(new)
            self._changed("move")
            return new

    def pose_bolt(self, bolt_id: int, position_scene, wxyz, *, snap: bool = True,
                  record: bool = False) -> Bolt:
        """Gizmo pose -> bolt: position = collar, local +Z = axis (into the rock)."""
        return self.move_bolt(bolt_id, position_scene, rotate_z_by_quat(wxyz), snap=snap, record=record)

    def begin_gesture(self) -> None:
        """Record the layout once before a drag (its updates then use record=False)."""
        with self.lock:
            self._push()

    def axis_for(self, point_scene, mode: str = "normal", set_id: int | None = None,
                 trend_deg: float | None = None, plunge_deg: float | None = None) -> np.ndarray:
        """Axis (unit, into the rock) for a new bolt at a surface point.

        mode "normal": along the local surface normal; "pole": along a set's pole
        (perpendicular to its joints); "trend_plunge": a typed direction. The sense is
        always chosen to point into the rock.
        """
        _, n = self.surface.snap(point_scene)  # n faces the opening
        if mode == "normal":
            a = -n
        elif mode == "pole":
            if set_id not in self.set_by_id:
                raise InputError(f"add bolt: unknown set {set_id!r}")
            a = dip_dd_to_normal(self.set_by_id[set_id].dip_deg, self.set_by_id[set_id].dip_direction_deg)
        elif mode == "trend_plunge":
            if trend_deg is None or plunge_deg is None or not (-90 <= plunge_deg <= 90):
                raise InputError(f"add bolt: trend/plunge {trend_deg!r}/{plunge_deg!r} out of range")
            a = trend_plunge_to_vector(trend_deg, plunge_deg)
        else:
            raise InputError(f"add bolt: unknown orientation mode {mode!r} (normal|pole|trend_plunge)")
        a = unit(a)
        return a if np.dot(a, n) < 0 else -a

    def add_bolt(self, point_scene, mode: str = "normal", *, set_id=None, trend_deg=None,
                 plunge_deg=None, length_m: float | None = None,
                 exposed_m: float = DEFAULT_EXPOSED_M) -> Bolt:
        """A new proposed bolt with its collar on the rock at (or nearest to) point_scene."""
        with self.lock:
            if length_m is not None and not (exposed_m < length_m <= 20):
                raise InputError(f"add bolt: length {length_m!r} m out of range ({exposed_m}..20 m)")
            axis = self.axis_for(point_scene, mode, set_id, trend_deg, plunge_deg)
            self._push()
            tmpl = make_bolt(self._next_id, self.to_input(point_scene), axis, exposed_m,
                             length_m=length_m, status="proposed")
            self._next_id += 1
            new = self._placed(tmpl, point_scene, axis, snap=True, status="proposed")
            self.layout.append(new)
            self._changed("add")
            return new

    def remove_bolt(self, bolt_id: int) -> None:
        """Remove a bolt: a new one disappears, an as-built one is marked removed."""
        with self.lock:
            b = self.bolt(bolt_id)
            self._push()
            if b.id not in self.base_ids:
                self.layout = [x for x in self.layout if x.id != bolt_id]
            else:
                self._replace(dataclasses.replace(b, status="removed"))
            self._changed("remove")

    def set_length(self, bolt_id: int, length_m: float) -> Bolt:
        with self.lock:
            b = self.bolt(bolt_id)
            if not (b.exposed_length_m < length_m <= 20):
                raise InputError(f"bolt {bolt_id}: length {length_m!r} m out of range "
                                 f"({b.exposed_length_m:.2f}..20 m)")
            self._push()
            new = dataclasses.replace(b, length_m=float(length_m),
                                      status="removed" if b.status == "removed" else "proposed")
            self._replace(new)
            self._changed("length")
            return new

    def set_layout(self, bolts: list[Bolt], what: str = "load") -> None:
        """Replace the whole layout (a loaded proposal), as one undoable step."""
        with self.lock:
            self._push()
            self.layout = copy.deepcopy(bolts)
            self._next_id = max([self._next_id] + [b.id + 1 for b in self.layout])
            self._changed(what)
