"""USD / GLB / USDZ export of a RockSupport result, and the stage reader the viewer uses.

Public API (heavy imports happen on first call):
    write_stage(result, path)                          -> None   (scene.usdc)
    read_stage(path)                                   -> Result (scene.usdc, georef.usda, proposal)
    write_proposal(base, layout, path, assessment=None) -> list[Bolt] (the layout as written)
    write_glb(result, path)                            -> None   (scene.glb, trimesh)
    write_usdz(result, path, max_points)               -> None   (ARKit-safe scene.usdz)
    export_stage(ctx, cfg)                             pipeline stage "usd"
    validate(path)                                     -> list[str] UsdValidation errors
"""
from __future__ import annotations


def write_stage(result, path):
    from usd_export.stage import write_stage as f

    return f(result, path)


def read_stage(path):
    from usd_export.reader import read_stage as f

    return f(path)


def write_proposal(base, layout, path, assessment=None):
    from usd_export.proposal import write_proposal as f

    return f(base, layout, path, assessment=assessment)


def write_glb(result, path):
    from usd_export.glb import write_glb as f

    return f(result, path)


def write_usdz(result, path, max_points=200_000):
    from usd_export.usdz import write_usdz as f

    return f(result, path, max_points)


def export_stage(ctx, cfg):
    from usd_export.export import export_stage as f

    return f(ctx, cfg)


def validate(path):
    from usd_export.validation import validate as f

    return f(path)
