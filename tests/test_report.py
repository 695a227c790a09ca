"""Reports stage: HTML (self-contained), Dips-style CSVs, atomic writes, pipeline stage."""
import base64
import csv
import io
import re

import numpy as np
import pytest

from compute.assessment import assess_result
from compute.assessment.layouts import random_layout
from compute.config import ReportsConfig
from compute.errors import InputError
from compute.model import InputInfo, Result
from compute.orientation import pole_trend_plunge
from compute.report import bolts_csv, planes_csv, poles_csv, render_reports, reports_stage, write_reports


def _result(nb=40, npl=80, seed=7):
    s, p, b = random_layout(nb, npl, seed=seed)
    for x in s:
        x.plane_count = sum(q.set_id == x.id for q in p)
    r = Result(input=InputInfo(path="scans/drive <7>.ply", points_raw=1000, points_processed=900, format="ply"),
               sets=s, planes=p, bolts=b, timings_s={"read": 0.5, "joint_sets": 1.25, "total": 2.0},
               messages=["a note & <tag>"])
    assess_result(r)
    return r


def _rows(text):
    return list(csv.DictReader(io.StringIO(text)))


def test_planes_and_poles_csv_match_the_planes():
    r = _result()
    planes, poles = _rows(planes_csv(r)), _rows(poles_csv(r))
    assert list(planes[0])[:4] == ["Dip", "Dip Direction", "Set", "Weight"]
    assert list(poles[0])[:4] == ["Trend", "Plunge", "Set", "Weight"]
    assert len(planes) == len(poles) == len(r.planes)
    for p, row, pole in zip(r.planes, planes, poles):
        assert float(row["Dip"]) == pytest.approx(p.dip_deg, abs=0.005)
        assert float(row["Dip Direction"]) == pytest.approx(p.dip_direction_deg, abs=0.005)
        assert int(row["Set"]) == p.set_id == int(pole["Set"])
        assert float(row["Weight"]) == pytest.approx(p.area_m2, abs=1e-4) == float(pole["Weight"])
        t, pl = pole_trend_plunge(p.dip_deg, p.dip_direction_deg)
        assert float(pole["Plunge"]) == pytest.approx(pl, abs=0.01)
        dt = (float(pole["Trend"]) - t + 180) % 360 - 180
        assert abs(dt) < 0.01 or pl < 0.05


def test_bolts_csv_carries_the_assessment():
    r = _result()
    r.bolts[1].confidence = 0.8125  # a detection the verifier judged; the others: no verifier
    rows = _rows(bolts_csv(r))
    assert len(rows) == len(r.bolts)
    outside = set(r.assessment.bolts_outside_all_cones)
    for b, row in zip(r.bolts, rows):
        assert int(row["Bolt"]) == b.id and row["Status"] == b.status
        assert float(row["Exposed Length m"]) == pytest.approx(b.exposed_length_m, abs=1e-4)
        assert row["Crossed Planes"] == ";".join(map(str, b.crossed_plane_ids))
        if b.status == "removed":
            assert row["Outside All Cones"] == ""
        else:
            assert row["Outside All Cones"] == str(int(b.id in outside))
        assert row["Confidence"] == ("" if b.confidence is None else f"{b.confidence:.3f}")
    assert any(row["Crossed Planes"] for row in rows)
    assert {row["Confidence"] == "" for row in rows} == {True, False}  # the sample has both


def test_report_is_self_contained_and_highlights_findings():
    r = _result()
    files = render_reports(r)
    page = files["report.html"].decode()
    assert "<script" not in page and not re.search(r"(src|href)=['\"]https?:", page)
    imgs = re.findall(r'src="data:image/png;base64,([^"]+)"', page)
    assert len(imgs) == 2 and base64.b64decode(imgs[0]) == files["stereonet.png"]
    assert "drive &lt;7&gt;.ply" in page and "a note &amp; &lt;tag&gt;" in page  # escaped
    a = r.assessment
    assert a.unsupported_set_ids and a.bolts_outside_all_cones  # the layout has both
    # one highlighted set row per unsupported set, one highlighted bolt row per out-of-cone bolt
    assert page.count("<span class='badge'>unsupported</span>") == len(a.unsupported_set_ids)
    assert page.count("<span class='badge'>outside all cones</span>") == len(a.bolts_outside_all_cones)
    for s in r.sets:
        assert f"{s.dip_deg:.1f}/{s.dip_direction_deg:05.1f}" in page
    # each bolt row ends with the ids of the sets and planes its bar crosses
    rows = re.findall(r"<tr class=\"[a-z]*\">(<td class=\"l\">\d+.*?)</tr>", page)
    assert len(rows) == len(r.bolts)
    for b, row in zip(r.bolts, rows):
        cells = re.findall(r"<td[^>]*>(.*?)</td>", row)
        assert cells[-1] == (", ".join(map(str, b.crossed_plane_ids)) or "–"), b.id
        assert cells[-2] == (", ".join(map(str, b.crossed_set_ids)) or "–"), b.id
    assert "joint_sets" in page and "1.250" in page  # timings


def test_write_reports_writes_everything_and_nothing_on_failure(tmp_path):
    r = _result()
    paths = write_reports(r, tmp_path, ReportsConfig(projection="equal_area", bolt_colour="roof_deviation"))
    names = sorted(p.name for p in paths)
    assert names == sorted(["stereonet.png", "stereonet.svg", "report.html", "planes.csv", "poles.csv", "bolts.csv"])
    assert sorted(p.name for p in tmp_path.iterdir()) == names  # no temporary files left
    assert (tmp_path / "stereonet.png").read_bytes()[:4] == b"\x89PNG"
    bad = tmp_path / "bad"
    with pytest.raises(InputError, match="reports.projection"):
        write_reports(r, bad, ReportsConfig(projection="polar"))
    assert not bad.exists()


def test_partial_results_write_only_what_exists(tmp_path):
    r = Result(input=InputInfo(path="x.ply", points_raw=10), sets=[], planes=None, bolts=None,
               messages=["no planar rock found"])
    names = sorted(p.name for p in write_reports(r, tmp_path))
    assert names == ["report.html", "stereonet.png", "stereonet.svg"]
    page = (tmp_path / "report.html").read_text()
    assert "No support assessment" in page and "no planar rock found" in page


class _Ctx:
    def __init__(self, result, out_dir):
        self.result, self.out_dir, self.events = result, out_dir, []

    def progress(self, *a):
        self.events.append(a)


def test_stage_writes_into_out_dir(tmp_path):
    ctx = _Ctx(_result(20, 30), tmp_path)
    reports_stage(ctx, ReportsConfig())
    assert (tmp_path / "report.html").exists() and (tmp_path / "bolts.csv").exists()
    assert ctx.events[-1][0] == "reports"
    img = (tmp_path / "stereonet.png").read_bytes()
    from PIL import Image
    im = np.asarray(Image.open(io.BytesIO(img)).convert("L"))
    assert im.std() > 10  # not blank
