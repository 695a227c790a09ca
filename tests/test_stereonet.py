"""Stereonet: projection against hand-computed points and mplstereonet, rendered contents."""
import time

import numpy as np
import pytest

from compute.assessment import assess_result
from compute.assessment.layouts import random_layout
from compute.errors import InputError
from compute.model import InputInfo, Result
from compute.orientation import axial_angle_deg, dip_dd_to_normal, pole_trend_plunge
from compute.stereonet import (great_circle, inverse_project, pole_density, project, project_vectors,
                               render_stereonet, save_stereonet, small_circle, stereonet_png_bytes)


@pytest.mark.parametrize("projection", ["equal_angle", "equal_area"])
def test_primitive_and_centre(projection):
    x, y = project(37.0, 0.0, projection)  # horizontal line on the primitive circle
    assert np.hypot(x, y) == pytest.approx(1.0, abs=1e-12)
    x, y = project(123.0, 90.0, projection)  # vertical line at the centre
    assert (x, y) == pytest.approx((0.0, 0.0), abs=1e-12)


@pytest.mark.parametrize("trend,plunge", [(0, 30), (90, 45), (200, 60), (315, 10)])
def test_hand_computed_radii_and_azimuth(trend, plunge):
    t = np.radians(trend)
    half = np.radians(90 - plunge) / 2
    x, y = project(trend, plunge, "equal_angle")
    assert (x, y) == pytest.approx((np.tan(half) * np.sin(t), np.tan(half) * np.cos(t)), abs=1e-12)
    x, y = project(trend, plunge, "equal_area")
    r = np.sqrt(2) * np.sin(half)
    assert (x, y) == pytest.approx((r * np.sin(t), r * np.cos(t)), abs=1e-12)
    # a few values by hand: plunge 30 -> Wulff tan(30) = 0.5774, Schmidt sqrt2 sin(30) = 0.7071
    if plunge == 30:
        assert y == pytest.approx(0.70711, abs=1e-5)
        assert project(trend, plunge)[1] == pytest.approx(0.57735, abs=1e-5)


def test_east_plots_right_and_poles_plot_opposite_the_dip_direction():
    x, y = project(90.0, 20.0)
    assert x > 0 and y == pytest.approx(0.0, abs=1e-12)
    # plane 60/100: pole trend 280, plunge 30 -> west of centre
    n = dip_dd_to_normal(60.0, 100.0)
    t, p = pole_trend_plunge(60.0, 100.0)
    assert project_vectors(n) == pytest.approx(project(t, p), abs=1e-12)
    assert project_vectors(-n) == pytest.approx(project(t, p), abs=1e-12)  # axial
    assert project_vectors(n)[0] < 0


@pytest.mark.parametrize("projection,name", [("equal_angle", "equal_angle_stereonet"),
                                             ("equal_area", "equal_area_stereonet")])
def test_agrees_with_mplstereonet_up_to_its_scale(projection, name):
    import matplotlib
    matplotlib.use("Agg")
    import mplstereonet  # noqa: F401  (registers the projections)
    from matplotlib.figure import Figure
    from mplstereonet import stereonet_math as sm

    rng = np.random.default_rng(0)
    trend, plunge = rng.uniform(0, 360, 50), rng.uniform(0, 89, 50)
    ax = Figure().add_subplot(projection=name)
    lon, lat = sm.line(plunge, trend)
    ref = ax.transProjection.transform(np.column_stack([lon, lat]))
    ours = np.column_stack(project(trend, plunge, projection))
    scale = 2.0 if projection == "equal_angle" else np.sqrt(2.0)  # its primitive radius
    assert np.allclose(ref / scale, ours, atol=1e-9)


@pytest.mark.parametrize("projection", ["equal_angle", "equal_area"])
def test_inverse_projection_round_trip(projection):
    rng = np.random.default_rng(1)
    t, p = rng.uniform(0, 360, 100), rng.uniform(0, 90, 100)
    v = inverse_project(*project(t, p, projection), projection)
    from compute.orientation import trend_plunge_to_vector
    assert np.all(axial_angle_deg(v, trend_plunge_to_vector(t, p)) < 1e-6)


def test_great_and_small_circles_lie_where_they_should():
    n = dip_dd_to_normal(70.0, 315.0)
    gx, gy = great_circle(n, "equal_area")
    v = inverse_project(gx, gy, "equal_area")
    assert np.all(np.abs(axial_angle_deg(v, n) - 90.0) < 1e-6)  # lines in the plane
    # the cone of a shallow pole wraps to the opposite side: still 15 deg from the pole everywhere
    shallow = dip_dd_to_normal(85.0, 10.0)
    cx, cy = small_circle(shallow, 15.0, "equal_angle")
    assert np.isnan(cx).sum() >= 1  # broken where it crosses the primitive
    ok = ~np.isnan(cx)
    v = inverse_project(cx[ok], cy[ok], "equal_angle")
    assert np.all(np.abs(axial_angle_deg(v, shallow) - 15.0) < 1e-6)


def test_density_peaks_at_a_cluster():
    rng = np.random.default_rng(2)
    n = dip_dd_to_normal(40.0 + rng.normal(0, 3, 200), 120.0 + rng.normal(0, 3, 200))
    X, Y, D = pole_density(n, "equal_angle", grid=81)
    i = np.nanargmax(D)
    px, py = project_vectors(dip_dd_to_normal(40.0, 120.0))
    assert np.hypot(X.flat[i] - px, Y.flat[i] - py) < 0.06
    assert np.nanmax(D) > 10 and np.nanmin(D) < 1  # concentrated vs uniform
    assert np.isnan(D[0, 0])  # corner outside the primitive


