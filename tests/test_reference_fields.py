"""cbf_lab.geometry.reference and cbf_lab.geometry.sampling_gap: checked against independent numbers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cbf_lab.errors import ShapeError
from cbf_lab.geometry.reference import brute_force_sdf, rectangle_nonsmooth_distance
from cbf_lab.geometry.sampling_gap import corner_points_h, corner_wedge
from cbf_lab.geometry.shapes import Circle, Rectangle, Union, paper_L

pytestmark = pytest.mark.numbers  # compares computed floats: tools/portability.py runs it under every kernel


# ------------------------------------------------------------------ the sampled reference field
def test_brute_force_sdf() -> None:
    rng = np.random.default_rng(0)
    q = rng.uniform(-2, 2, size=(300, 2))
    circle = Circle(0.7, (0.1, -0.2))
    assert np.allclose(brute_force_sdf(circle, q), np.hypot(*(q - (0.1, -0.2)).T) - 0.7, atol=2e-3)
    rect = Rectangle(1.0, 0.5)
    pts = np.array([[3.0, 0.0], [0.0, -2.0], [2.0, 1.5], [0.5, 0.2], [0.0, 0.0]])
    expected = [2.0, 1.5, math.hypot(1.0, 1.0), -0.3, -0.5]
    assert np.allclose(brute_force_sdf(rect, pts), expected, atol=1e-4)


def test_brute_force_sdf_of_the_L_is_its_exact_field_outside() -> None:
    # by hand: the L of two rectangles; far to the right of the long bar, the distance is to its right edge
    L = paper_L()
    right = float(L.to_shapely().bounds[2])
    far = np.array([[right + 1.5, float(np.mean(L.to_shapely().bounds[1::2]))]])
    assert brute_force_sdf(L, far)[0] == pytest.approx(1.5, abs=1e-4)


def test_brute_force_sdf_bad_input() -> None:
    rect = Rectangle(1.0, 0.5)
    for bad in ([[np.nan, 0.0]], [[0.0, np.inf]], [0.0, 0.0]):
        with pytest.raises(ShapeError, match="points"):
            brute_force_sdf(rect, bad)
    for n in (2, 0, 2.5, True):
        with pytest.raises(ShapeError, match="n_boundary"):
            brute_force_sdf(rect, [[0.0, 0.0]], n_boundary=n)
    with pytest.raises(ShapeError, match="shape"):
        brute_force_sdf("rectangle", [[0.0, 0.0]])
    apart = Union([Rectangle(0.5, 0.5, (-3.0, 0.0)), Rectangle(0.5, 0.5, (3.0, 0.0))])
    with pytest.raises(ShapeError, match="MultiPolygon"):
        brute_force_sdf(apart, [[0.0, 0.0]])


# ------------------------------------------------------------------ erratum 5: where eq. (22) is not smooth
def test_rectangle_nonsmooth_distance() -> None:
    on = np.array([[1.0, 0.5], [-1.0, -0.5], [0.75, 0.25], [0.0, 0.0], [-0.5, 0.0], [0.5, 0.0]])
    assert np.allclose(rectangle_nonsmooth_distance(on, 1.0, 0.5), 0.0, atol=1e-15)
    assert rectangle_nonsmooth_distance([[0.0, 0.3]], 1.0, 0.5)[0] == pytest.approx(0.3)
    assert rectangle_nonsmooth_distance([[2.0, 0.5]], 1.0, 0.5)[0] == pytest.approx(1.0)
    # a tall rectangle is the wide one turned; a square's axis is its two diagonals
    assert rectangle_nonsmooth_distance([[0.3, 0.0]], 0.5, 1.0)[0] == pytest.approx(0.3)
    assert rectangle_nonsmooth_distance([[0.2, 0.2], [0.3, 0.0]], 1.0, 1.0) == pytest.approx(
        [0.0, 0.3 / math.sqrt(2)])


def test_rectangle_nonsmooth_distance_bad_input() -> None:
    for bad in ([[np.nan, 0.0]], [[np.inf, 0.0]], [[0.0, 0.0, 0.0]]):
        with pytest.raises(ShapeError, match="points"):
            rectangle_nonsmooth_distance(bad, 1.0, 0.5)
    for l, w in ((0.0, 0.5), (1.0, -0.5), (np.nan, 0.5), (1.0, np.inf)):
        with pytest.raises(ShapeError, match="half_"):
            rectangle_nonsmooth_distance([[0.0, 0.0]], l, w)


# ------------------------------------------------------------------ the sampling gap
def test_a_right_angled_corner_half_the_spacing_deep_has_both_points_on_its_edges() -> None:
    # independent: the corner's edges are the lines y = -d + |x| (phi = pi/2); a point (x, 0) is |x| - d above them
    s = 0.25
    h = corner_points_h(s / 2, np.pi / 2, s)
    assert np.allclose(h, 0.0, atol=1e-12)
    shallow, deep = corner_points_h(0.05, np.pi / 2, s), corner_points_h(0.2, np.pi / 2, s)
    assert np.allclose(shallow, (s / 2 - 0.05) / np.sqrt(2.0), atol=1e-12) and np.all(deep < 0)
    assert corner_wedge(0.1, 1.0, s).vertices.shape == (3, 2)


def test_the_gap_of_any_angle_is_s_over_two_tan_half_phi() -> None:
    # independent: the edge through the apex (0, -d) at phi/2 from the vertical meets y = 0 at x = d tan(phi/2)
    for phi in (0.6, 1.2, 2.0, 2.6):
        s = 0.3
        depth = s / (2.0 * math.tan(phi / 2.0))
        assert np.allclose(corner_points_h(depth, phi, s), 0.0, atol=1e-12)
        assert np.all(corner_points_h(1.01 * depth, phi, s) < 0) and np.all(corner_points_h(0.99 * depth, phi, s) > 0)


def test_the_corner_refuses_bad_input() -> None:
    for phi in (0.0, math.pi, -1.0, np.nan, np.inf):
        with pytest.raises(ShapeError, match="phi"):
            corner_wedge(0.1, phi, 0.25)
    for s in (0.0, -0.25, np.nan, np.inf):
        with pytest.raises(ShapeError, match="s must"):
            corner_points_h(0.1, 1.0, s)
    for d in (np.nan, np.inf, "deep"):
        with pytest.raises(ShapeError, match="depth"):
            corner_wedge(d, 1.0, 0.25)
