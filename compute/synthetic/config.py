"""Simulator configuration: joint-set specs, fabrics and the ``SimConfig`` presets.

Import-light (no numpy-heavy work, no open3d) so the CLI can build and validate configs.
Units: metres and degrees throughout.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from compute.errors import InputError


@dataclass(frozen=True)
class JointSetSpec:
    """One joint set: mean plane orientation, Fisher concentration, spacing, persistence."""

    dip_deg: float
    dip_direction_deg: float
    kappa: float = 60.0  # Fisher concentration of the plane normals about the mean
    spacing_m: float = 0.6  # mean normal spacing between planes of the set
    persistence_m: float = 4.0  # typical diameter of one joint disk


def _sets(rows) -> tuple[JointSetSpec, ...]:
    return tuple(JointSetSpec(*r) for r in rows)


# Paper Scan-1 fabric (dip / dip direction), the demo default.
PAPER_FABRIC: tuple[JointSetSpec, ...] = _sets([
    (68, 114, 60, 1.05, 7.0),
    (75, 235, 60, 1.2, 7.0),
    (70, 315, 60, 1.1, 6.0),
    (62, 276, 60, 1.3, 6.0),
    (35, 112, 60, 1.45, 6.0),
    (66, 58, 60, 1.2, 6.0),
])

# Bedded fabric: sub-horizontal bedding, a sub-vertical set striking across the drive
# (for the default trend 20, strike ~110, i.e. dip direction ~20/200), and one oblique set.
BEDDING_FABRIC: tuple[JointSetSpec, ...] = _sets([
    (10, 200, 80, 0.9, 9.0),
    (86, 20, 60, 1.4, 7.0),
    (58, 105, 50, 1.8, 6.0),
])

FABRICS = {"paper": PAPER_FABRIC, "bedding": BEDDING_FABRIC}


def as_fabric(fabric) -> tuple[JointSetSpec, ...]:
    """Accept JointSetSpec objects or tuples (dip, dd[, kappa, spacing, persistence])."""
    out = []
    for i, s in enumerate(fabric):
        if isinstance(s, JointSetSpec):
            out.append(s)
        else:
            try:
                out.append(JointSetSpec(*[float(x) for x in s]))
            except (TypeError, ValueError):
                raise InputError(f"fabric[{i}]={s!r}: expected (dip, dip_direction[, kappa, "
                                 "spacing_m, persistence_m])") from None
    return tuple(out)


@dataclass
class SimConfig:
    """All simulator options. Build with ``SimConfig.small()`` or ``SimConfig.paper()``."""

    seed: int = 0
    fabric: tuple = PAPER_FABRIC
    # drive geometry (local frame: s along trend, v to the right, z up)
    length_m: float = 12.0
    width_m: float = 4.6
    height_m: float = 4.4  # floor to crown of the design profile
    wall_height_m: float = 2.9  # floor to springline of the elliptical back
    trend_deg: float = 20.0  # azimuth of the drive axis (towards the face)
    grade: float = 0.02  # rise per metre along the trend
    crossfall: float = 0.025  # floor slope across the drive (towards +v)
    closed_face: bool = True
    # rock surface
    mesh_res_m: float = 0.025
    overbreak_max_m: float = 0.8  # deeper breakout is cut here (blast-fractured zone)
    block_removal_p: float = 0.95  # share of rock blocks touching the design that fell out
    roughness_m: float = 0.0015  # rms small-scale roughness on joint faces
    shotcrete_fraction: float = 0.12
    # the spray rounds the liner's edges at this scale (m); 0: the liner copies the rock's
    # creases (the default before 2026-12-18; docs/ground-truth.md)
    shotcrete_round_m: float = 0.05
    # step walls between a shallow and a deep face that stand within this angle of the
    # breakout direction are unseen undercuts: they give no returns (0: they do)
    step_wall_shadow_deg: float = 15.0
    # support
    bolts: bool = True
    bolt_spacing_m: tuple = (1.4, 1.3)  # ring spacing along the drive, spacing around the back
    bolted_from_m: float = 2.5  # bolting starts here along the drive ...
    bolted_to_m: float | None = None  # ... and ends here (None: length - 2 m, unbolted face)
    bolt_length_m: float = 2.4
    max_deviation_deg: float = 40.0
    missing_bolt_p: float = 0.06
    extra_bolt_p: float = 0.05
    wall_bolts: bool = True
    wall_bolt_reach_m: float = 1.0  # wall bolts go this far below the springline (along the wall)
    distractors: bool = True
    # scanner
    stations: int = 2
    angular_step_deg: float = 0.32
    max_range_m: float = 70.0
    range_noise_m: float = 0.0025
    mixed_pixel_p: float = 0.35  # chance that a ray at a depth edge returns a mixed range
    offset: tuple = (402300.0, 7005100.0, -1240.0)
    name: str = "custom"

    # ---- presets ---------------------------------------------------------------------
    @classmethod
    def small(cls, seed: int = 0, **overrides) -> "SimConfig":
        """< 1 M points, seconds: 10 m drive, 2 stations at 0.34 deg, ~25 bolts, all distractors."""
        base = dict(seed=seed, name="small", length_m=10.0, stations=2, angular_step_deg=0.34,
                    bolted_from_m=3.0, bolted_to_m=8.0)
        base.update(overrides)
        return cls(**base).validated()

    @classmethod
    def paper(cls, seed: int = 0, **overrides) -> "SimConfig":
        """Paper-sized: ~21 M raw points, ~115 bolts (1.5 m pattern), six sets, 40 m drive,
        4 stations at 0.095 deg (~45 raw points on a visible bolt bar)."""
        base = dict(seed=seed, name="paper", length_m=40.0, width_m=5.2, height_m=4.8,
                    wall_height_m=3.1, stations=4, angular_step_deg=0.095, bolted_from_m=2.0,
                    bolted_to_m=34.0, bolt_spacing_m=(1.5, 1.5), wall_bolt_reach_m=0.5,
                    mesh_res_m=0.025)
        base.update(overrides)
        return cls(**base).validated()

    def replace(self, **kw) -> "SimConfig":
        return dataclasses.replace(self, **kw).validated()

    def bolted_range(self) -> tuple[float, float]:
        to = self.length_m - 2.0 if self.bolted_to_m is None else self.bolted_to_m
        return self.bolted_from_m, min(to, self.length_m - 0.5)

    def validated(self) -> "SimConfig":
        self.fabric = as_fabric(self.fabric)
        chk = [
            ("length_m", self.length_m, 3.0 <= self.length_m <= 200.0, "3..200 m"),
            ("width_m", self.width_m, 2.0 <= self.width_m <= 12.0, "2..12 m"),
            ("height_m", self.height_m, 2.0 <= self.height_m <= 12.0, "2..12 m"),
            ("wall_height_m", self.wall_height_m,
             1.0 <= self.wall_height_m < self.height_m - 0.3, "1 m .. height_m - 0.3"),
            ("shotcrete_fraction", self.shotcrete_fraction, 0.0 <= self.shotcrete_fraction <= 1.0,
             "0..1"),
            ("shotcrete_round_m", self.shotcrete_round_m, 0.0 <= self.shotcrete_round_m <= 0.5, "0..0.5 m"),
            ("step_wall_shadow_deg", self.step_wall_shadow_deg, 0.0 <= self.step_wall_shadow_deg <= 45.0,
             "0..45 deg"),
            ("stations", self.stations, 1 <= int(self.stations) <= 50, "1..50"),
            ("angular_step_deg", self.angular_step_deg, 0.02 <= self.angular_step_deg <= 5.0,
             "0.02..5 deg"),
            ("max_range_m", self.max_range_m, 1.0 <= self.max_range_m <= 1000.0, "1..1000 m"),
            ("range_noise_m", self.range_noise_m, 0.0 <= self.range_noise_m <= 0.05, "0..0.05 m"),
            ("mesh_res_m", self.mesh_res_m, 0.008 <= self.mesh_res_m <= 0.2, "0.008..0.2 m"),
            ("overbreak_max_m", self.overbreak_max_m, 0.05 <= self.overbreak_max_m <= 2.0,
             "0.05..2 m"),
            ("block_removal_p", self.block_removal_p, 0.0 <= self.block_removal_p <= 1.0, "0..1"),
            ("max_deviation_deg", self.max_deviation_deg, 0.0 <= self.max_deviation_deg <= 60.0,
             "0..60 deg"),
            ("mixed_pixel_p", self.mixed_pixel_p, 0.0 <= self.mixed_pixel_p <= 1.0, "0..1"),
            ("seed", self.seed, 0 <= int(self.seed) < 2 ** 32, "0..2**32-1"),
        ]
        for name, val, ok, want in chk:
            if not ok:
                raise InputError(f"simulate option {name}={val!r} is out of range ({want})")
        for i, s in enumerate(self.fabric):
            if not (0.0 <= s.dip_deg <= 90.0) or not (0.0 <= s.dip_direction_deg <= 360.0):
                raise InputError(f"fabric[{i}]: dip {s.dip_deg} / dd {s.dip_direction_deg} "
                                 "out of range (0..90 / 0..360)")
            if s.kappa <= 1 or s.spacing_m < 0.1 or s.persistence_m < 0.5:
                raise InputError(f"fabric[{i}]: kappa > 1, spacing_m >= 0.1, persistence_m >= 0.5 "
                                 f"required (got {s.kappa}, {s.spacing_m}, {s.persistence_m})")
        if len(self.offset) != 3:
            raise InputError(f"simulate option offset={self.offset!r}: needs 3 numbers")
        self.offset = tuple(float(x) for x in self.offset)
        self.stations = int(self.stations)
        self.seed = int(self.seed)
        return self

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["fabric"] = [dataclasses.asdict(s) for s in self.fabric]
        return d
