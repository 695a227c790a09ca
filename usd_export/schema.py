"""The RockSupport USD layout: prim paths and names, and one table per result dataclass
mapping its fields to typed ``rocksupport:*`` attributes (type, units). The writer, the
reader and the proposal writer all go through these tables, so the layout lives here once.

Layout (local frame = input frame minus ``rocksupport:frameOffset``; see usd_export/README.md)::

    /World                      Xform, rocksupport:frameOffset (double3), rocksupport:input:*
      /Scan                     Points: float3 points, constant widths, indexed displayColor,
                                int primvars setId, planeId, boltId (+ intensity, normals)
      /Sets/Set_NN              Xform + set attributes
        /Plane_NNNN             Mesh (outline polygon) + plane attributes, material bound
      /Bolts/Bolt_NNN           Cylinder (axis Z) with translate (double) + orient (quatd)
      /Assessment               Scope + assessment attributes
      /Looks/SetMaterial_NN     Material with a UsdPreviewSurface
"""
from __future__ import annotations

from dataclasses import dataclass

from compute.errors import InputError

NS = "rocksupport:"
WORLD = "/World"
SCAN = "/World/Scan"
SETS = "/World/Sets"
BOLTS = "/World/Bolts"
ASSESSMENT = "/World/Assessment"
LOOKS = "/World/Looks"
LAYER_KEY = "rocksupport"  # customLayerData key: {resultsSchema, frameOffset, ...}
BOLT_STATUSES = ("asBuilt", "proposed", "removed")


def _name(prefix: str, width: int, i: int) -> str:
    if not isinstance(i, int) or isinstance(i, bool) or i < 0:
        raise InputError(f"usd export: {prefix.lower()} id {i!r} must be an integer >= 0")
    return f"{prefix}_{i:0{width}d}"


def set_name(i: int) -> str:
    return _name("Set", 2, i)


def plane_name(i: int) -> str:
    return _name("Plane", 4, i)


def bolt_name(i: int) -> str:
    return _name("Bolt", 3, i)


def set_path(i: int) -> str:
    return f"{SETS}/{set_name(i)}"


def plane_path(set_id: int, plane_id: int) -> str:
    return f"{set_path(set_id)}/{plane_name(plane_id)}"


def bolt_path(i: int) -> str:
    return f"{BOLTS}/{bolt_name(i)}"


def material_path(set_id: int) -> str:
    return f"{LOOKS}/SetMaterial_{set_id:02d}" if set_id >= 0 else f"{LOOKS}/NoSetMaterial"


@dataclass(frozen=True)
class Field:
    """One dataclass field stored as an attribute ``rocksupport:<attr>`` of type ``kind``.

    kind: int | double | double3 | string | token | int[] | double[] | double3[] | string[];
    optional fields are not authored when None (and blocked in a proposal)."""

    field: str
    attr: str
    kind: str
    doc: str
    optional: bool = False

    @property
    def name(self) -> str:
        return NS + self.attr


INPUT_FIELDS = [
    Field("path", "input:path", "string", "scan file the result was computed from"),
    Field("points_raw", "input:pointsRaw", "int", "points read from the scan (count)"),
    Field("points_processed", "input:pointsProcessed", "int", "points after preprocessing (count)", True),
    Field("frame_offset", "input:frameOffset", "double3",
          "the result's local-frame origin in the input frame (m); may differ from rocksupport:frameOffset"),
    Field("format", "input:format", "string", "scan file format", True),
    Field("point_spacing_m", "input:pointSpacingM", "double", "point spacing PS (m)", True),
    Field("support_radius_m", "input:supportRadiusM", "double", "support radius r (m)", True),
]

SET_FIELDS = [
    Field("id", "setId", "int", "joint set id"),
    Field("dip_deg", "dipDeg", "double", "mean dip of the set (degrees, 0-90)"),
    Field("dip_direction_deg", "dipDirectionDeg", "double", "mean dip direction (degrees clockwise from north)"),
    Field("normal", "normal", "double3", "upward unit normal of the set mean (input frame axes)"),
    Field("fisher_k", "fisherK", "double", "Fisher concentration K (dimensionless)"),
    Field("alpha95_deg", "alpha95Deg", "double", "Fisher alpha95 cone of confidence (degrees)"),
    Field("point_count", "pointCount", "int", "points assigned to the set (count)"),
    Field("plane_count", "planeCount", "int", "joint planes of the set (count)"),
    Field("spacing_m", "spacingM", "double", "normal spacing between the set's planes (m)", True),
    Field("persistence_m", "persistenceM", "double", "typical plane extent (m)", True),
    Field("plane_fisher_k", "planeFisherK", "double", "Fisher K of the set's plane normals (dimensionless)", True),
    Field("plane_alpha95_deg", "planeAlpha95Deg", "double",
          "alpha95 cone of the mean from the set's planes (degrees)", True),
]

