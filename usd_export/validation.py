"""Run every registered UsdValidation validator on a freshly opened stage."""
from __future__ import annotations

import os

from pxr import UsdValidation

from usd_export.reader import open_stage


def validation_errors(path: str | os.PathLike, include_warnings: bool = False) -> list[str]:
    """Messages of every error (and warning, if asked) that all registered validators
    report for the stage at ``path``; [] when it is clean."""
    stage = open_stage(path)
    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    errors = UsdValidation.ValidationContext(validators).Validate(stage)
    keep = {UsdValidation.ValidationErrorType.Error}
    if include_warnings:
        keep.add(UsdValidation.ValidationErrorType.Warn)
    return [f"{e.GetName()}: {e.GetMessage()}" for e in errors if e.GetType() in keep]


def validate(path: str | os.PathLike) -> list[str]:
    return validation_errors(path)


def cylinder_ends(prim) -> tuple:
    """World-space ends (-Z end, +Z end) of a Cylinder prim (axis Z) as (3,) float64
    arrays, through the full composed transform (double precision)."""
    import numpy as np
    from pxr import Gf, Usd, UsdGeom

    cyl = UsdGeom.Cylinder(prim)
    h = float(cyl.GetHeightAttr().Get())
    m = UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(Usd.TimeCode.Default())
    ends = [m.Transform(Gf.Vec3d(0.0, 0.0, s * h / 2)) for s in (-1.0, 1.0)]
    return tuple(np.array(list(e), dtype=np.float64) for e in ends)
