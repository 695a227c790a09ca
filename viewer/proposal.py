"""Saving and loading what-if layouts: a USD override layer over the as-built stage
(``usd_export.write_proposal``) plus ``proposal.csv`` beside it (input frame, full
precision), which also serves when no stage exists."""
from __future__ import annotations

import csv
import io
from pathlib import Path

from compute.atomic import atomic_write_text
from compute.errors import InputError
from compute.model import Bolt

from .geometry import make_bolt

COLUMNS = ["id", "status", "collar_x", "collar_y", "collar_z", "axis_x", "axis_y", "axis_z",
           "exposed_length_m", "length_m", "trend_deg", "plunge_deg", "roof_deviation_deg",
           "inside_cone_set_ids", "crossed_set_ids", "crossed_plane_ids"]


def csv_text(bolts: list[Bolt]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(COLUMNS)
    for b in bolts:
        dev = "" if b.roof_deviation_deg is None else repr(float(b.roof_deviation_deg))
        w.writerow([b.id, b.status, *map(repr, map(float, b.collar)), *map(repr, map(float, b.axis)),
                    repr(float(b.exposed_length_m)), "" if b.length_m is None else repr(float(b.length_m)),
                    f"{b.trend_deg:.3f}", f"{b.plunge_deg:.3f}", dev,
                    " ".join(map(str, b.inside_cone_set_ids)), " ".join(map(str, b.crossed_set_ids)),
                    " ".join(map(str, b.crossed_plane_ids))])
    return buf.getvalue()


def read_csv(path: Path, base: list[Bolt]) -> list[Bolt]:
    """Layout from proposal.csv; as-built bolts keep their other fields from ``base``."""
    by_id = {b.id: b for b in base}
    try:
        rows = list(csv.DictReader(path.open(newline="")))
    except OSError as e:
        raise InputError(f"{path}: cannot read proposal ({e})") from None
    if rows and set(COLUMNS) - set(rows[0]):
        raise InputError(f"{path}: not a proposal.csv (missing {sorted(set(COLUMNS) - set(rows[0]))})")
    out = []
    for k, r in enumerate(rows, start=2):
        try:
            bid = int(r["id"])
            collar = [float(r[f"collar_{c}"]) for c in "xyz"]
            axis = [float(r[f"axis_{c}"]) for c in "xyz"]
            dev = None if r["roof_deviation_deg"] == "" else float(r["roof_deviation_deg"])
            b = make_bolt(bid, collar, axis, float(r["exposed_length_m"]),
                          length_m=None if r["length_m"] == "" else float(r["length_m"]),
                          status=r["status"], template=by_id.get(bid))
            b.roof_deviation_deg = dev
        except (KeyError, ValueError) as e:
            raise InputError(f"{path}: line {k}: bad value ({e})") from None
        if b.status not in ("asBuilt", "proposed", "removed"):
            raise InputError(f"{path}: line {k}: status {b.status!r} (asBuilt|proposed|removed)")
        out.append(b)
    return out


def save(model, layer_path: str | Path, base_stage: Path | None) -> list[Path]:
    """Write the proposal layer (when there is a base stage) and proposal.csv; return paths."""
    layer_path = Path(layer_path)
    if layer_path.suffix.lower() not in (".usda", ".usd"):
        raise InputError(f"{layer_path}: a proposal layer must end in .usda")
    written = []
    with model.lock:
        layout = [b for b in model.layout]
        assessment = model.assessment
        if base_stage is not None:
            from usd_export import write_proposal

            write_proposal(base_stage, layout, layer_path, assessment=assessment)
            written.append(layer_path)
        csv_path = layer_path.with_suffix(".csv")
        atomic_write_text(csv_path, csv_text(layout))
        written.append(csv_path)
    return written


def load(model, path: str | Path) -> list[Bolt]:
    """Layout of a saved proposal: its layer read through usd_export.read_stage, or its
    proposal.csv when the layer cannot be read (or ``path`` is the CSV)."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: no such proposal")
    if path.suffix.lower() == ".csv":
        return read_csv(path, model.base)
    try:
        from usd_export import read_stage

        bolts = read_stage(path).bolts or []
    except ImportError:
        csv_path = path.with_suffix(".csv")
        if not csv_path.is_file():
            raise InputError(f"{path}: cannot read USD here and no {csv_path.name} beside it") from None
        return read_csv(csv_path, model.base)
    seen = {b.id for b in bolts}
    # as-built bolts the layer does not mention any more count as removed
    missing = [b for b in model.base if b.id not in seen]
    for b in missing:
        b2 = make_bolt(b.id, b.collar, b.axis, b.exposed_length_m, length_m=b.length_m, status="removed", template=b)
        bolts.append(b2)
    return sorted(bolts, key=lambda b: b.id)
