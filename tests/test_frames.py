"""World <-> body frames and the chain rule of eqs. (15)-(20), checked by hand and by finite differences."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cbf_lab.geometry.frames import (
    body_to_world,
    chain_rule,
    cos_sin,
    directions,
    dqb_dtheta,
    pose_partials,
    rotate,
    rotate_derivative,
    rotate_each,
    rotation,
    rotation_derivative,
    unrotate,
    unrotate_each,
    world_to_body,
)

pytestmark = pytest.mark.numbers  # compares computed floats: tools/portability.py runs it under every kernel

RNG_SEEDS = range(8)

# A smooth test field in the body frame: h(q_b) = 1/2 q_b^T A q_b + b^T q_b + c.
A = np.array([[2.0, 0.7], [0.7, 1.3]])
B = np.array([0.4, -1.1])
C = 0.25


def field(q_b: np.ndarray) -> np.ndarray:
    """(N,) values of the quadratic test field."""
    return 0.5 * np.einsum("ni,ij,nj->n", q_b, A, q_b) + q_b @ B + C


def field_grad(q_b: np.ndarray) -> np.ndarray:
    """(N, 2) analytic gradient A q_b + b (A is symmetric)."""
    return q_b @ A + B


def random_pose(rng: np.random.Generator) -> tuple[np.ndarray, float]:
    return rng.uniform(-5.0, 5.0, size=2), float(rng.uniform(-math.pi, math.pi))


def test_rotation_by_hand():
    # A quarter turn maps the x axis onto the y axis.
    R = rotation(math.pi / 2)
    np.testing.assert_allclose(R @ np.array([1.0, 0.0]), [0.0, 1.0], atol=1e-15)
    np.testing.assert_allclose(R @ np.array([0.0, 1.0]), [-1.0, 0.0], atol=1e-15)
    # dR/dtheta against a central difference.
    th, eps = 0.37, 1e-6
    fd = (rotation(th + eps) - rotation(th - eps)) / (2 * eps)
    np.testing.assert_allclose(rotation_derivative(th), fd, atol=1e-9)


def test_world_to_body_by_hand():
    # Robot at (1, 2) heading +90 deg: a world point 1 m further along world +y is 1 m
    # straight ahead (body +x); a point 1 m along world -x is on the robot's left (body +y).
    p = np.array([1.0, 2.0])
    q_w = np.array([[1.0, 3.0], [0.0, 2.0], [1.0, 2.0]])
    q_b = world_to_body(q_w, p, math.pi / 2)
    np.testing.assert_allclose(q_b, [[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]], atol=1e-15)
    # And back.
    np.testing.assert_allclose(body_to_world(q_b, p, math.pi / 2), q_w, atol=1e-15)


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_round_trip(seed):
    rng = np.random.default_rng(seed)
    p, theta = random_pose(rng)
    q_w = rng.uniform(-10.0, 10.0, size=(50, 2))
    q_b = world_to_body(q_w, p, theta)
    np.testing.assert_allclose(body_to_world(q_b, p, theta), q_w, atol=1e-12)
    np.testing.assert_allclose(world_to_body(body_to_world(q_w, p, theta), p, theta), q_w, atol=1e-12)
    # A rigid transform keeps distances to the reference point.
    np.testing.assert_allclose(np.linalg.norm(q_b, axis=1), np.linalg.norm(q_w - p, axis=1), rtol=1e-12)


def composed(q_w: np.ndarray, p: np.ndarray, theta: float) -> np.ndarray:
    return field(world_to_body(q_w, p, theta))


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_chain_rule_against_finite_differences(seed):
    rng = np.random.default_rng(100 + seed)
    p, theta = random_pose(rng)
    q_w = p + rng.uniform(-3.0, 3.0, size=(20, 2))
    grad_b = field_grad(world_to_body(q_w, p, theta))
    dh_dp, dh_dtheta, dh_dqw = chain_rule(grad_b, q_w, p, theta)
    assert dh_dp.shape == (20, 2) and dh_dtheta.shape == (20,) and dh_dqw.shape == (20, 2)

    eps = 1e-6
    fd_p = np.empty((20, 2))
    fd_q = np.empty((20, 2))
    for j in range(2):
        e = np.zeros(2)
        e[j] = eps
        fd_p[:, j] = (composed(q_w, p + e, theta) - composed(q_w, p - e, theta)) / (2 * eps)
        fd_q[:, j] = (composed(q_w + e, p, theta) - composed(q_w - e, p, theta)) / (2 * eps)
    fd_th = (composed(q_w, p, theta + eps) - composed(q_w, p, theta - eps)) / (2 * eps)

    scale = 1.0 + np.abs(fd_p).max()
    np.testing.assert_allclose(dh_dp, fd_p, atol=1e-6 * scale)
    np.testing.assert_allclose(dh_dqw, fd_q, atol=1e-6 * scale)
    np.testing.assert_allclose(dh_dtheta, fd_th, atol=1e-6 * (1.0 + np.abs(fd_th).max()))
    # eq. (19)-(20): translating the robot is the same as translating the points the other way.
    np.testing.assert_allclose(dh_dp, -dh_dqw, atol=1e-15)


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_dqb_dtheta_against_finite_differences(seed):
    rng = np.random.default_rng(200 + seed)
    p, theta = random_pose(rng)
    q_w = rng.uniform(-6.0, 6.0, size=(10, 2))
    eps = 1e-6
    fd = (world_to_body(q_w, p, theta + eps) - world_to_body(q_w, p, theta - eps)) / (2 * eps)
    np.testing.assert_allclose(dqb_dtheta(q_w, p, theta), fd, atol=1e-8)


def test_cos_sin_and_directions_by_hand():
    assert cos_sin(0.0) == (1.0, 0.0)
    c, s = cos_sin(math.pi / 2)
    assert abs(c) < 1e-16 and s == 1.0
    np.testing.assert_allclose(directions([0.0, math.pi / 2, math.pi]), [[1, 0], [0, 1], [-1, 0]], atol=1e-15)
    assert directions(np.zeros(0)).shape == (0, 2)


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_row_forms_match_the_matrices(seed):
    """rotate / unrotate / rotate_derivative (one angle) and rotate_each / unrotate_each (one angle
    per row) are R v, R^T v and R' v for every row, written out by matrix-vector products."""
    rng = np.random.default_rng(seed)
    v = rng.uniform(-3.0, 3.0, size=(20, 2))
    theta = float(rng.uniform(-math.pi, math.pi))
    c, s = cos_sin(theta)
    R, dR = rotation(theta), rotation_derivative(theta)
    by_hand = np.array([R @ row for row in v])
    np.testing.assert_allclose(rotate(v, c, s), by_hand, atol=1e-14)
    np.testing.assert_allclose(unrotate(v, c, s), np.array([R.T @ row for row in v]), atol=1e-14)
    np.testing.assert_allclose(rotate_derivative(v, c, s), np.array([dR @ row for row in v]), atol=1e-14)
    angles = rng.uniform(-math.pi, math.pi, size=len(v))
    ce, se = np.cos(angles), np.sin(angles)
    np.testing.assert_allclose(rotate_each(v, ce, se), np.array([rotation(a) @ row for a, row in zip(angles, v)]),
                               atol=1e-14)
    np.testing.assert_allclose(unrotate_each(v, ce, se),
                               np.array([rotation(a).T @ row for a, row in zip(angles, v)]), atol=1e-14)
    np.testing.assert_allclose(unrotate_each(rotate_each(v, ce, se), ce, se), v, atol=1e-14)


def test_pose_partials_is_the_chain_rule():
    """The controller's form (lever and cos/sin) gives exactly the numbers of chain_rule."""
    rng = np.random.default_rng(3)
    p, theta = random_pose(rng)
    q_w = rng.uniform(-5.0, 5.0, size=(30, 2))
    g = rng.normal(size=(30, 2))
    for a, b in zip(chain_rule(g, q_w, p, theta), pose_partials(g, q_w - p, *cos_sin(theta))):
        np.testing.assert_array_equal(a, b)
