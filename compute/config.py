"""One config dataclass per pipeline stage, holding the paper's defaults (Patra et al.).

This module imports nothing heavy so that the CLI, the service and the viewer can build
and validate configs cheaply. Each stage module reads only its own dataclass. Every
``validate()`` raises ``InputError`` naming the option and the bad value.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from compute.errors import InputError


def _check(cond: bool, name: str, value, want: str) -> None:
    if not cond:
        raise InputError(f"option {name}={value!r} is out of range ({want})")


def is_number(value) -> bool:
    """An int or a float, not a bool (JSON and protobuf numbers; True is an int in Python)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)


_KINDS = {"bool": "true or false", "int": "an integer", "float": "a number", "str": "a string"}


def typed_option(name: str, annotation: str, value):
    """``value`` (from JSON or the service) for the option ``name`` ("stage.field") whose
    dataclass annotation is ``annotation`` ("float", "int", "bool", "str", "float | None",
    ...): an int where a float is wanted becomes a float; anything else of the wrong kind
    is an InputError naming the option, the value and the kind wanted."""
    kinds = [k.strip() for k in str(annotation).split("|")]
    if value is None and "None" in kinds:
        return None
    if any(k not in _KINDS and k != "None" for k in kinds):
        return value  # a kind this check does not know (a tuple, a list): validate() decides
    for k in kinds:
        if k == "bool" and isinstance(value, bool):
            return value
        if k == "int" and isinstance(value, int) and not isinstance(value, bool):
            return value
        if k == "float" and is_number(value):
            return float(value)
        if k == "str" and isinstance(value, str):
            return value
    want = " or ".join(_KINDS.get(k, "null" if k == "None" else k) for k in kinds)
    raise InputError(f"option {name}={value!r} must be {want}")


@dataclass
class ReadConfig:
    max_points: int = 200_000_000  # refuse larger scans rather than run out of memory
    origin_round_m: float = 100.0  # local frame origin = input min rounded down to this
    min_points: int = 100  # fewer points is an input error

    def validate(self):
        _check(self.max_points > 0, "read.max_points", self.max_points, "> 0")
        _check(self.origin_round_m > 0, "read.origin_round_m", self.origin_round_m, "> 0")


@dataclass
class OutlierConfig:
    enabled: bool = True
    k: int = 6  # paper: 6 nearest neighbours
    std_ratio: float = 1.0  # paper: 1 sigma
    grid_m: float = 0.02  # the test runs on centroids of this voxel grid (docs/design.md)

    def validate(self):
        _check(1 <= self.k <= 100, "outliers.k", self.k, "1..100")
        _check(0 < self.std_ratio <= 10, "outliers.std_ratio", self.std_ratio, "0..10")


@dataclass
class VoxelConfig:
    enabled: bool = True
    size_m: float = 0.02  # paper: 0.02 m

    def validate(self):
        _check(0.001 <= self.size_m <= 1.0, "voxel.size_m", self.size_m, "0.001..1 m")


@dataclass
class FloorConfig:
    enabled: bool = True
    cloth_resolution_factor: float = 50.0  # cloth resolution = factor x point spacing
    iterations: int = 500
    threshold_m: float = 0.5
    rigidness: int = 3
    # not in the paper: give back floor points on steep surfaces above the local floor level
    # (the lowest 0.5 m of the walls, which CSF's threshold takes with the floor)
    wall_foot: bool = True
    wall_foot_min_height_m: float = 0.1
    wall_foot_max_normal_z: float = 0.6  # |normal z| below this is a steep (wall) surface
    wall_foot_radius_m: float = 0.1  # PCA radius of the normal
    wall_foot_cell_m: float = 0.25  # column size of the local floor level

    def validate(self):
        _check(0 <= self.wall_foot_min_height_m <= 5, "floor.wall_foot_min_height_m",
               self.wall_foot_min_height_m, "0..5 m")
        _check(0 < self.wall_foot_max_normal_z <= 1, "floor.wall_foot_max_normal_z",
               self.wall_foot_max_normal_z, "0..1")
        _check(0 < self.wall_foot_radius_m <= 1, "floor.wall_foot_radius_m", self.wall_foot_radius_m, "0..1 m")
        _check(0 < self.wall_foot_cell_m <= 5, "floor.wall_foot_cell_m", self.wall_foot_cell_m, "0..5 m")
        _check(1 <= self.cloth_resolution_factor <= 1000, "floor.cloth_resolution_factor",
               self.cloth_resolution_factor, "1..1000")
        _check(1 <= self.iterations <= 10000, "floor.iterations", self.iterations, "1..10000")
        _check(0 < self.threshold_m <= 5, "floor.threshold_m", self.threshold_m, "0..5 m")


