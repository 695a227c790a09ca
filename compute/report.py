"""Reports stage: stereonet images, a self-contained HTML report and CSV exports.

Files written into the output folder (each atomically, after everything is rendered in
memory, so a failure leaves no half-written set):
  stereonet.png, stereonet.svg  - ``compute.stereonet.render_stereonet``
  report.html                   - inputs, timings, sets, bolts, histograms, stereonet, findings;
                                  images embedded as data URIs (opens from disk, no network)
  planes.csv                    - one row per joint plane: Dip, Dip Direction, Set, Weight (=area m2), ...
  poles.csv                     - one row per joint plane pole: Trend, Plunge, Set, Weight (=area m2), ...
  bolts.csv                     - one row per bolt: metrics, cone and crossing lists

The CSVs are comma separated with one header row, dips/directions in degrees, so that
Rocscience Dips imports them (map Dip/Dip Direction as DIP/DIPDIRECTION, or Trend/Plunge
as poles in TREND/PLUNGE, Set as the joint-set column and Weight as the quantity/weight
column). Set numbers are the result's set ids; -1 means "no set".

API: ``reports_stage(ctx, cfg)``, ``write_reports(result, out_dir, cfg)``,
``report_html(result, stereonet_png, histograms_png)``, ``render_histograms(result)``,
``planes_csv(result)``, ``poles_csv(result)``, ``bolts_csv(result)``.
"""
from __future__ import annotations

import base64
import csv
import datetime as _dt
import html
import io
from pathlib import Path

import numpy as np

from compute.config import ReportsConfig
from compute.orientation import line_trend_plunge

# ---------------------------------------------------------------------------------- CSV