PLANE_FIELDS = [
    Field("id", "planeId", "int", "joint plane id"),
    Field("set_id", "setId", "int", "joint set id of the plane"),
    Field("centroid", "centroid", "double3", "plane centroid (m, input frame)"),
    Field("normal", "normal", "double3", "upward unit normal"),
    Field("dip_deg", "dipDeg", "double", "dip of the plane (degrees, 0-90)"),
    Field("dip_direction_deg", "dipDirectionDeg", "double", "dip direction (degrees clockwise from north)"),
    Field("point_count", "pointCount", "int", "points on the plane (count)"),
    Field("area_m2", "areaM2", "double", "area of the outline polygon (m^2)"),
]

BOLT_FIELDS = [
    Field("id", "boltId", "int", "bolt id"),
    Field("centroid", "centroid", "double3", "centroid of the detected bar points (m, input frame)"),
    Field("head", "head", "double3", "exposed end of the bar (m, input frame)"),
    Field("collar", "collar", "double3", "where the bar enters the rock (m, input frame)"),
    Field("axis", "axis", "double3", "unit bar direction, collar -> into rock"),
    Field("exposed_length_m", "exposedLengthM", "double", "protrusion from the rock (m)"),
    Field("roof_deviation_deg", "roofDeviationDeg", "double",
          "angle between the bar and the excavation-surface normal (degrees)", True),
    Field("trend_deg", "trendDeg", "double", "trend of the downward bar direction (degrees from north)"),
    Field("plunge_deg", "plungeDeg", "double", "plunge of the downward bar direction (degrees)"),
    Field("point_count", "pointCount", "int", "detected bar points (count)"),
    Field("score", "score", "double", "mean bolt probability of the bar points (0-1)"),
    Field("confidence", "confidence", "double", "verifier's bolt probability (0-1); absent: no verifier decided",
          True),
    Field("length_m", "lengthM", "double", "total bar length if known (m)", True),
    Field("status", "status", "token", "asBuilt | proposed | removed"),
    Field("crossed_set_ids", "crossedSetIds", "int[]", "ids of joint sets the embedded bar crosses"),
    Field("inside_cone_set_ids", "insideConeSetIds", "int[]", "ids of sets whose pole cone holds the bar"),
]
CROSSED_PLANES_REL = NS + "crossedPlanes"  # relationship -> plane prims (crossed_plane_ids)
INSIDE_CONE_ATTR = NS + "insideCone"  # bool, written only: inside at least one set cone

ASSESSMENT_FIELDS = [
    Field("cone_half_angle_deg", "coneHalfAngleDeg", "double", "half-angle of the cones about set poles (degrees)"),
    Field("bolt_length_m", "boltLengthM", "double", "default bar length of the crossing test (m)"),
    Field("persistence_margin_m", "persistenceMarginM", "double", "outline growth in the crossing test (m)"),
    Field("bolts_outside_all_cones", "boltsOutsideAllCones", "int[]", "bolt ids inside no set cone"),
    Field("unsupported_set_ids", "unsupportedSetIds", "int[]", "set ids with no bolt inside their cone"),
]
# dict and list-of-record fields of Assessment, stored as parallel arrays
COUNT_DICTS = {"per_set_bolt_count": "perSetBoltCount", "per_set_crossing_count": "perSetCrossingCount"}
CROSSING_FIELDS = [
    Field("bolt_id", "crossing:boltId", "int[]", "bolt of each crossing"),
    Field("plane_id", "crossing:planeId", "int[]", "plane of each crossing"),
    Field("set_id", "crossing:setId", "int[]", "set of each crossing"),
    Field("beta_deg", "crossing:betaDeg", "double[]", "bolt-joint angle beta = 90 - psi (degrees)"),
    Field("depth_m", "crossing:depthM", "double[]", "depth of the crossing along the bar from the collar (m)"),
    Field("point", "crossing:point", "double3[]", "crossing point (m, input frame)"),
]