@dataclass
class SpacingConfig:
    method: str = "knn"  # knn | delaunay (paper)
    sample: int = 200_000  # points sampled for the estimate
    min_radius_m: float = 0.03  # guard for r = PS (5 - 16 PS)
    max_radius_m: float = 0.5

    def validate(self):
        _check(self.method in ("knn", "delaunay"), "spacing.method", self.method, "knn|delaunay")


@dataclass
class FeaturesConfig:
    radius_m: float | None = None  # None: the support radius from the spacing stage
    max_nn: int = 0  # 0: no cap
    workers: int = 0  # 0: all cores

    def validate(self):
        _check(self.radius_m is None or 0 < self.radius_m <= 1, "features.radius_m", self.radius_m, "0..1 m")


@dataclass
class JointSetsConfig:
    planarity_min: float = 0.8  # paper
    min_cluster_size: int = 10_000  # paper, at ~300 k planar points; scaled (docs/design.md)
    min_samples: int = 100  # paper; scaled likewise
    paper_planar_points: int = 300_000  # the planar-point count the paper's values refer to
    max_cluster_points: int = 60_000  # subsample for clustering, labels transferred
    merge_angle_deg: float = 10.0  # merge clusters whose axial means are closer than this
    min_cluster_floor: int = 50  # lower bound of the scaled min_cluster_size
    cluster_selection: str = "leaf"  # HDBSCAN cluster selection: eom | leaf (eom merged sets on s202, s203)
    assign_angle_deg: float = 15.0  # planar points join the nearest set mean within this
    refine_iterations: int = 2  # re-estimate means from the assigned points this often
    residual_share: float = 0.5  # then cluster the poles no set took at this x the minimum share (1: off)
    # HDBSCAN never selects the root of its tree, so a single tight pole cluster (a scan of
    # one joint face) gives no cluster: then one set when this share of the normals lies
    # within assign_angle_deg of their mean (curved shotcrete: ~0.2)
    single_set_min_share: float = 0.5

    def validate(self):
        _check(0 <= self.planarity_min < 1, "joint_sets.planarity_min", self.planarity_min, "0..1")
        _check(self.min_cluster_size >= 2, "joint_sets.min_cluster_size", self.min_cluster_size, ">= 2")
        _check(self.min_samples >= 1, "joint_sets.min_samples", self.min_samples, ">= 1")
        _check(0.05 <= self.residual_share <= 1, "joint_sets.residual_share", self.residual_share, "0.05..1 (1: off)")
        _check(0 < self.single_set_min_share <= 1, "joint_sets.single_set_min_share", self.single_set_min_share,
               "0..1")