def _csv(header: list[str], rows: list[list]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows(rows)
    return buf.getvalue()


def _f(x, nd: int = 3) -> str:
    return "" if x is None or (isinstance(x, float) and not np.isfinite(x)) else f"{float(x):.{nd}f}"


def _ids(v: list[int]) -> str:
    return ";".join(str(i) for i in v)


def planes_csv(result) -> str:
    """planes.csv text: Dip, Dip Direction, Set, Weight (area m2), Plane, X, Y, Z, Points."""
    rows = [[_f(p.dip_deg, 2), _f(p.dip_direction_deg, 2), p.set_id, _f(p.area_m2, 4), p.id,
             *(_f(c, 3) for c in p.centroid), p.point_count] for p in result.planes or []]
    return _csv(["Dip", "Dip Direction", "Set", "Weight", "Plane", "X", "Y", "Z", "Points"], rows)


def poles_csv(result) -> str:
    """poles.csv text: Trend, Plunge (of each plane's pole, lower hemisphere), Set, Weight, Plane."""
    planes = result.planes or []
    rows = []
    if planes:
        t, pl = line_trend_plunge(np.array([p.normal for p in planes], dtype=np.float64))
        rows = [[_f(t[i], 2), _f(pl[i], 2), p.set_id, _f(p.area_m2, 4), p.id] for i, p in enumerate(planes)]
    return _csv(["Trend", "Plunge", "Set", "Weight", "Plane"], rows)


def bolts_csv(result) -> str:
    """bolts.csv text: one row per bolt (collar/head in the input frame, lists ';'-separated)."""
    outside = set(result.assessment.bolts_outside_all_cones) if result.assessment else set()
    assessed = result.assessment is not None
    rows = []
    for b in result.bolts or []:
        rows.append([b.id, b.status, _f(b.trend_deg, 2), _f(b.plunge_deg, 2), _f(b.exposed_length_m, 4),
                     _f(b.roof_deviation_deg, 2), *(_f(c, 3) for c in b.collar), *(_f(c, 3) for c in b.head),
                     _f(b.length_m, 3), b.point_count, _f(b.score, 3),
                     "" if not assessed or b.status == "removed" else int(b.id in outside),
                     _ids(b.inside_cone_set_ids), _ids(b.crossed_set_ids), _ids(b.crossed_plane_ids),
                     _f(b.confidence, 3)])
    return _csv(["Bolt", "Status", "Trend", "Plunge", "Exposed Length m", "Roof Deviation deg",
                 "Collar X", "Collar Y", "Collar Z", "Head X", "Head Y", "Head Z", "Length m", "Points",
                 "Score", "Outside All Cones", "Inside Cone Sets", "Crossed Sets", "Crossed Planes",
                 "Confidence"], rows)


# --------------------------------------------------------------------------- histograms


def _active(result) -> list:
    return [b for b in result.bolts or [] if b.status != "removed"]


def render_histograms(result):
    """Figure with histograms and box plots of exposed length (cm) and roof deviation (deg)."""
    from matplotlib.figure import Figure

    bolts = _active(result)
    series = [("Exposed length (cm)", np.array([b.exposed_length_m * 100 for b in bolts], dtype=float), "#3b7dd8"),
              ("Deviation from roof normal (deg)",
               np.array([np.nan if b.roof_deviation_deg is None else b.roof_deviation_deg for b in bolts],
                        dtype=float), "#d8643b")]
    fig = Figure(figsize=(9.0, 3.6), dpi=100)
    gs = fig.add_gridspec(2, 2, height_ratios=[4, 1], hspace=0.08, left=0.07, right=0.98, top=0.9, bottom=0.13)
    for col, (label, v, colour) in enumerate(series):
        v = v[np.isfinite(v)]
        ax = fig.add_subplot(gs[0, col])
        box = fig.add_subplot(gs[1, col], sharex=ax)
        if len(v):
            ax.hist(v, bins=max(5, min(30, len(v) // 3)), color=colour, edgecolor="white")
            box.boxplot(v, orientation="horizontal", widths=0.6, flierprops={"markersize": 3})
            ax.set_title(f"{label}: N={len(v)}, median {np.median(v):.1f}, std {np.std(v):.1f}", fontsize=9)
        else:
            ax.set_title(f"{label}: no values", fontsize=9)
        ax.set_ylabel("bolts", fontsize=8)
        ax.tick_params(labelbottom=False, labelsize=8)
        box.set_yticks([])
        box.set_xlabel(label, fontsize=8)
        box.tick_params(labelsize=8)
    return fig


def _png(fig, dpi: int = 100) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


# ---------------------------------------------------------------------------------- HTML

_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:24px auto;max-width:1180px;
color:#222;padding:0 16px}
h1{font-size:22px;margin:0 0 4px}h2{font-size:17px;margin:26px 0 8px;border-bottom:1px solid #ddd;
padding-bottom:3px}.sub{color:#666;font-size:13px}
table{border-collapse:collapse;font-size:12.5px;margin:4px 0}th,td{border:1px solid #ddd;padding:3px 7px;
text-align:right}th{background:#f3f3f3}td.l,th.l{text-align:left}
tr.warn td{background:#fde8e6}.badge{display:inline-block;background:#c0392b;color:#fff;border-radius:3px;
padding:0 5px;font-size:11px;margin-left:4px}
.cards{display:flex;gap:10px;flex-wrap:wrap;margin:10px 0}.card{border:1px solid #ddd;border-radius:6px;
padding:8px 14px;min-width:110px}.card b{display:block;font-size:20px}.card.bad{border-color:#c0392b;
background:#fdf0ee}.findings li{margin:3px 0}.scroll{max-height:520px;overflow:auto;border:1px solid #eee}
img{max-width:100%}.sw{display:inline-block;width:11px;height:11px;border-radius:2px;margin-right:5px;
vertical-align:-1px}
"""


def _e(x) -> str:
    return html.escape(str(x))


def _table(header: list[str], rows: list[tuple[list[str], bool]], left: int = 0) -> str:
    """rows: (already-escaped cell html, highlight). The first ``left`` columns align left."""
    th = "".join(f'<th class="{"l" if i < left else ""}">{_e(h)}</th>' for i, h in enumerate(header))
    body = []
    for cells, warn in rows:
        tds = "".join(f'<td class="{"l" if i < left else ""}">{c}</td>' for i, c in enumerate(cells))
        body.append(f'<tr class="{"warn" if warn else ""}">{tds}</tr>')
    return f"<table><thead><tr>{th}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def _img(png: bytes, alt: str) -> str:
    return f'<img alt="{_e(alt)}" src="data:image/png;base64,{base64.b64encode(png).decode()}">'


def _num(x, nd: int = 1) -> str:
    return "–" if x is None or (isinstance(x, float) and not np.isfinite(x)) else f"{x:.{nd}f}"


def report_html(result, stereonet_png: bytes, histograms_png: bytes | None) -> str:
    """The self-contained report page (all images as data URIs)."""
    from compute.stereonet import set_colour

    a, inp = result.assessment, result.input
    sets, planes, bolts = result.sets, result.planes, result.bolts
    active = _active(result)
    outside = set(a.bolts_outside_all_cones) if a else set()
    unsupported = set(a.unsupported_set_ids) if a else set()
    parts = [f"<h1>RockSupport report</h1><div class='sub'>{_e(inp.path)} · schema {_e(result.schema)} · "
             f"written {_dt.datetime.now(_dt.timezone.utc).strftime('%Y-%m-%d %H:%M UTC')}</div>"]

    def card(label, value, bad=False):
        return f"<div class='card{' bad' if bad else ''}'>{_e(label)}<b>{_e(value)}</b></div>"

    cards = [card("joint sets", "–" if sets is None else len(sets)),
             card("joint planes", "–" if planes is None else len(planes)),
             card("bolts", "–" if bolts is None else len(active))]
    if a:
        cards += [card("outside all cones", len(outside), bool(outside)),
                  card("unsupported sets", len(unsupported), bool(unsupported)),
                  card("bolt–plane crossings", len(a.crossings))]
    parts.append(f"<div class='cards'>{''.join(cards)}</div>")

    # findings
    items = []
    if a:
        if unsupported:
            items.append("Unsupported sets (no bolt inside their %g° cone): %s" % (
                a.cone_half_angle_deg, ", ".join(f"<b>Set {s}</b>" for s in sorted(unsupported))))
        else:
            items.append(f"Every set has at least one bolt inside its {a.cone_half_angle_deg:g}° cone.")
        if outside:
            ids = sorted(outside)
            more = f" … and {len(ids) - 60} more (highlighted in the bolt table)" if len(ids) > 60 else ""
            items.append(f"{len(ids)} bolts outside every set cone: "
                         + ", ".join(f"<b>{b}</b>" for b in ids[:60]) + more)
        uncrossed = [s.id for s in sets or [] if a.per_set_crossing_count.get(str(s.id), 0) == 0]
        if uncrossed and planes:
            items.append("Sets whose planes no bolt crosses: " + ", ".join(f"Set {s}" for s in uncrossed))
        items.append(f"Assessment: cone half-angle {a.cone_half_angle_deg:g}°, bolt length {a.bolt_length_m:g} m "
                     f"(unless a bolt says otherwise), persistence margin {a.persistence_margin_m:g} m.")
    else:
        items.append("No support assessment in this result.")
    items += [_e(m) for m in result.messages]
    parts.append("<h2>Findings</h2><ul class='findings'>" + "".join(f"<li>{i}</li>" for i in items) + "</ul>")

    # inputs and timings
    off = inp.frame_offset or [0, 0, 0]
    rows = [("scan", _e(inp.path)), ("format", _e(inp.format or "–")), ("points read", f"{inp.points_raw:,}"),
            ("points processed", "–" if inp.points_processed is None else f"{inp.points_processed:,}"),
            ("frame offset (m)", _e(", ".join(f"{c:.3f}" for c in off))),
            ("point spacing (m)", _num(inp.point_spacing_m, 4)), ("support radius (m)", _num(inp.support_radius_m, 4))]
    inputs = _table(["input", "value"], [([k, v], False) for k, v in rows], left=2)
    t = result.timings_s or {}
    trows = [([_e(k), f"{v:.3f}"], False) for k, v in t.items() if k != "total"]
    if "total" in t:
        trows.append((["<b>total</b>", f"<b>{t['total']:.3f}</b>"], False))
    timings = _table(["stage", "seconds"], trows, left=1) if trows else "<p>No timings.</p>"
    parts.append("<h2>Inputs and timings</h2><div style='display:flex;gap:30px;flex-wrap:wrap'>"
                 f"<div>{inputs}</div><div>{timings}<div class='sub'>stages after the report (reports, usd) "
                 "are timed in results.json</div></div></div>")

    parts.append("<h2>Stereonet</h2>" + _img(stereonet_png, "stereonet"))

    # sets
    if sets is not None:
        rows = []
        for s in sets:
            n_in = a.per_set_bolt_count.get(str(s.id), 0) if a else None
            n_x = a.per_set_crossing_count.get(str(s.id), 0) if a else None
            badge = "<span class='badge'>unsupported</span>" if s.id in unsupported else ""
            rows.append(([f"<span class='sw' style='background:{set_colour(s.id)}'></span>Set {s.id}{badge}",
                          f"{s.dip_deg:.1f}/{s.dip_direction_deg:05.1f}", _num(s.plane_fisher_k, 1), _num(s.plane_alpha95_deg, 2),
                          str(s.plane_count), f"{s.point_count:,}", _num(s.spacing_m, 2), _num(s.persistence_m, 2),
                          "–" if n_in is None else str(n_in), "–" if n_x is None else str(n_x)],
                         s.id in unsupported))
        parts.append("<h2>Joint sets</h2>" + _table(
            ["set", "dip/dip dir (°)", "Fisher K (planes)", "α95 (°, planes)", "planes", "points", "spacing (m)",
             "persistence (m)", "bolts in cone", "crossings"], rows, left=1))

    if histograms_png is not None:
        parts.append("<h2>Bolt quality</h2>" + _img(histograms_png, "histograms"))

    # bolts
    if bolts is not None:
        rows = []
        for b in bolts:
            removed = b.status == "removed"
            out = (b.id in outside) and not removed
            badge = "<span class='badge'>outside all cones</span>" if out else ""
            rows.append(([f"{b.id}{badge}", _e(b.status), f"{b.trend_deg:05.1f}/{b.plunge_deg:04.1f}",
                          _num(b.exposed_length_m * 100, 1), _num(b.roof_deviation_deg, 1),
                          ", ".join(_e(f"{c:.2f}") for c in b.collar),
                          _e(_ids(b.inside_cone_set_ids).replace(";", ", ") or "–"),
                          _e(_ids(b.crossed_set_ids).replace(";", ", ") or "–"),
                          _e(_ids(b.crossed_plane_ids).replace(";", ", ") or "–")],
                         out))
        parts.append("<h2>Bolts</h2><div class='scroll'>" + _table(
            ["bolt", "status", "trend/plunge (°)", "exposed (cm)", "roof dev. (°)", "collar (x, y, z)",
             "inside cones of sets", "crossed sets", "crossed planes"], rows, left=2) + "</div>")

    body = "\n".join(parts)
    return (f"<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'><title>RockSupport report – "
            f"{_e(Path(inp.path).name)}</title><style>{_CSS}</style></head><body>\n{body}\n</body></html>\n")


# ------------------------------------------------------------------------------- writing


def render_reports(result, cfg: ReportsConfig | None = None) -> dict[str, bytes]:
    """Every report file rendered in memory: {file name: bytes}."""
    from compute.stereonet import render_stereonet, stereonet_png_bytes

    cfg = cfg or ReportsConfig()
    cfg.validate()
    fig = render_stereonet(result, projection=cfg.projection, bolt_colour=cfg.bolt_colour)
    svg = io.BytesIO()
    fig.savefig(svg, format="svg")
    png = stereonet_png_bytes(fig)
    hist = _png(render_histograms(result)) if result.bolts else None
    files = {"stereonet.png": png, "stereonet.svg": svg.getvalue(),
             "report.html": report_html(result, png, hist).encode("utf-8")}
    if result.planes is not None:
        files["planes.csv"] = planes_csv(result).encode()
        files["poles.csv"] = poles_csv(result).encode()
    if result.bolts is not None:
        files["bolts.csv"] = bolts_csv(result).encode()
    return files


def write_reports(result, out_dir: str | Path, cfg: ReportsConfig | None = None) -> list[Path]:
    """Render everything, then write each file atomically into ``out_dir``; returns the paths."""
    from compute.atomic import atomic_write_bytes

    files = render_reports(result, cfg)
    out = Path(out_dir)
    paths = []
    for name, data in files.items():
        atomic_write_bytes(out / name, data)
        paths.append(out / name)
    return paths


def reports_stage(ctx, cfg: ReportsConfig) -> None:
    """Pipeline stage: writes the report files into ``ctx.out_dir`` (see module docstring)."""
    if ctx.out_dir is None:
        return
    ctx.progress("reports", 0.1, "rendering stereonet and report")
    paths = write_reports(ctx.result, ctx.out_dir, cfg)
    ctx.progress("reports", 1.0, "wrote " + ", ".join(p.name for p in paths))