def _result(seed=3, nb=60, npl=120):
    s, p, b = random_layout(nb, npl, seed=seed)
    r = Result(input=InputInfo(path="x", points_raw=0), sets=s, planes=p, bolts=b)
    assess_result(r)
    return r


def _gid(fig, gid):
    return [a for a in fig.axes[0].get_children() if a.get_gid() == gid]


@pytest.mark.parametrize("projection", ["equal_angle", "equal_area"])
def test_rendered_points_are_the_projected_poles_and_bolts(projection):
    r = _result()
    fig = render_stereonet(r, projection=projection)
    for s in r.sets:
        (coll,) = _gid(fig, f"poles-set-{s.id}")
        normals = np.array([p.normal for p in r.planes if p.set_id == s.id])
        assert np.allclose(coll.get_offsets(), np.column_stack(project_vectors(normals, projection)))
        assert _gid(fig, f"cone-{s.id}") and _gid(fig, f"great-circle-{s.id}") and _gid(fig, f"mean-pole-{s.id}")
    active = [b for b in r.bolts if b.status != "removed"]
    (coll,) = _gid(fig, "bolts")
    assert len(coll.get_offsets()) == len(active)
    assert np.allclose(coll.get_array(), [b.exposed_length_m * 100 for b in active])
    # out-of-cone bolts drawn with a red edge, as many as the assessment lists
    red = np.all(np.isclose(coll.get_edgecolors()[:, :3], [1, 0, 0]), axis=1)
    assert red.sum() == len(r.assessment.bolts_outside_all_cones)
    texts = " ".join(t.get_text() for t in fig.texts)
    assert f"poles N={len(r.planes)}" in texts and f"bolts N={len(active)}" in texts


def test_default_is_wulff_with_every_layer_and_legend():
    from matplotlib.colors import to_rgb

    from compute.stereonet import OUTSIDE_COLOUR, SET_COLOURS, set_colour
    from usd_export.geometry import set_colour as usd_set_colour

    r = _result()
    fig = render_stereonet(r)  # no projection given: equal angle
    texts = " ".join(t.get_text() for t in fig.texts)
    assert "Lower hemisphere, equal angle (Wulff)" in texts
    assert _gid(fig, "pole-density")  # density contours
    legend = [t.get_text() for t in fig.legends[0].get_texts()]
    for s in r.sets:
        (coll,) = _gid(fig, f"poles-set-{s.id}")
        normals = np.array([p.normal for p in r.planes if p.set_id == s.id])
        assert np.allclose(coll.get_offsets(), np.column_stack(project_vectors(normals, "equal_angle")))
        assert np.allclose(coll.get_facecolors()[0, :3], to_rgb(set_colour(s.id)))
        (label,) = _gid(fig, f"mean-pole-label-{s.id}")
        assert label.get_text() == str(s.id)
        entry = [t for t in legend if t.startswith(f"Set {s.id} ")]
        assert entry and f"planes N={len(normals)}" in entry[0] and f"{s.dip_direction_deg:03.0f}" in entry[0]
        # one set colour everywhere (stereonet, report, USD/GLB/USDZ) and never the warning red
        assert np.allclose(usd_set_colour(s.id), to_rgb(set_colour(s.id)), atol=1 / 255)
    assert to_rgb(OUTSIDE_COLOUR) not in [to_rgb(c) for c in SET_COLOURS]
    assert any("bolt outside all cones" in t for t in legend) and any("pole density" in t for t in legend)


def test_half_angle_and_deviation_colouring_and_proposals():
    r = _result()
    r.bolts[0].status = "proposed"
    wide = render_stereonet(r, bolt_colour="roof_deviation", half_angle=60.0)
    (coll,) = _gid(wide, "bolts")
    assert np.allclose(coll.get_array(), [b.roof_deviation_deg for b in r.bolts[1:] if b.status != "removed"])
    assert len(_gid(wide, "bolts-proposed")[0].get_offsets()) == 1
    red = np.all(np.isclose(coll.get_edgecolors()[:, :3], [1, 0, 0]), axis=1)
    narrow = render_stereonet(r, half_angle=5.0)
    red_n = np.all(np.isclose(_gid(narrow, "bolts")[0].get_edgecolors()[:, :3], [1, 0, 0]), axis=1)
    assert red.sum() < red_n.sum()
    with pytest.raises(InputError, match="projection"):
        render_stereonet(r, projection="polar")
    with pytest.raises(InputError, match="bolt_colour"):
        render_stereonet(r, bolt_colour="length")


def test_empty_result_still_renders(tmp_path):
    fig = render_stereonet(Result(input=InputInfo(path="x", points_raw=0)))
    png = stereonet_png_bytes(fig)
    assert png[:8] == b"\x89PNG\r\n\x1a\n"


def test_save_png_svg_atomic_and_fast_enough(tmp_path):
    r = _result(nb=100, npl=200)
    render_stereonet(r)  # warm imports
    t0 = time.perf_counter()
    fig = render_stereonet(r)
    png = stereonet_png_bytes(fig)
    elapsed = time.perf_counter() - t0
    assert png[:4] == b"\x89PNG" and elapsed < 5.0  # loose sanity bound; the figure is in make bench
    save_stereonet(fig, tmp_path / "s.png")
    save_stereonet(fig, tmp_path / "s.svg")
    assert (tmp_path / "s.svg").read_text().lstrip().startswith("<?xml")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.png", "s.svg"]
    with pytest.raises(InputError, match="unsupported image format"):
        save_stereonet(fig, tmp_path / "s.jpg")
    assert not (tmp_path / "s.jpg").exists()