@dataclass
class JointPlanesConfig:
    min_points: int = 100  # paper, at 0.02 m voxels; scaled with density
    link_radius_m: float | None = None  # None: support radius
    max_angle_deg: float = 25.0  # a plane belongs to a set only within this of its mean
    outline: str = "cells"  # cells (occupied grid cells) | concave (alpha shape, Delaunay) | convex
    paper_spacing_m: float = 0.012  # spacing the paper's min_points refers to (scaled by area)
    max_rms_m: float = 0.03  # largest rms residual of a plane fit (upper bound of the scaled one)
    min_rms_m: float = 0.003  # lower bound of the scaled rms limit and inlier distance
    rms_sigma: float = 2.2  # rms limit = this x the scan's surface noise (joints.noise_floor)
    inlier_sigma: float = 3.0  # splitting a component: inlier distance = this x noise
    min_purity: float = 0.85  # ... keeping inliers only where they are this share of the points
    merge_angle_deg: float = 5.0  # coplanar fragments: normals within this ...
    merge_dist_m: float = 0.05  # ... each centroid within this of the other's plane ...
    merge_gap_m: float = 0.06  # ... and point sets closer than this are one plane
    seam_spacing_factor: float = 2.5  # a plane's points parted by more than this x spacing are separate exposures (0: off)
    outline_edge_factor: float = 4.0  # concave outline: longest triangle edge = factor x spacing
    outline_cell_factor: float = 1.2  # cells outline (and every pass's area): cell edge = factor x spacing
    min_area_m2: float = 0.05  # drop planes with a smaller outline area (fragments)
    passes: int = 2  # plane extraction passes; later ones grow about the planes' set means
    first_pass_share: float = 0.5  # passes before the last (set means only) take this share of the points
    relabel_iterations: int = 30  # EM iterations: set means from their planes (joints.mixture_planes)
    set_max_kappa: float = 100.0  # ... a set's Fisher K there is capped (no tighter than ~6 deg)
    background_share: float = 0.1  # ... initial share of planes belonging to no set
    set_merge_spread: float = 1.0  # ... two sets closer than this x the sum of their 63 % cone angles merge (0: off)
    single_joint_share: float = 0.8  # ... a set whose largest joint holds more than this share of its plane area is one joint, not a set (1: off) ...
    # ... as is a set whose two largest joints hold more than this share (joints.joint_shares; 1: off; with
    # single_joint_share 1 neither test runs)
    two_joint_share: float = 0.9
    single_joint_merge_deg: float = 30.0  # ... and joins the nearest set within this angle
    # a joint holding at least this share of its set's plane area joins the set nearest it by the means
    # without it (joints.persistent_joints; 1: off): one joint is one sample of a set's scatter
    persistent_joint_share: float = 0.1
    candidate_min_deg: float = 30.0  # a set found only among the poles no set took must end this far from the others (joint_sets.residual_share)
    min_set_area_share: float = 0.05  # a set's planes must cover this share of all plane area
    min_set_plane_area_m2: float = 0.2  # ... and one of them at least this area
    surface_patch_share: float = 0.3  # ... and at most this share of its planes may be small patches along the excavation surface (1: off) ...
    # ... holding more than this share of its plane area (0: the count alone). Real sets on drives 201-203,
    # 206 and 301-305 hold at most 14 % of their area on such patches (the 58/105 set on bedding drive 305,
    # 34 % of its planes), the wall-texture sets dropped on 301-302 31-46 %
    surface_patch_area_share: float = 0.2
    surface_patch_area_m2: float = 0.15  # ... patch: a plane under this area ...
    surface_patch_angle_deg: float = 8.0  # ... within this of the excavation surface's normal ...
    surface_scale_m: float = 1.0  # ... taken over the points within this of its centroid
    max_rounded_share: float = 0.5  # ... and at most this share of its plane area may be on planes with rounded edges (a sprayed liner; 1: off) ...
    min_edge_sharpness: float = 3.5  # ... rounded: the surface along the outline under this many times as curved as the plane (joints.edge_sharpness) ...
    edge_max_plane_curvature: float = 0.01  # ... where the plane's own median curvature is at most this (noisier: not rounded)
    rounded_plane_weight: float = 0.0  # a rounded plane's area counts this much in its set's mean (joints.mixture_planes; 1: as any plane)
    grow_curvature: float = 0.02  # planes also take flat points (curvature below this) ...
    grow_angle_deg: float = 25.0  # ... whose normals are this close to the set mean
    max_bow_m: float = 0.03  # drop curved patches: quadric sagitta over the extent (joints.curved) ...
    # ... or bending with a radius under this (shotcrete over the arch, rock bumps; 0: off) by a sagitta over
    # curved_sigma x the scan's surface noise. At 5 m / 1.5 plane precision rose 2-11 points on drives 201-203,
    # 206, 302 and 304, but the sparse sub-vertical set of bedding drive 304 lost planes and came out 9.3 deg
    # off (docs/design.md), so it is off
    curved_radius_m: float = 0.0
    curved_sigma: float = 1.5
    workers: int = 0  # processes extracting the sets' planes side by side (0: all cores, 1: none)
    parallel_min_points: int = 300_000  # ... used from this many plane-member points on

    def validate(self):
        _check(self.min_points >= 3, "joint_planes.min_points", self.min_points, ">= 3")
        _check(self.outline in ("cells", "concave", "convex"), "joint_planes.outline", self.outline,
               "cells|concave|convex")
        _check(0.25 <= self.outline_cell_factor <= 10, "joint_planes.outline_cell_factor",
               self.outline_cell_factor, "0.25..10 (x spacing)")
        _check(0 <= self.workers <= 256, "joint_planes.workers", self.workers, "0..256")
        _check(0.05 <= self.first_pass_share <= 1, "joint_planes.first_pass_share", self.first_pass_share,
               "0.05..1")
        _check(0 <= self.set_merge_spread <= 5, "joint_planes.set_merge_spread", self.set_merge_spread, "0..5")
        _check(0 <= self.surface_patch_area_share < 1, "joint_planes.surface_patch_area_share",
               self.surface_patch_area_share, "0..1")
        _check(0 < self.surface_patch_share <= 1, "joint_planes.surface_patch_share", self.surface_patch_share,
               "0..1 (1: off)")
        _check(0 < self.max_rounded_share <= 1, "joint_planes.max_rounded_share", self.max_rounded_share,
               "0..1 (1: off)")
        _check(0 < self.min_edge_sharpness <= 100, "joint_planes.min_edge_sharpness", self.min_edge_sharpness,
               "0..100")
        _check(0 < self.edge_max_plane_curvature <= 1 / 3, "joint_planes.edge_max_plane_curvature",
               self.edge_max_plane_curvature, "0..1/3")
        _check(0 <= self.rounded_plane_weight <= 1, "joint_planes.rounded_plane_weight", self.rounded_plane_weight,
               "0..1 (1: off)")
        _check(0.1 <= self.surface_scale_m <= 10, "joint_planes.surface_scale_m", self.surface_scale_m, "0.1..10 m")
        _check(0.3 <= self.single_joint_share <= 1, "joint_planes.single_joint_share", self.single_joint_share,
               "0.3..1 (1: off)")
        _check(self.max_bow_m > 0, "joint_planes.max_bow_m", self.max_bow_m, "> 0 m")
        _check(self.curved_radius_m >= 0, "joint_planes.curved_radius_m", self.curved_radius_m, ">= 0 m (0: off)")
        _check(self.curved_sigma >= 0, "joint_planes.curved_sigma", self.curved_sigma, ">= 0")
        _check(0.5 <= self.two_joint_share <= 1, "joint_planes.two_joint_share", self.two_joint_share, "0.5..1 (1: off)")
        _check(0 < self.persistent_joint_share <= 1, "joint_planes.persistent_joint_share",
               self.persistent_joint_share, "0..1 (1: off)")
        _check(0 <= self.single_joint_merge_deg <= 90, "joint_planes.single_joint_merge_deg",
               self.single_joint_merge_deg, "0..90 deg")
        _check(self.seam_spacing_factor == 0 or 1 <= self.seam_spacing_factor <= 20,
               "joint_planes.seam_spacing_factor", self.seam_spacing_factor, "0 (off) or 1..20")
        _check(self.parallel_min_points >= 0, "joint_planes.parallel_min_points", self.parallel_min_points, ">= 0")


