"""HTML of the viewer's panels (sets, bolts, summary, selection), plain functions of the
model so that the tests can read them too."""
from __future__ import annotations

import html

from . import colors
from .design import DesignModel
from .scene import SHORT_PROTRUSION_M

BOLT_SORT_KEYS = {
    "id": lambda b: b.id,
    "exposed length": lambda b: b.exposed_length_m,
    "roof deviation": lambda b: -1 if b.roof_deviation_deg is None else b.roof_deviation_deg,
    "trend": lambda b: b.trend_deg,
    "plunge": lambda b: b.plunge_deg,
    "crossings": lambda b: len(b.crossed_plane_ids),
    "status": lambda b: (bool(b.inside_cone_set_ids), b.status),
    "confidence": lambda b: 2.0 if b.confidence is None else b.confidence,  # ascending: least sure first
}
_TABLE = "<table style='width:100%;font-size:0.78em;border-collapse:collapse'>"
_BAD = "background:#ffd6d6"
_WARN = "background:#ffe9c7"


def _row(cells, style="") -> str:
    return f"<tr style='{style}'>" + "".join(f"<td style='padding:1px 3px'>{c}</td>" for c in cells) + "</tr>"


def _head(cells) -> str:
    return "<tr>" + "".join(f"<th style='text-align:left;padding:1px 3px'>{c}</th>" for c in cells) + "</tr>"


def sets_html(model: DesignModel) -> str:
    a = model.assessment
    unsup = set(a.unsupported_set_ids)
    rows = [_head(["set", "dip/dd", "K", "planes", "in cone", "crossed"])]
    for s in model.sets:
        swatch = f"<span style='color:{colors.hex_colour(colors.set_colour(s.id))}'>&#9632;</span>"
        rows.append(_row([f"{swatch} {s.id}" + (" <b>unsupported</b>" if s.id in unsup else ""),
                          f"{s.dip_deg:.0f}/{s.dip_direction_deg:03.0f}",
                          "-" if s.plane_fisher_k is None else f"{s.plane_fisher_k:.0f}", s.plane_count,
                          a.per_set_bolt_count.get(str(s.id), 0), a.per_set_crossing_count.get(str(s.id), 0)],
                         _BAD if s.id in unsup else ""))
    return _TABLE + "".join(rows) + "</table>"


def bolts_html(model: DesignModel, sort_key: str = "id", descending: bool = False,
               selected: int | None = None, limit: int = 400) -> str:
    bolts = sorted(model.active(), key=BOLT_SORT_KEYS[sort_key], reverse=descending)
    rows = [_head(["bolt", "exp. cm", "dev.°", "trend/plunge", "cones", "crossed"])]
    for b in bolts[:limit]:
        style = _BAD if not b.inside_cone_set_ids else (_WARN if b.exposed_length_m < SHORT_PROTRUSION_M else "")
        if b.id == selected:
            style += ";outline:2px solid #333"
        dev = "-" if b.roof_deviation_deg is None else f"{b.roof_deviation_deg:.0f}"
        name = f"{b.id}" + ("*" if b.status == "proposed" else "")
        rows.append(_row([name, f"{b.exposed_length_m * 100:.0f}", dev, f"{b.trend_deg:03.0f}/{b.plunge_deg:.0f}",
                          ",".join(map(str, b.inside_cone_set_ids)) or "none",
                          ",".join(map(str, b.crossed_plane_ids)) or "-"], style))
    more = f"<div>… {len(bolts) - limit} more</div>" if len(bolts) > limit else ""
    return _TABLE + "".join(rows) + "</table>" + more + "<div style='font-size:0.7em'>* proposed or moved</div>"


def summary_html(model: DesignModel) -> str:
    base, prop = model.counts("asBuilt"), model.counts("proposal")
    def ids(x):
        return ", ".join(map(str, x)) or "none"
    rows = [_head(["", "as-built", "proposal"]),
            _row(["bolts", base.bolts, prop.bolts]),
            _row(["outside all cones", base.outside_all_cones, prop.outside_all_cones],
                 _BAD if prop.outside_all_cones > base.outside_all_cones else ""),
            _row(["unsupported sets", ids(base.unsupported_set_ids), ids(prop.unsupported_set_ids)],
                 _BAD if prop.unsupported_set_ids else "")]
    for s in model.sets:
        k = str(s.id)
        rows.append(_row([f"crossings set {s.id}", base.per_set_crossing_count.get(k, 0),
                          prop.per_set_crossing_count.get(k, 0)]))
    foot = f"<div style='font-size:0.7em'>assessment {model.eval_ms:.1f} ms</div>"
    return _TABLE + "".join(rows) + "</table>" + foot


def selection_html(model: DesignModel, bolt_id: int | None) -> str:
    if bolt_id is None:
        return "<i>click a bolt to select it</i>"
    try:
        b = model.bolt(bolt_id)
    except KeyError:
        return "<i>no bolt selected</i>"
    o = model.outcome.per_bolt.get(b.id)
    psi = "" if o is None else ", ".join(f"S{k}: {v:.0f}°" for k, v in sorted(o.psi_deg.items()))
    cr = [c for c in model.assessment.crossings if c.bolt_id == b.id]
    crossing = "<br>".join(f"plane {c.plane_id} (set {c.set_id}) at {c.depth_m:.2f} m, β {c.beta_deg:.0f}°"
                           for c in cr) or "none"
    dev = "-" if b.roof_deviation_deg is None else f"{b.roof_deviation_deg:.1f}°"
    c = b.collar
    return (f"<b>bolt {b.id}</b> ({html.escape(b.status)})<br>"
            f"collar {c[0]:.2f}, {c[1]:.2f}, {c[2]:.2f}<br>"
            f"exposed {b.exposed_length_m * 100:.1f} cm, length {model.length(b):.2f} m<br>"
            f"trend/plunge {b.trend_deg:.0f}/{b.plunge_deg:.0f}, roof deviation {dev}<br>"
            + ("" if b.confidence is None else f"detection confidence {b.confidence:.2f}<br>")
            + f"inside cones of sets: {', '.join(map(str, b.inside_cone_set_ids)) or '<b>none</b>'}<br>"
            f"ψ to set poles: {psi}<br>crosses: {crossing}")


def rock_html(info: dict | None) -> str:
    if not info:
        return "<i>click the rock to inspect it</i>"
    p = info["point"]
    return (f"<b>rock</b> at {p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}<br>"
            f"local dip/dd {info['dip_deg']:.0f}/{info['dip_direction_deg']:03.0f}<br>"
            f"set {info['set_id'] if info['set_id'] >= 0 else '-'}, "
            f"plane {info['plane_id'] if info['plane_id'] >= 0 else '-'}")
