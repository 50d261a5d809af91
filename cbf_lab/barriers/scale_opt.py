"""The scale-optimisation baseline (Wang et al., ICRA 2023), in closed form, and its CBF rows.

The paper compares its RC-ESDF against scale optimisation and calls it "unsuitable for
non-convex shapes" without a number; this module is the baseline, so the claim can be
measured (``benchmarks/scale_opt_claim.py``).

The scale factor
----------------
For a convex robot polygon R = {x : a_i . (x - c) <= b_i} (outward unit normals a_i,
offsets b_i > 0 about a centre c strictly inside it) and a convex obstacle polygon O, the
scale factor is the value of the 3-variable LP

    beta = min  beta   over (x, beta)   s.t.  x in O,  a_i . (x - c) <= beta b_i,  beta >= 0,

the smallest scale about c at which the robot touches the obstacle: beta > 1 no contact,
beta = 1 touching, beta < 1 overlap, beta = 0 when c lies in O. Its objective is the gauge
gamma(x) = max_i a_i . (x - c) / b_i of R about c, a convex piecewise-linear function, so the
minimum over O sits at a vertex of O or where an edge of O crosses one of the rays from c
through the robot's vertices (the gauge's kinks). :func:`scale_factor` takes the smaller of

* (obstacle vertex q_k) gamma(q_k) = max_i a_i . (q_k - c) / b_i: the scale at which q_k lies on
  the scaled robot's boundary, on face i;
* (robot vertex v) the entry parameter s_in(v) of the ray c + s (v - c), s >= 0, into O:
  with O = {x : n_j . x <= d_j}, s_in = max over the faces j with n_j . (v - c) < 0 of
  (d_j - n_j . c) / n_j . (v - c) (inf when the ray misses O).

It is exact (the LP's value to rounding: tests/test_scale_opt.py checks 1e-9 against HiGHS
on 300 random pairs) and costs two small array products: no LP solver in the loop.

Active pieces and gradients
---------------------------
Every candidate that attains beta (within ``tol``) is an *active piece*: ``kind`` 0 (an
obstacle vertex k on robot face i, contact point x = q_k) or 1 (robot vertex v on obstacle
face j, x = c + beta (v - c)). Near its configuration a piece is a smooth function whose
gradient with respect to the obstacle's translation o is the LP's dual direction

    m = a_i / b_i  (kind 0),        m = n_j / (n_j . (v - c))  (kind 1),

and, the robot moving rigidly with pose (p, theta), centre c = p + R(theta) c_b:

    dbeta/dp = -m,      dbeta/dtheta = (J m) . (x - p),      dbeta/do = m,

J the rotation by +90 degrees. (Kind 0: beta = (R a_i^b) . (q - p) / b_i - a_i^b . c_b / b_i,
whose theta-derivative is (R' a_i^b) . (q - p) / b_i = (J a_i) . (q - p) / b_i; kind 1 follows
from the quotient rule and collapses to the same form.) The time-varying CBF term is
dbeta/dt = m . v_obs.

At a kink several pieces are active: parallel faces (an obstacle vertex and a robot vertex
at the two ends of the contact segment, beta = min of the two pieces), corner against corner
(four pieces). :func:`scale_factor` returns all of them, and :class:`ScaleOptCBF` gives each
its own row h_j = beta_j - beta_min: at a min-kink that is exactly the condition on beta; at a
max-kink (corner on corner, or a vertex of O on a ray through a robot vertex) it is
conservative.

Near-active pieces (``band``, ``Params.scale_opt_band``)
--------------------------------------------------------
With the active pieces only, the rows switch as soon as another piece becomes the minimum,
and the QP sees one smooth piece at a time. On S2 the hull then chatters: from t = 2.5 s the
pieces of rectangle A alternate (the hull's two robot vertices on the face of A it runs
along, and a vertex of A), their beta less than 0.01 apart; each step's row sees only its own
piece and the heading input flips between +1 and -1 rad/s (22 flips); beta falls below 1 at
t = 3.3 s and the L ends 0.086 m into A. With ``band`` > 0 every candidate (obstacle vertex,
robot-vertex ray) whose value is within ``band`` of beta gets its own row h_j = beta_j -
beta_min too. Each is the CBF row of a smooth function >= the true beta (beta is their
minimum), so the extra rows are conservative, never wrong, and the QP sees the next piece
coming. S2 hull, band swept (``benchmarks/scale_opt_claim.py``, its second table): 0.005 to
0.03 gives no flip, min beta 1.50 and min signed distance +0.290 m; 0.04 and 0.05 leave two
flips (beta dips to 1.31, still > 1, +0.175 m); none arrives (the hull times out on S2). On
S1 band 0.02 changes nothing (hull arrives, +0.157 m) and 0.1 deadlocks the hull, so the
default is 0.02.

Erratum of the baseline (the authors' ``scaled_optimization/derive_cbf_cons.py``)
---------------------------------------------------------------------------------
Their code solves the LP, reads the active constraints at the solution point with a 1e-4
threshold and returns one gradient: ``gradient_case1`` (two robot faces active: a robot
vertex) with ``index_obs[:1]``, the lowest-numbered active obstacle face, or
``gradient_case2`` (one robot face, two obstacle faces: an obstacle vertex). At a kink the
function has two one-sided derivatives and one gradient can be right on one side only.
Their 2 x 1 robot (half sizes 1, 0.5, centre = vertex mean at the origin, theta = 0):

* parallel faces, obstacle [2, 3] x [0.2, 1.2]: beta = 2, contact segment x = 2,
  0.2 <= y <= 1. One-sided finite differences (h = 1e-7) give dbeta/dtheta = +0.2000 for
  theta > 0 and +1.0000 for theta < 0. Their single gradient is +1.0 (case 1, if the LP
  returns the robot's corner (2, 1)) or +0.2 (case 2, the obstacle's corner (2, 0.2)): off by
  0.8, a factor of 5, on the other side. This module returns both pieces, dtheta = 0.2 and 1.0.
* corner on corner, obstacle [2, 3] x [1, 2]: beta = 2 at (2, 1). One-sided differences
  give dbeta/dtheta = +1.0000 (theta > 0) and -4.0000 (theta < 0); their case 1 takes
  obstacle face 0 (the bottom, y >= 1) and returns -4.0: wrong in sign on the theta > 0 side
  (beta grows at rate 1 there; their row says it shrinks at rate 4). This module returns the
  four pieces, dtheta in {+1, -4, +1, -4}. (Numbers: ``tests/test_scale_opt.py::test_erratum_numbers``.)

The authors' choices kept here: the scaling centre is the robot polygon's *vertex mean*
(``Polytopic_Robot.get_center``), which for a rectangle is its centre; beta_min = 1.2 for the
single integrator and 1.5 for the unicycle (``integral_setting.yaml``, ``unicycle_setting.yaml``).

Functions
---------
convex_hull, kernel_polygon, check_convex, faces
    Polygon helpers (the naive L is its kernel, the intersection of its edges' half-planes).
scale_factor
    beta and its active pieces, :class:`ScaleResult`.
pose_gradients
    dbeta/dp, dbeta/dtheta, dbeta/do of every active piece.

Classes
-------
ScaleOptCBF
    The CBF row builder of ``Params.cbf = "scale_opt"`` (shapes "naive", "hull", "parts").
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cbf_lab.barriers.cbf import CBFRows, rows_from_partials
from cbf_lab.dynamics import RobotModel
from cbf_lab.errors import ScaleOptError
from cbf_lab.geometry.frames import cos_sin, cross2, rotate
from cbf_lab.geometry.shapes import Circle, Polygon, Rectangle, Shape, ring_edges

__all__ = [
    "SCALE_OPT_SHAPES", "OBSTACLE_VERTEX", "ROBOT_VERTEX", "CENTRE_INSIDE", "ScaleResult",
    "convex_hull", "kernel_polygon", "check_convex", "faces", "scale_factor", "pose_gradients",
    "ScaleOptCBF", "default_beta_min", "NEAR_ACTIVE_BAND",
]

#: Robot polygons the baseline can be given for a non-convex robot (see :class:`ScaleOptCBF`).
SCALE_OPT_SHAPES = ("naive", "hull", "parts")
#: Piece kinds: an obstacle vertex on a scaled robot face; a scaled robot vertex on an
#: obstacle face; the scaling centre inside the obstacle (beta = 0, no gradient).
OBSTACLE_VERTEX, ROBOT_VERTEX, CENTRE_INSIDE = 0, 1, 2
#: Pieces within this relative distance of the minimum are active (tied).
ACTIVE_TOL = 1e-9
#: The authors' beta_min: single integrator (integral_setting.yaml), unicycle (unicycle_setting.yaml).
AUTHORS_BETA_MIN = {"single_integrator": 1.2, "unicycle": 1.5}
#: The default near-active band (``Params.scale_opt_band``): pieces within it of beta get rows too.
NEAR_ACTIVE_BAND = 0.02
#: Sides of the polygon that stands for a circular obstacle (circumscribed, so conservative).
CIRCLE_SIDES = 16


def default_beta_min(model: RobotModel) -> float:
    """The authors' beta_min for a robot: 1.5 for one with a heading state (the unicycle), else 1.2."""
    return AUTHORS_BETA_MIN["unicycle"] if model.n >= 3 else AUTHORS_BETA_MIN["single_integrator"]


