"""Static share: the scene as one self-contained HTML page (viser's scene serializer)
that opens from disk with no server (read-only: no panels, no editing)."""
from __future__ import annotations

from pathlib import Path

from compute.atomic import atomic_write_text
from compute.errors import InputError


def export_html(model, out, *, max_points: int = 1_000_000, voxel_m: float = 0.0, proposal=None) -> int:
    """Write the page for ``model`` (optionally with a proposal loaded) to ``out``; bytes written."""
    from .app import ViewerApp

    out = Path(out)
    if out.suffix.lower() not in (".html", ".htm"):
        raise InputError(f"--export-html {out}: the file name must end in .html")
    app = ViewerApp(model, port=0, max_points=max_points, voxel_m=voxel_m, gui=False)
    try:
        if proposal:
            app.load_proposal(proposal)
        page = app.server.get_scene_serializer().as_html()
    finally:
        app.stop()
    atomic_write_text(out, page)
    return len(page.encode())
