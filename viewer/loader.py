"""Where the viewer gets its result from: a USD stage, a result folder, or a server job.

Everything goes through :func:`load_result`, which returns a ``compute.model.Result`` with
``.points`` (the processed cloud, input frame). Stages are read with
``usd_export.read_stage``; a result folder without a stage (or while the USD reader is
not installed) falls back to ``results.json`` + ``points.ply``.
"""
from __future__ import annotations

from pathlib import Path

from compute.errors import InputError
from compute.model import Result

STAGE_NAMES = ("scene.usdc", "scene.usda", "scene.usd")


def _read_stage(path: Path) -> Result:
    try:
        from usd_export import read_stage
    except ImportError as e:  # the USD reader is part of another package of ours
        raise InputError(f"{path}: cannot read USD stages here ({e})") from None
    try:
        return read_stage(path)
    except InputError:
        raise
    except (OSError, ValueError, RuntimeError) as e:
        raise InputError(f"{path}: cannot read the stage ({e})") from None


def stage_in(folder: Path) -> Path | None:
    """The scene stage inside a result folder, if it has one."""
    for name in STAGE_NAMES:
        if (folder / name).is_file():
            return folder / name
    return None


def _has_read_stage() -> bool:
    try:
        from usd_export import read_stage  # noqa: F401
    except ImportError:
        return False
    return True


def load_result(path: str | Path) -> Result:
    """Result (with points) from a result folder or a stage file; InputError when unusable."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: no such file or folder")
    if path.is_file():
        if path.suffix.lower() not in (".usd", ".usda", ".usdc"):
            raise InputError(f"{path}: expected a result folder or a .usdc/.usda stage")
        result = _read_stage(path)
    else:
        stage = stage_in(path)
        if stage is not None and _has_read_stage():
            result = _read_stage(stage)
        elif (path / "results.json").is_file():
            try:
                result = Result.load(path, with_points=(path / "points.ply").is_file())
            except ValueError as e:
                raise InputError(str(e)) from None
        else:
            raise InputError(f"{path}: no scene.usdc and no results.json in this folder")
    if result.points is None or len(result.points) == 0:
        raise InputError(f"{path}: the result has no point cloud (points.ply / /World/Scan)")
    return result


def fetch_job(server: str, job_id: str, dest: str | Path) -> Path:
    """Download a server job's artefacts into ``dest`` and return the folder to view."""
    try:
        from compute.service import client
    except ImportError as e:
        raise InputError(f"--server: the gRPC client is not available ({e})") from None
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    fetch = getattr(client, "fetch_artifacts", None)
    if fetch is None:
        raise InputError("--server: this client has no fetch_artifacts()")
    fetch(server, job_id, dest)
    return dest