# ----------------------------------------------------------------------------- polygons


def _points(vertices: object, name: str) -> np.ndarray:
    v = np.asarray(vertices, dtype=float)
    if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 3:
        raise ScaleOptError(f"{name} must be an array of shape (V, 2) with V >= 3, got shape {v.shape}")
    if not np.isfinite(v).all():
        raise ScaleOptError(f"{name} must be finite, got NaN or inf in rows "
                            f"{np.flatnonzero(~np.isfinite(v).all(axis=1))[:10].tolist()}")
    return v


def check_convex(vertices: object, name: str = "polygon") -> np.ndarray:
    """The vertices as a float (V, 2) array if they form a counter-clockwise convex polygon.

    Parameters
    ----------
    vertices : array_like, shape (V, 2)
        V >= 3 vertices, metres, CCW, not closed (last != first).
    name : str
        Named in the message.

    Returns
    -------
    numpy.ndarray, shape (V, 2)

    Raises
    ------
    ScaleOptError
        Not (V, 2) finite, a repeated vertex, a reflex (clockwise) turn beyond 1e-12 of the
        polygon's size squared, or zero area.
    """
    v = _points(vertices, name)
    a, b = ring_edges(v)
    e = b - a
    scale = float(np.ptp(v, axis=0).max())
    if scale <= 0 or (np.hypot(e[:, 0], e[:, 1]) <= 1e-12 * scale).any():
        raise ScaleOptError(f"{name} has a repeated vertex or no extent: {v.tolist()}")
    turn = cross2(e, np.roll(e, -1, axis=0))
    if (turn < -1e-12 * scale * scale).any() or turn.sum() <= 0:
        k = int(np.argmin(turn))
        raise ScaleOptError(f"{name} is not a counter-clockwise convex polygon: the turn at vertex "
                            f"{(k + 1) % len(v)} is {turn[k]:.3g} m^2; pass its convex hull (convex_hull) or "
                            "its convex parts")
    return v