@dataclass
class BoltsConfig:
    enabled: bool = True
    method: str = "dgcnn"  # dgcnn | geometric
    curvature_percentile: float = 90.0  # paper
    linearity_percentile: float | None = None  # also take points above this linearity percentile (bars); None: off
    roi_radius_m: float = 0.15  # paper
    min_component_points: int = 3  # at the 0.02 m voxel grid a bar keeps ~10 points
    threshold: float = 0.5  # paper: p > 0.5
    weights: str | None = None  # None: the committed weights in compute/bolts/weights/
    sampling_seed: int = 0  # seeds each ROI's sample draw with its centre (infer.roi_rng); others: another draw
    # further sample draws of each ROI whose first draw looks bar-like, its points taking the mean
    # (infer.predict_pool); validation 1090-1098, three sampling seeds: 3 draws at min_verifier_prob
    # 0.75 give 123.7 TP / 5.0 FP, one draw at 0.70 123.3 / 5.0: the same trade-off curve, so off
    inference_draws: int = 1  # draws per bar-like ROI in all (1: one draw per ROI)
    redraw_min_prob: float = 0.5  # ... bar-like: some point's first-draw probability at least this
    roof_normal_scale_m: float = 0.75  # scale of the excavation-surface normal estimate
    candidate_link_m: float = 0.05  # link radius of candidate components (processed cloud)
    roi_spacing_m: float = 0.1  # ROI centres cover each component at most this far apart
    roi_feature_radius_m: float = 0.025  # covariance radius for ROI points (full resolution)
    instance_link_m: float = 0.03  # bar points closer than this belong to one bolt
    min_bolt_points: int = 20  # full-resolution bar points for a bolt (chosen on validation seeds)
    # outlier removal drops some of a sparse bar's points (9 of 438 validation bolts keep under 20
    # bar points): the dropped full-resolution points within this of a group's points count
    # towards min_bolt_points too (0: off). Off: at 0.02 m, verifier refitted, more bolts on
    # validation but more false ones held out (model card)
    removed_count_m: float = 0.0
    # the collar lies at most this far beyond the bar points' inner end along the axis
    # (nut 2 cm, domed plate and gap; validation 1090-1092: 99 % of true collars within 7 cm)
    collar_max_depth_m: float | None = 0.06
    min_exposed_m: float = 0.02  # shorter protrusions are rejected
    max_exposed_m: float = 0.6  # longer "bars" are rejected (cables, pipes)
    max_radial_rms_m: float = 0.03  # bar points' RMS distance from the axis
    # fitted bar radius (free cylinder fit) at least this: bars of 15 mm and more. On validation
    # drives 1090-1092 true bolts fit 8.3-14.7 mm, a pipe bracket 6.5 mm. No upper bound: a
    # bar with plate or nut points in it fits fatter (held-out s201: true bolts at 17-80 mm)
    bar_min_radius_m: float = 0.0075
    head_cap_max_points: int = 2  # processed points on the line 1-10 cm past the head (a bar ends free; chosen on validation seeds)
    label_reach_m: float = 0.02  # processed point -> nearest ROI point label within this
    # bar-piece prefilter (compute/bolts/prefilter.py): one ROI per short, straight, isolated
    # piece of linear points instead of ROIs covering every curvature component
    prefilter: bool = True
    bar_linearity_percentile: float = 90.0  # linear points of the processed cloud
    bar_link_m: float = 0.05  # link radius of the pieces (processed cloud)
    bar_min_length_m: float = 0.015  # piece extent along its line (often only a bar's tip is linear)
    bar_max_length_m: float = 0.45
    bar_max_rms_m: float = 0.015  # RMS distance of the piece's points from its line
    bar_core_m: float = 0.02  # full-resolution core around the piece's segment ...
    bar_shell_inner_m: float = 0.03  # ... and the shell beside it
    bar_shell_outer_m: float = 0.06
    bar_min_core_points: int = 15  # both halves; 15, not 8: a third fewer ROIs (model card)
    bar_max_shell_ratio: float = 0.1  # shell points / core points: a bar stands free
    bar_cap_gap_m: float = 0.02  # end caps: the line beyond each end of the piece, from ...
    bar_cap_end_m: float = 0.08  # ... this far to this far; a bar's tip has an empty cap
    bar_max_cap_points: int = 0  # full-resolution points allowed in the emptier cap
    bar_split: bool = True  # cut pieces too long / crooked for a bar into straight segments
    bar_split_tol_m: float = 0.012  # a segment's points lie within this of its line
    bar_split_max_length_m: float = 2.0  # longer pieces (rock edges, cables) are not cut
    bar_split_max_lines: int = 4  # segments looked for per piece
    bar_max_surface_angle_deg: float = 65.0  # piece line vs surface normal (90: off; validation bolts <= 65)
    bar_surface_scale_m: float = 0.3  # surface normal from the processed cloud within this
    # the core, shell and cap counts also take the full-resolution points that outlier removal
    # dropped (sparse returns beside rock edges, wires, shotcrete lips): validation drives
    # 1080-1082 and 1090-1098 (443 bolts), mean of sampling seeds 0-2, the verifier fitted
    # before it, threshold 0.70: 286.7 TP / 14.0 FP -> 281.0 / 6.3 (model card)
    bar_count_removed: bool = True
    # detection verifier (compute/bolts/verify.py, network method): gradient-boosted trees over
    # each detection's probabilities, size, radius and the points around its axis (counts and a
    # radial profile) keep it when its probability reaches min_verifier_prob (chosen on
    # validation drives); off: the mean-probability thresholds below decide
    verifier: bool = True
    verifier_weights: str | None = None  # None: the committed compute/bolts/weights/bolt_verifier.json
    # the lowest threshold whose validation precision meets 0.97 (drives 1080-1082 and
    # 1090-1098 with the rounded liner, 438 bolts, mean of sampling seeds 0-2; trees fitted on
    # seeds 1000-1039 and 1100-1139 simulated with both liners, the 4-8 cm protrusion
    # annulus and the protrusion normals at 0.4, 0.2 and 0.8 m, for the segmenter's run 6):
    # 0.55 -> 351.3 TP / 10.3 FP (P 0.971, R 0.802; 0.60: 349.0 / 7.7). With the 0.4 m
    # normals alone and their trees: 0.65 -> 345.0 / 9.3 (P 0.974, R 0.788) (model card)
    min_verifier_prob: float = 0.55
    min_bolt_score: float = 0.85  # verifier off: a detection's mean bar probability (best F1 on validation drives 1090-1092)
    # protrusion candidates (compute/bolts/protrusion.py): also one ROI per group of points
    # standing clear above all the surface around them (short bars on big plates). On
    # validation drives 1090-1092 they put 60 of 68 bolts in ROIs instead of 51; the
    # verifier keeps the extra false ones down (model card)
    protrusion: bool = True
    protrusion_normal_scale_m: float = 0.4  # excavation-surface normal from the processed cloud within this
    # and also along the normals at these scales (a point protrudes along any of them): on
    # rough rock one scale's normal is 30 deg or more off for a quarter of the bolts.
    # Validation 1080-1082, 1090-1098: 412 of 438 bolts in the ROIs instead of 398 (0.8 m
    # alone: 405), for 3,351 ROIs instead of 2,343 (model card)
    protrusion_more_normal_scales_m: tuple[float, ...] = (0.2, 0.8)
    # lateral annulus (beyond a nut, over the plate) whose points must all lie ... (6-15 cm
    # until 2026-12-18; 4-8 cm: validation 1080-1082, 233 of 258 bolts in the ROIs instead
    # of 224, bolts beside a rock step or in a pocket 8-15 cm off; model card)
    protrusion_annulus_inner_m: float = 0.04
    protrusion_annulus_outer_m: float = 0.08
    protrusion_min_height_m: float = 0.03  # ... at least this far below the point ...
    protrusion_max_above: float = 0.02  # ... but for this share of them (rock or plate texture)
    protrusion_min_annulus_points: int = 10  # fewer: no surface to stand out of (edges of the scan)
    protrusion_ring_inner_m: float = 0.025  # nothing at the point's own height ...
    protrusion_ring_outer_m: float = 0.06  # ... this far beside it ...
    protrusion_ring_height_m: float = 0.015  # ... (within this along the normal): a bar is thin
    protrusion_link_m: float = 0.04  # link radius of the groups of protruding points
    protrusion_skip_m: float = 0.1  # no ROI for a group this close to a bar-piece ROI centre
    # verifier off: a detection none of whose points lies in a bar-piece ROI needs this mean bar
    # probability instead of min_bolt_score (validation drives 1090-1092: 49 TP / 3 FP, against 50 / 5 at 0.85)
    protrusion_min_bolt_score: float = 0.88

    def validate(self):
        _check(self.method in ("dgcnn", "geometric"), "bolts.method", self.method, "dgcnn|geometric")
        _check(50 <= self.curvature_percentile < 100, "bolts.curvature_percentile",
               self.curvature_percentile, "50..100")
        _check(self.linearity_percentile is None or 50 <= self.linearity_percentile < 100,
               "bolts.linearity_percentile", self.linearity_percentile, "None or 50..100")
        _check(0.02 <= self.roi_radius_m <= 1, "bolts.roi_radius_m", self.roi_radius_m, "0.02..1 m")
        _check(0 < self.threshold < 1, "bolts.threshold", self.threshold, "0..1")
        _check(0 < self.roi_spacing_m <= self.roi_radius_m, "bolts.roi_spacing_m", self.roi_spacing_m,
               "0..roi_radius_m")
        _check(0.005 <= self.roi_feature_radius_m <= 0.2, "bolts.roi_feature_radius_m",
               self.roi_feature_radius_m, "0.005..0.2 m")
        _check(self.collar_max_depth_m is None or 0 <= self.collar_max_depth_m <= 1, "bolts.collar_max_depth_m",
               self.collar_max_depth_m, "None or 0..1 m")
        _check(self.min_bolt_points >= 3, "bolts.min_bolt_points", self.min_bolt_points, ">= 3")
        _check(0 <= self.removed_count_m <= 0.1, "bolts.removed_count_m", self.removed_count_m, "0..0.1 m")
        _check(self.head_cap_max_points >= 0, "bolts.head_cap_max_points", self.head_cap_max_points, ">= 0")
        _check(50 <= self.bar_linearity_percentile < 100, "bolts.bar_linearity_percentile",
               self.bar_linearity_percentile, "50..100")
        _check(0 < self.bar_min_length_m < self.bar_max_length_m <= 2 * self.roi_radius_m + 0.2,
               "bolts.bar_min_length_m/bar_max_length_m", (self.bar_min_length_m, self.bar_max_length_m),
               "0 < min < max <= 2 roi_radius_m + 0.2")
        _check(0 < self.bar_core_m <= self.bar_shell_inner_m < self.bar_shell_outer_m <= 0.3,
               "bolts.bar_core_m/bar_shell_inner_m/bar_shell_outer_m",
               (self.bar_core_m, self.bar_shell_inner_m, self.bar_shell_outer_m), "0 < core <= inner < outer <= 0.3 m")
        _check(self.bar_max_shell_ratio >= 0, "bolts.bar_max_shell_ratio", self.bar_max_shell_ratio, ">= 0")
        _check(0 <= self.bar_cap_gap_m < self.bar_cap_end_m <= 0.3, "bolts.bar_cap_gap_m/bar_cap_end_m",
               (self.bar_cap_gap_m, self.bar_cap_end_m), "0 <= gap < end <= 0.3 m")
        _check(0 < self.protrusion_annulus_inner_m < self.protrusion_annulus_outer_m <= 0.5,
               "bolts.protrusion_annulus_inner_m/protrusion_annulus_outer_m",
               (self.protrusion_annulus_inner_m, self.protrusion_annulus_outer_m), "0 < inner < outer <= 0.5 m")
        _check(0 < self.protrusion_ring_inner_m < self.protrusion_ring_outer_m <= 0.5,
               "bolts.protrusion_ring_inner_m/protrusion_ring_outer_m",
               (self.protrusion_ring_inner_m, self.protrusion_ring_outer_m), "0 < inner < outer <= 0.5 m")
        more = self.protrusion_more_normal_scales_m
        _check(isinstance(more, (tuple, list)) and len(more) <= 4
               and all(is_number(v) and 0 < v <= 5 for v in more),
               "bolts.protrusion_more_normal_scales_m", more, "a list of at most 4 scales, each 0..5 m")
        for name in ("protrusion_normal_scale_m", "protrusion_min_height_m", "protrusion_ring_height_m",
                     "protrusion_link_m", "protrusion_skip_m"):
            _check(0 < getattr(self, name) <= 2, f"bolts.{name}", getattr(self, name), "0..2 m")
        _check(0 <= self.protrusion_max_above < 1, "bolts.protrusion_max_above", self.protrusion_max_above, "0..1")
        _check(self.protrusion_min_annulus_points >= 1, "bolts.protrusion_min_annulus_points",
               self.protrusion_min_annulus_points, ">= 1")
        _check(self.bar_max_cap_points >= 0, "bolts.bar_max_cap_points", self.bar_max_cap_points, ">= 0")
        _check(0.002 <= self.bar_split_tol_m <= 0.05, "bolts.bar_split_tol_m", self.bar_split_tol_m, "0.002..0.05 m")
        _check(self.bar_split_max_length_m > 0, "bolts.bar_split_max_length_m", self.bar_split_max_length_m, "> 0 m")
        _check(1 <= self.bar_split_max_lines <= 50, "bolts.bar_split_max_lines", self.bar_split_max_lines, "1..50")
        _check(0 < self.bar_max_surface_angle_deg <= 90, "bolts.bar_max_surface_angle_deg",
               self.bar_max_surface_angle_deg, "0..90 deg (90: off)")
        _check(0.05 <= self.bar_surface_scale_m <= 2, "bolts.bar_surface_scale_m", self.bar_surface_scale_m, "0.05..2 m")
        _check(0 <= self.bar_min_radius_m <= 0.05, "bolts.bar_min_radius_m", self.bar_min_radius_m, "0..0.05 m")
        _check(0 <= self.min_bolt_score < 1, "bolts.min_bolt_score", self.min_bolt_score, "0 <= x < 1")
        _check(0 <= self.min_verifier_prob < 1, "bolts.min_verifier_prob", self.min_verifier_prob, "0 <= x < 1")
        _check(self.sampling_seed >= 0, "bolts.sampling_seed", self.sampling_seed, ">= 0")
        _check(1 <= self.inference_draws <= 16, "bolts.inference_draws", self.inference_draws, "1..16")
        _check(0 <= self.redraw_min_prob <= 1, "bolts.redraw_min_prob", self.redraw_min_prob, "0..1")
        _check(0 <= self.protrusion_min_bolt_score <= 1, "bolts.protrusion_min_bolt_score",
               self.protrusion_min_bolt_score, "0..1 (1: only bolts seen from a bar piece)")


