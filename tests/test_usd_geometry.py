"""Pure geometry behind the exporters: shortest-arc quaternions, bolt bars, ear clipping."""
from __future__ import annotations

import numpy as np
import pytest

from compute.errors import InputError
from compute.model import Bolt
from usd_export.geometry import bolt_bar, quat_from_z, quat_rotate, triangulate_polygon


@pytest.mark.parametrize("d", [[0, 0, 1], [0, 0, -1], [1, 0, 0], [0, -1, 0], [0.3, -0.5, -0.8],
                               [1e-9, 0, -1], [-0.2, 0.1, 0.97]])
def test_quaternion_maps_z_onto_the_axis(d):
    d = np.asarray(d, float) / np.linalg.norm(d)
    q = quat_from_z(d)
    assert np.linalg.norm(q) == pytest.approx(1.0)
    np.testing.assert_allclose(quat_rotate(q, [0, 0, 1]), d, atol=1e-12)
    # shortest arc: the rotation axis is perpendicular to both +Z and d (no twist about d)
    assert abs(q[3]) < 1e-12


def _area(p):
    return 0.5 * abs(np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1]))


def test_ear_clipping_covers_concave_outlines_exactly():
    # an L-shape and a comb, tilted into a steep joint plane
    comb = [[0, 0], [5, 0], [5, 3], [4, 3], [4, 1], [3, 1], [3, 3], [2, 3], [2, 1], [1, 1], [1, 3], [0, 3]]
    for poly in ([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]], comb):
        p2 = np.asarray(poly, float)
        normal = np.array([0.6, -0.3, 0.74])
        normal /= np.linalg.norm(normal)
        u = np.cross(normal, [1, 0, 0])
        u /= np.linalg.norm(u)
        w = np.cross(normal, u)
        p3 = 402310 + p2[:, :1] * u + p2[:, 1:] * w
        for pts in (p3, p3[::-1]):  # either winding
            tris = triangulate_polygon(pts, normal)
            assert len(tris) == len(pts) - 2
            area = sum(0.5 * np.linalg.norm(np.cross(pts[j] - pts[i], pts[k] - pts[i])) for i, j, k in tris)
            assert area == pytest.approx(_area(p2), rel=1e-9)


def test_bar_runs_from_head_to_tip():
    b = Bolt(id=1, centroid=[0, 0, 0], head=[10, 20, -1.1], collar=[10, 20, -1.0], axis=[0, 0, 2.0],
             exposed_length_m=0.1, roof_deviation_deg=0.0, trend_deg=0.0, plunge_deg=90.0, length_m=3.0)
    bar = bolt_bar(b, 2.4)
    np.testing.assert_allclose(bar.tip, [10, 20, 1.9])
    assert bar.length == pytest.approx(3.0) and np.allclose(bar.direction, [0, 0, 1])
    b.length_m = None
    assert bolt_bar(b, 2.4).length == pytest.approx(2.4)
    b.axis = [0, 0, 0]
    with pytest.raises(InputError, match="zero axis"):
        bolt_bar(b)