def faces(vertices: np.ndarray, center: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Outward unit normals and offsets of a CCW polygon's edges about a centre.

    Parameters
    ----------
    vertices : numpy.ndarray, shape (V, 2)
        CCW vertices, metres; edge i runs from vertex i to vertex i + 1.
    center : numpy.ndarray, shape (2,)
        The centre c, metres.

    Returns
    -------
    normals : numpy.ndarray, shape (V, 2)
        Outward unit normals a_i.
    offsets : numpy.ndarray, shape (V,)
        b_i = a_i . (v_i - c), metres: the polygon is {x : a_i . (x - c) <= b_i} when convex.
    """
    a, b = ring_edges(vertices)
    e = b - a
    n = np.column_stack((e[:, 1], -e[:, 0])) / np.hypot(e[:, 0], e[:, 1])[:, None]
    return n, np.einsum("ij,ij->i", n, a - center)


def convex_hull(points: object) -> np.ndarray:
    """Convex hull of planar points (Andrew's monotone chain), CCW from the lowest-leftmost point.

    Parameters
    ----------
    points : array_like, shape (N, 2)
        N >= 3 finite points, metres.

    Returns
    -------
    numpy.ndarray, shape (H, 2)
        Hull vertices, collinear points dropped.

    Raises
    ------
    ScaleOptError
        For bad input or points that are all collinear.
    """
    p = _points(points, "points")
    p = p[np.lexsort((p[:, 1], p[:, 0]))]

    def chain(pts: np.ndarray) -> list[np.ndarray]:
        out: list[np.ndarray] = []
        for q in pts:
            while len(out) >= 2 and cross2(out[-1] - out[-2], q - out[-2]) <= 0:
                out.pop()
            out.append(q)
        return out

    lower, upper = chain(p), chain(p[::-1])
    hull = np.array(lower[:-1] + upper[:-1])
    if len(hull) < 3:
        raise ScaleOptError("points are collinear: their convex hull has no area")
    start = np.lexsort((hull[:, 0], hull[:, 1]))[0]
    return np.roll(hull, -start, axis=0)


def kernel_polygon(vertices: object) -> np.ndarray:
    """The intersection of the half-planes of a simple CCW polygon's edges (convex, CCW).

    For a convex polygon, the polygon itself; for the paper's L, the square [0, 0.8]^2 at its
    corner: the region a direct use of the baseline's half-space form ``A x <= b`` on a
    non-convex polygon actually describes (the "naive" robot of :class:`ScaleOptCBF`).

    Parameters
    ----------
    vertices : array_like, shape (V, 2)
        CCW vertices, metres.

    Returns
    -------
    numpy.ndarray, shape (K, 2)
        CCW vertices of the kernel, metres.

    Raises
    ------
    ScaleOptError
        For bad input, or an empty or degenerate kernel.
    """
    v = _points(vertices, "vertices")
    n, off = faces(v, np.zeros(2))
    lo, hi = v.min(axis=0), v.max(axis=0)
    poly = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
    for a, b in zip(n, off):  # Sutherland-Hodgman, one half-plane a . x <= b at a time
        side = poly @ a - b
        nxt = np.roll(np.arange(len(poly)), -1)
        out = []
        for k in range(len(poly)):
            p, q, sp, sq = poly[k], poly[nxt[k]], side[k], side[nxt[k]]
            if sp <= 0:
                out.append(p)
            if (sp < 0 < sq) or (sq < 0 < sp):
                out.append(p + (q - p) * (sp / (sp - sq)))
        if len(out) < 3:
            raise ScaleOptError(f"the half-planes of the polygon's edges have an empty kernel: {v.tolist()}")
        poly = np.array(out)
    keep = np.hypot(*(np.roll(poly, -1, axis=0) - poly).T) > 1e-12 * float(np.ptp(v, axis=0).max())
    return check_convex(poly[keep], "kernel")


# ----------------------------------------------------------------------------- beta


@dataclass(frozen=True)
class ScaleResult:
    """The scale factor of a robot-obstacle pair and its active pieces.

    Attributes
    ----------
    beta : float
        The scale factor (dimensionless): > 1 apart, 1 touching, < 1 overlapping, 0 when the
        centre lies in the obstacle.
    kind : numpy.ndarray, shape (P,)
        :data:`OBSTACLE_VERTEX`, :data:`ROBOT_VERTEX` or :data:`CENTRE_INSIDE` per piece.
    vertex, face : numpy.ndarray, shape (P,)
        Kind 0: obstacle vertex k and robot face i; kind 1: robot vertex v and obstacle face j
        (face i runs from vertex i to i + 1); kind 2: -1.
    value : numpy.ndarray, shape (P,)
        The piece's own value (within ``tol`` of ``beta``).
    point : numpy.ndarray, shape (P, 2)
        Contact point x in the world, metres: q_k, or c + value (v - c); the centre for kind 2.
    m : numpy.ndarray, shape (P, 2)
        dvalue/d(obstacle translation), 1/metres (the LP's dual direction); 0 for kind 2.
    center : numpy.ndarray, shape (2,)
        The scaling centre c, metres.
    """

    beta: float
    kind: np.ndarray
    vertex: np.ndarray
    face: np.ndarray
    value: np.ndarray
    point: np.ndarray
    m: np.ndarray
    center: np.ndarray

    def __len__(self) -> int:
        return int(self.kind.shape[0])


def scale_factor(robot_vertices: object, center: object, obstacle_vertices: object,
                 tol: float = ACTIVE_TOL, check: bool = True, band: float = 0.0) -> ScaleResult:
    """beta of a convex robot polygon scaled about ``center`` against a convex obstacle, in closed form.

    Parameters
    ----------
    robot_vertices : array_like, shape (V, 2)
        The robot polygon in the world (at its current pose), CCW, convex, metres.
    center : array_like, shape (2,)
        The scaling centre c, strictly inside the robot polygon, metres (the authors: the
        vertex mean of the robot polygon).
    obstacle_vertices : array_like, shape (K, 2)
        The obstacle polygon in the world, CCW, convex, metres.
    tol : float
        Pieces within ``tol * max(1, beta)`` of the minimum (and faces within it of a vertex's
        maximum) are active.
    check : bool
        Validate the polygons (False: the caller has, e.g. rigid motions of checked ones).
    band : float
        Also return the *near-active* pieces: every candidate (obstacle vertex, robot-vertex
        ray) whose value is within ``band`` (dimensionless, >= 0) of ``beta``, each on its own
        active face(s) (``tol``). 0: the active pieces only.

    Returns
    -------
    ScaleResult
        beta and one entry per active piece (see the module docstring).

    Raises
    ------
    ScaleOptError
        A polygon that is not CCW convex (with ``check``), or a centre not strictly inside
        the robot polygon.
    """
    if check:
        V = check_convex(robot_vertices, "robot polygon")
        Q = check_convex(obstacle_vertices, "obstacle polygon")
        c = np.asarray(center, dtype=float)
        if c.shape != (2,) or not np.isfinite(c).all():
            raise ScaleOptError(f"center must be a finite pair (x, y), got {center!r}")
    else:
        V, Q, c = robot_vertices, obstacle_vertices, center  # type: ignore[assignment]
    A, b = faces(V, c)
    if check and not (b > 1e-12 * float(np.ptp(V, axis=0).max())).all():
        raise ScaleOptError(f"center {c.tolist()} is not strictly inside the robot polygon "
                            f"(offset {float(b.min()):.3g} m from face {int(np.argmin(b))})")
    N, d = faces(Q, np.zeros(2))
    num = d - N @ c  # (G,) d_j - n_j . c: all >= 0 when c lies in O
    if (num >= 0).all():
        empty = np.zeros(1)
        return ScaleResult(0.0, np.array([CENTRE_INSIDE]), np.array([-1]), np.array([-1]), empty,
                           c.reshape(1, 2).copy(), np.zeros((1, 2)), c.copy())
    # obstacle vertices: gauge of R about c
    ratios = ((Q - c) @ A.T) / b  # (K, F)
    gauge = ratios.max(axis=1)
    # robot vertices: entry parameter of the ray c + s (v - c) into O
    W = V - c  # (F, 2)
    D = W @ N.T  # (F, G) n_j . w
    with np.errstate(divide="ignore", invalid="ignore"):
        s = num / D
    entering = D < 0
    s_in = np.maximum(np.where(entering, s, -np.inf).max(axis=1), 0.0)  # s >= 0: the ray, not the line
    s_out = np.where(D > 0, s, np.inf).min(axis=1)
    misses = ((D == 0) & (num < 0)).any(axis=1) | (s_in > s_out + tol * np.maximum(1.0, s_in))
    s_in = np.where(misses, np.inf, s_in)
    beta = float(min(gauge.min(), s_in.min()))
    eps = tol * max(1.0, beta)
    near = beta + max(eps, float(band))
    k0, i0 = np.nonzero((gauge[:, None] <= near) & (ratios >= gauge[:, None] - eps))
    v1, j1 = np.nonzero((s_in[:, None] <= near) & entering & (s >= s_in[:, None] - eps))
    m0 = A[i0] / b[i0, None]
    m1 = N[j1] / D[v1, j1][:, None]
    val0 = ratios[k0, i0]
    val1 = s[v1, j1]
    return ScaleResult(
        beta,
        np.concatenate((np.full(len(k0), OBSTACLE_VERTEX), np.full(len(v1), ROBOT_VERTEX))),
        np.concatenate((k0, v1)), np.concatenate((i0, j1)), np.concatenate((val0, val1)),
        np.vstack((Q[k0], c + val1[:, None] * W[v1])), np.vstack((m0, m1)), c,
    )


def pose_gradients(result: ScaleResult, reference: object) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closed-form gradients of every active piece w.r.t. the robot pose and the obstacle translation.

    The robot moves rigidly about its reference point p (its scaling centre and polygon move with it).

    Parameters
    ----------
    result : ScaleResult
        From :func:`scale_factor` at the current pose.
    reference : array_like, shape (2,)
        The robot's reference point p (the pose's position), metres.

    Returns
    -------
    dbeta_dp : numpy.ndarray, shape (P, 2)
        -m, 1/metres.
    dbeta_dtheta : numpy.ndarray, shape (P,)
        (J m) . (x - p), 1/radian.
    dbeta_do : numpy.ndarray, shape (P, 2)
        m, 1/metres (dbeta/dt = m . v_obs).
    """
    r = result.point - np.asarray(reference, dtype=float)
    m = result.m
    return -m, m[:, 0] * r[:, 1] - m[:, 1] * r[:, 0], m.copy()


# ----------------------------------------------------------------------------- CBF rows


def _obstacle_polygon(shape: Shape, sides: int) -> np.ndarray:
    """An obstacle's convex polygon in its own frame: a circle as a circumscribed ``sides``-gon."""
    if isinstance(shape, Circle):
        ring = shape.outline(sides) - shape.center
        return shape.center + ring / cos_sin(np.pi / sides)[0]
    if isinstance(shape, (Rectangle, Polygon)):
        return check_convex(shape.vertices, "obstacle polygon")
    raise ScaleOptError(f"a scale-optimisation obstacle must be a Circle, Rectangle or convex Polygon, got {shape!r}")


def robot_pieces(robot_vertices: object, robot_parts: object, shape: str) -> list[tuple[np.ndarray, np.ndarray]]:
    """The convex robot polygons (body frame) and their scaling centres for one ``shape``.

    Parameters
    ----------
    robot_vertices : array_like, shape (V, 2)
        The robot polygon in the body frame (relative to its reference point), CCW, metres.
    robot_parts : sequence of array_like, each (4,)
        Rectangles [xmin, ymin, xmax, ymax] in the body frame whose union is the robot.
    shape : {"naive", "hull", "parts"}
        "naive": the half-planes of the polygon's edges as if it were convex (their
        intersection, :func:`kernel_polygon`), centred at the polygon's vertex mean;
        "hull": the convex hull about its vertex mean; "parts": every part about its vertex
        mean (a convex polygon's own vertices when there are no parts).

    Returns
    -------
    list of (numpy.ndarray (K, 2), numpy.ndarray (2,))

    Raises
    ------
    ScaleOptError
        Unknown ``shape``, or a polygon the baseline cannot take.
    """
    v = _points(robot_vertices, "robot vertices")
    if shape == "naive":
        kernel = kernel_polygon(v)
        return [(kernel, v.mean(axis=0))]
    if shape == "hull":
        hull = convex_hull(v)
        return [(hull, hull.mean(axis=0))]
    if shape == "parts":
        parts = [np.asarray(p, dtype=float) for p in (robot_parts or ())]
        if not parts:
            convex = check_convex(v, "robot polygon")
            return [(convex, convex.mean(axis=0))]
        out = []
        for x0, y0, x1, y1 in parts:
            rect = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
            out.append((check_convex(rect, "robot part"), rect.mean(axis=0)))
        return out
    raise ScaleOptError(f"unknown scale_opt_shape {shape!r}; use one of {', '.join(SCALE_OPT_SHAPES)}")


@dataclass
class ScaleOptCBF:
    """Row builder of the scale-optimisation baseline: one row per active piece per (robot polygon, obstacle).

    h = beta - beta_min (dimensionless), L_g h from the pose gradients through ``model.lie_g_h``,
    dh/dt = m . v_obs. A circular obstacle is replaced by its circumscribed
    :data:`CIRCLE_SIDES`-gon (the baseline needs polygons; circumscribed, so never smaller).

    Parameters
    ----------
    model : RobotModel
    robot_vertices : numpy.ndarray, shape (V, 2)
        Robot polygon in the body frame, metres.
    robot_parts : sequence of numpy.ndarray
        Its rectangle parts [xmin, ymin, xmax, ymax] (body frame), for ``shape = "parts"``.
    obstacles : list of Shape
        Obstacle shapes in their own frames (Circle, Rectangle, convex Polygon).
    shape : {"naive", "hull", "parts"}
        See :func:`robot_pieces`.
    beta_min : float
        The safe set is beta >= beta_min (> 1); 0: the authors' value (:func:`default_beta_min`).
    include_dh_dt : bool
        Include the time-varying term.
    band : float
        Near-active band (``Params.scale_opt_band``, dimensionless >= 0): every piece within it
        of the pair's beta gets its own row too (see "Near-active pieces" in the module
        docstring); 0: the active pieces only.

    Attributes
    ----------
    local : numpy.ndarray, shape (N, 2)
        Obstacle polygon vertices relative to their obstacle's reference point (the record's
        "collision points").
    owner : numpy.ndarray, shape (N,)
        Their obstacles.
    pairs : int
        (robot polygon, obstacle) pairs, i.e. LPs replaced per step.
    """

    model: RobotModel
    robot_vertices: np.ndarray
    robot_parts: tuple = ()
    obstacles: list[Shape] = field(default_factory=list)
    shape: str = "parts"
    beta_min: float = 0.0
    include_dh_dt: bool = True
    band: float = NEAR_ACTIVE_BAND

    def __post_init__(self) -> None:
        if self.beta_min == 0.0:
            self.beta_min = default_beta_min(self.model)
        if not (np.isfinite(self.band) and self.band >= 0.0):
            raise ScaleOptError(f"band must be a finite number >= 0, got {self.band!r}")
        if not (np.isfinite(self.beta_min) and self.beta_min > 1.0):
            raise ScaleOptError(f"beta_min must be a finite number > 1 (beta <= 1 is contact), got {self.beta_min!r}")
        self.pieces = robot_pieces(self.robot_vertices, self.robot_parts, self.shape)
        self._polygons = [_obstacle_polygon(s, CIRCLE_SIDES) for s in self.obstacles]
        self.local = np.vstack(self._polygons) if self._polygons else np.zeros((0, 2))
        self.owner = (np.concatenate([np.full(len(p), i) for i, p in enumerate(self._polygons)])
                      if self._polygons else np.zeros(0, dtype=int))
        self.pairs = len(self.pieces) * len(self._polygons)

    def rows(self, x: np.ndarray, positions: np.ndarray, velocities: np.ndarray) -> CBFRows:
        """Rows of every active piece of every (robot polygon, obstacle) pair at state x.

        Parameters
        ----------
        x : numpy.ndarray, shape (n,)
        positions, velocities : numpy.ndarray, shape (n_obs, 2)
            Obstacle reference points (metres) and velocities (m/s).

        Returns
        -------
        CBFRows
            h = beta_piece - beta_min (dimensionless), ordered by robot polygon then obstacle.
        """
        p, theta = self.model.pose(x)
        c, s = cos_sin(theta)
        world = [(rotate(verts, c, s) + p, rotate(centre[None, :], c, s)[0] + p) for verts, centre in self.pieces]
        h, dp, dth, dt, owner = [], [], [], [], []
        for i, poly in enumerate(self._polygons):
            q = poly + positions[i]
            for verts, centre in world:
                res = scale_factor(verts, centre, q, check=False, band=self.band)
                g_p, g_th, g_o = pose_gradients(res, p)
                h.append(res.value)
                dp.append(g_p)
                dth.append(g_th)
                dt.append(g_o @ velocities[i] if self.include_dh_dt else np.zeros(len(res)))
                owner.append(np.full(len(res), i))
        if not h:
            return rows_from_partials(self.model, x, np.zeros(0), np.zeros((0, 2)), np.zeros(0), np.zeros(0),
                                      np.zeros(0, dtype=int))
        return rows_from_partials(self.model, x, np.concatenate(h), np.vstack(dp), np.concatenate(dth),
                                  np.concatenate(dt), np.concatenate(owner), self.beta_min)