@dataclass
class AssessmentConfig:
    enabled: bool = True
    cone_half_angle_deg: float = 15.0  # paper
    bolt_length_m: float = 2.4
    persistence_margin_m: float = 0.0

    def validate(self):
        _check(0 < self.cone_half_angle_deg <= 90, "assessment.cone_half_angle_deg",
               self.cone_half_angle_deg, "0..90")
        _check(0 < self.bolt_length_m <= 20, "assessment.bolt_length_m", self.bolt_length_m, "0..20 m")
        _check(self.persistence_margin_m >= 0, "assessment.persistence_margin_m",
               self.persistence_margin_m, ">= 0")


@dataclass
class WriteConfig:
    enabled: bool = True


@dataclass
class ReportsConfig:
    enabled: bool = True
    projection: str = "equal_angle"  # equal_angle (Wulff) | equal_area (Schmidt)
    bolt_colour: str = "exposed_length"  # exposed_length | roof_deviation

    def validate(self):
        _check(self.projection in ("equal_angle", "equal_area"), "reports.projection",
               self.projection, "equal_angle|equal_area")


@dataclass
class UsdConfig:
    enabled: bool = True
    glb: bool = True
    usdz: bool = True
    usdz_max_points: int = 200_000

    def validate(self):
        _check(self.usdz_max_points >= 0, "usd.usdz_max_points", self.usdz_max_points, ">= 0")


@dataclass
class PipelineConfig:
    read: ReadConfig = field(default_factory=ReadConfig)
    outliers: OutlierConfig = field(default_factory=OutlierConfig)
    voxel: VoxelConfig = field(default_factory=VoxelConfig)
    floor: FloorConfig = field(default_factory=FloorConfig)
    spacing: SpacingConfig = field(default_factory=SpacingConfig)
    features: FeaturesConfig = field(default_factory=FeaturesConfig)
    joint_sets: JointSetsConfig = field(default_factory=JointSetsConfig)
    joint_planes: JointPlanesConfig = field(default_factory=JointPlanesConfig)
    bolts: BoltsConfig = field(default_factory=BoltsConfig)
    assessment: AssessmentConfig = field(default_factory=AssessmentConfig)
    write: WriteConfig = field(default_factory=WriteConfig)
    reports: ReportsConfig = field(default_factory=ReportsConfig)
    usd: UsdConfig = field(default_factory=UsdConfig)

    def validate(self) -> "PipelineConfig":
        for name in self.__dataclass_fields__:
            sub = getattr(self, name)
            if hasattr(sub, "validate"):
                sub.validate()
        return self
