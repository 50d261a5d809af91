"""Time-varying CBF rows for all collision points at once, eqs. (15)-(20).

For a collision point q_w (world frame, moving with velocity v_o) and a robot at pose
(p, theta) with body-frame field h(q_b) (the RC-ESDF of the robot's shape):

    q_b      = R(theta)^T (q_w - p)                        eq. (15)
    dh/dp    = -R(theta) dh/dq_b                           eq. (19)
    dh/dtheta = (R'(theta)^T (q_w - p)) . dh/dq_b          eq. (19)
    dh/dq_w  =  R(theta) dh/dq_b                           eq. (20)
    dh/dt    =  dh/dq_w . v_o                              below eq. (17)

and the row of the time-varying CBF condition, eq. (18) / (24d):

    L_f h + L_g h u + dh/dt + alpha h >= 0.

Everything is vectorised over the N rows; nothing loops over points in Python.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from cbf_lab.dynamics import RobotModel, SingleIntegrator, Unicycle
from cbf_lab.errors import ArgumentError
from cbf_lab.geometry.frames import cos_sin, pose_partials, rotate, unrotate
from cbf_lab.geometry.shapes import Circle, Rectangle, Shape, Union


@dataclass(slots=True)
class CBFRows:
    """The numbers one step of the QP needs from the CBFs (the controller sees nothing else).

    Attributes
    ----------
    h : numpy.ndarray
        (N,) CBF values h (RC-ESDF minus any offset and margin), metres.
    Lfh : numpy.ndarray
        (N,) L_f h, m/s.
    Lgh : numpy.ndarray
        (N, m) L_g h.
    dh_dt : numpy.ndarray
        (N,) partial time derivative from the obstacles' motion, m/s.
    obstacle : numpy.ndarray
        (N,) int, index of the obstacle each row belongs to.
    """

    h: np.ndarray
    Lfh: np.ndarray
    Lgh: np.ndarray
    dh_dt: np.ndarray
    obstacle: np.ndarray

    def __len__(self) -> int:
        return self.h.shape[0]

    def min_per_obstacle(self, n_obstacles: int) -> np.ndarray:
        """(n_obstacles,) smallest h of each obstacle's rows (inf for an obstacle with no rows)."""
        out = np.full(n_obstacles, np.inf)
        np.minimum.at(out, self.obstacle, self.h)
        return out

    def select(self, mask: np.ndarray) -> "CBFRows":
        """The rows where ``mask`` is True (or at the given indices)."""
        return CBFRows(self.h[mask], self.Lfh[mask], self.Lgh[mask], self.dh_dt[mask], self.obstacle[mask])


def point_rows(
    model: RobotModel,
    robot_shape: Shape,
    x: np.ndarray,
    q_w: np.ndarray,
    v_w: np.ndarray,
    obstacle: np.ndarray,
    offset: np.ndarray | float = 0.0,
    include_dh_dt: bool = True,
) -> CBFRows:
    """CBF rows of world points in the robot's RC-ESDF (the paper's construction).

    Parameters
    ----------
    model : RobotModel
        Robot dynamics.
    robot_shape : cbf_lab.geometry.shapes.Shape
        Robot shape in its body frame (relative to the reference point p).
    x : numpy.ndarray
        (n,) robot state.
    q_w : numpy.ndarray
        (N, 2) collision points in the world frame, metres.
    v_w : numpy.ndarray
        (N, 2) their velocities, m/s.
    obstacle : numpy.ndarray
        (N,) int, owner obstacle of each point.
    offset : float or numpy.ndarray
        Subtracted from the RC-ESDF: a safety margin, or a circle's radius when the point
        is its centre (h = RC-ESDF(centre) - r), metres.
    include_dh_dt : bool
        False drops the dh/dt term (a plain, time-invariant CBF), for the notebook that
        shows why the term is needed.

    Returns
    -------
    CBFRows
    """
    p, theta = model.pose(x)
    c, s = cos_sin(theta)
    d = q_w - p
    h, grad_b = robot_shape.sdf(unrotate(d, c, s))  # q_b of eq. (15)
    return rows_from_body_gradient(model, x, d, h, grad_b, c, s, v_w, obstacle, offset, include_dh_dt)


def rows_from_body_gradient(
    model: RobotModel,
    x: np.ndarray,
    d: np.ndarray,
    h: np.ndarray,
    grad_b: np.ndarray,
    c: float,
    s: float,
    v_w: np.ndarray,
    obstacle: np.ndarray,
    offset: np.ndarray | float = 0.0,
    include_dh_dt: bool = True,
) -> CBFRows:
    """The chain rule of eqs. (19)-(20) for points whose RC-ESDF is already evaluated.

    Parameters
    ----------
    model : RobotModel
    x : numpy.ndarray
        (n,) robot state.
    d : numpy.ndarray
        (N, 2) q_w - p, metres.
    h, grad_b : numpy.ndarray
        (N,) RC-ESDF values and (N, 2) their body-frame gradients dh/dq_b.
    c, s : float
        cos(theta), sin(theta) of the robot's heading.
    v_w : numpy.ndarray
        (N, 2) point velocities, m/s.
    obstacle : numpy.ndarray
        (N,) owner obstacle of each row.
    offset : float or numpy.ndarray
        Subtracted from h, metres.
    include_dh_dt : bool
        Include dh/dt = dh/dq_w . v_w.

    Returns
    -------
    CBFRows
    """
    dh_dp, dh_dtheta, dh_dqw = pose_partials(grad_b, d, c, s)  # eqs. (19)-(20)
    if include_dh_dt:
        dh_dt = dh_dqw[:, 0] * v_w[:, 0] + dh_dqw[:, 1] * v_w[:, 1]
    else:
        dh_dt = np.zeros_like(h)
    return rows_from_partials(model, x, h, dh_dp, dh_dtheta, dh_dt, obstacle, offset)


def rows_from_partials(
    model: RobotModel,
    x: np.ndarray,
    h: np.ndarray,
    dh_dp: np.ndarray,
    dh_dtheta: np.ndarray,
    dh_dt: np.ndarray,
    obstacle: np.ndarray,
    offset: np.ndarray | float = 0.0,
) -> CBFRows:
    """CBF rows from h and its partials with respect to the pose and time (any kind of row).

    Parameters
    ----------
    model : RobotModel
    x : numpy.ndarray
        (n,) robot state.
    h, dh_dp, dh_dtheta, dh_dt : numpy.ndarray
        (N,), (N, 2), (N,), (N,): values, dh/dp, dh/dtheta and the partial time derivative.
    obstacle : numpy.ndarray
        (N,) owner obstacle of each row.
    offset : float or numpy.ndarray
        Subtracted from h, metres.

    Returns
    -------
    CBFRows
        With L_g h = dh/dx g(x) (``model.lie_g_h``) and L_f h = dh/dx f(x) (``model.lie_f_h``;
        zero for a drift-free robot), dh/dx = [dh/dp, dh/dtheta] through the model's pose.
    """
    Lgh = model.lie_g_h(x, dh_dp, dh_dtheta)
    if model.drift_free:
        Lfh = np.zeros_like(h)
    else:
        Lfh = model.lie_f_h(x, dh_dp, dh_dtheta)
    return CBFRows(h - offset, Lfh, Lgh, dh_dt, obstacle)


def min_per_obstacle_steps(steps: list[tuple[np.ndarray, np.ndarray]], n_obstacles: int) -> np.ndarray:
    """:meth:`CBFRows.min_per_obstacle` of many steps at once.

    Parameters
    ----------
    steps : list of (numpy.ndarray, numpy.ndarray)
        Per step, the rows' ``h`` (N,) and ``obstacle`` (N,) arrays.
    n_obstacles : int
        Number of obstacles.

    Returns
    -------
    numpy.ndarray
        (len(steps), n_obstacles) smallest h of each obstacle at each step (inf where an
        obstacle has no row); the same numbers as the per-step method (a minimum is exact).
        When every step has the same sorted owner array (the sampled CBF's case) this is one
        ``np.minimum.reduceat`` over all steps.
    """
    out = np.full((len(steps), n_obstacles), np.inf)
    if not steps:
        return out
    owner = steps[0][1]
    with np.errstate(invalid="ignore"):  # a NaN h stays NaN (the run is then reported "invalid")
        if owner.size and all(o is owner for _, o in steps) and bool(np.all(owner[1:] >= owner[:-1])):
            starts = np.flatnonzero(np.concatenate(([True], owner[1:] != owner[:-1])))
            out[:, owner[starts]] = np.minimum.reduceat(np.stack([h for h, _ in steps]), starts, axis=1)
            return out
        for k, (h, o) in enumerate(steps):
            np.minimum.at(out[k], o, h)
    return out


def smallest_per_obstacle(rows: CBFRows, k: int) -> CBFRows:
    """Keep only the k rows of each obstacle with the smallest h (the authors' unicycle setting).

    Parameters
    ----------
    rows : CBFRows
        All rows.
    k : int
        Rows kept per obstacle; k <= 0 keeps everything.

    Returns
    -------
    CBFRows
        The kept rows, ordered by obstacle then by h.
    """
    if k <= 0:
        return rows
    order = np.lexsort((rows.h, rows.obstacle))
    owner = rows.obstacle[order]
    first = np.searchsorted(owner, owner, side="left")
    rank = np.arange(owner.size) - first
    return rows.select(order[rank < k])


def boundary_length(shape: Shape) -> tuple[float, int]:
    """Perimeter of a shape's boundary and its number of edges.

    Parameters
    ----------
    shape : Shape
        A Circle (perimeter 2 pi r, no edges) or a polygonal shape (Rectangle, Polygon,
        Union: the edges of its outline).

    Returns
    -------
    perimeter : float
        Metres.
    edges : int
        Number of edges (0 for a circle).
    """
    if isinstance(shape, Circle):
        return 2.0 * math.pi * shape.radius, 0
    ring = shape.outline()
    e = np.roll(ring, -1, axis=0) - ring
    return float(np.hypot(e[:, 0], e[:, 1]).sum()), len(ring)


def concatenate(parts: list[CBFRows]) -> CBFRows:
    """Stack several sets of rows into one."""
    if len(parts) == 1:
        return parts[0]
    return CBFRows(
        np.concatenate([r.h for r in parts]),
        np.concatenate([r.Lfh for r in parts]),
        np.concatenate([r.Lgh for r in parts]),
        np.concatenate([r.dh_dt for r in parts]),
        np.concatenate([r.obstacle for r in parts]),
    )


@dataclass
class SampledCBF:
    """Row builder of the paper's method: every obstacle sampled as M collision points (Fig. 1).

    Parameters
    ----------
    model : RobotModel
    robot : Shape
        Robot shape in its body frame (its RC-ESDF).
    obstacles : list of Shape
        Obstacle shapes in their own frames.
    M : int
        Collision points per obstacle (Table I: 24).
    sampling : {"arc_length", "per_edge"}
        Placement on the boundary (see :meth:`Shape.sample_boundary`).
    exact_circles : bool
        A circle becomes one row at its centre with h = RC-ESDF(centre) - radius.
    margin : float
        Subtracted from every h, metres.
    include_dh_dt : bool
        Include the time-varying term.
    spacing : float
        When > 0, ignore ``M`` and give obstacle i ``M_i = max(3, ceil(perimeter_i /
        spacing))`` points (circles too, perimeter 2 pi r), so every obstacle is sampled
        about ``spacing`` metres apart; with ``"per_edge"`` M_i is rounded up to a multiple
        of the obstacle's number of edges. 0 (default): M points on every obstacle.

    Attributes
    ----------
    local : numpy.ndarray
        (N, 2) collision points relative to their obstacle's reference point.
    owner : numpy.ndarray
        (N,) obstacle index of each point.
    offset : numpy.ndarray
        (N,) subtracted from the RC-ESDF (radius for a circle centre, plus the margin).
    """

    model: RobotModel
    robot: Shape
    obstacles: list[Shape]
    M: int = 24
    sampling: str = "arc_length"
    exact_circles: bool = False
    margin: float = 0.0
    include_dh_dt: bool = True
    spacing: float = 0.0

    def points_for(self, shape: Shape) -> int:
        """Number of collision points on one obstacle: ``M``, or from ``spacing`` when > 0.

        Parameters
        ----------
        shape : Shape
            The obstacle's shape.

        Returns
        -------
        int
            ``M`` if ``spacing`` is 0, else ``max(3, ceil(perimeter / spacing))`` (rounded up
            to a multiple of the number of edges for ``"per_edge"`` sampling).
        """
        if self.spacing <= 0:
            return self.M
        perimeter, edges = boundary_length(shape)
        n = max(3, math.ceil(perimeter / self.spacing - 1e-9))
        if self.sampling == "per_edge" and edges:
            n = edges * math.ceil(n / edges)
        return n

    def __post_init__(self) -> None:
        local, owner, offset = [], [], []
        for i, shape in enumerate(self.obstacles):
            if self.exact_circles and isinstance(shape, Circle):
                pts = np.asarray(shape.center, dtype=float).reshape(1, 2)
                off = np.array([shape.radius])
            else:
                pts = shape.sample_boundary(self.points_for(shape), mode=self.sampling)
                off = np.zeros(len(pts))
            local.append(pts)
            owner.append(np.full(len(pts), i))
            offset.append(off + self.margin)
        self.local = np.vstack(local) if local else np.zeros((0, 2))
        self.owner = np.concatenate(owner) if owner else np.zeros(0, dtype=int)
        self.offset = np.concatenate(offset) if offset else np.zeros(0)
        self._boxes = BoxUnionRows.for_robot(self.model, self.robot, self.local, self.owner, self.offset,
                                             self.include_dh_dt)

    def rows(self, x: np.ndarray, positions: np.ndarray, velocities: np.ndarray) -> CBFRows:
        """Rows of every collision point at state x, obstacles at ``positions`` (n_obs, 2) moving at ``velocities``.

        A robot made of axis-aligned rectangles (the paper's L) on either paper robot takes
        the fused kernel :class:`BoxUnionRows` (same rows to rounding); anything else
        :func:`point_rows`.
        """
        if self._boxes is not None:
            return self._boxes.rows(x, positions, velocities)
        q_w = self.local + positions[self.owner]
        return point_rows(self.model, self.robot, x, q_w, velocities[self.owner], self.owner, self.offset,
                          self.include_dh_dt)

    def on_track(self, positions: np.ndarray, velocities: np.ndarray) -> Callable[[int, np.ndarray], CBFRows]:
        """``rows_at(k, x)``: :meth:`rows` at state x with the obstacles at step k of known tracks.

        Parameters
        ----------
        positions, velocities : numpy.ndarray
            (T, n_obs, 2) obstacle reference points (m) and velocities (m/s) at every step.

        Returns
        -------
        callable
            ``rows_at(k, x) -> CBFRows``, the same rows as ``rows(x, positions[k], velocities[k])``
            bit for bit (the fused kernel precomputes what does not depend on x:
            :meth:`BoxUnionRows.on_track`).
        """
        if self._boxes is not None:
            return self._boxes.on_track(positions, velocities)
        return lambda k, x: self.rows(x, positions[k], velocities[k])


def track_rows(builder, positions: np.ndarray, velocities: np.ndarray) -> Callable[[int, np.ndarray], CBFRows]:
    """``rows_at(k, x)`` of any row builder on known obstacle tracks (the closed loop's view of it).

    Parameters
    ----------
    builder : SampledCBF, ExactCBF or any object with ``rows(x, positions, velocities)``
        Its ``on_track(positions, velocities)`` is used when it has one.
    positions, velocities : numpy.ndarray
        (T, n_obs, 2) obstacle tracks, metres and m/s.

    Returns
    -------
    callable
        ``rows_at(k, x) -> CBFRows`` equal to ``builder.rows(x, positions[k], velocities[k])``.
    """
    on_track = getattr(builder, "on_track", None)
    if on_track is not None:
        return on_track(positions, velocities)
    return lambda k, x: builder.rows(x, positions[k], velocities[k])


#: Largest table of precomputed world points (floats, all steps x parts x points x 2) that
#: :meth:`BoxUnionRows.on_track` builds; above it the rows are built step by step.
TRACK_PRECOMPUTE_MAX = 400_000


class BoxUnionRows:
    """Fused rows of eqs. (15)-(20) for a robot that is a union of body-frame rectangles.

    The rows :func:`point_rows` builds with ``Union.sdf`` (h = min_i h_i, the gradient of the
    first minimising part), :func:`~cbf_lab.geometry.frames.pose_partials` and
    ``model.lie_g_h``, with the same floating-point operations on every element (so the same
    numbers, bit for bit: the unicycle's QP has a condition number of about 1e4 and turns a
    one-ulp change of the rows into a 1e-12 m different path), but in one function, without
    per-call validation, and on buffers allocated once. Small numpy calls cost about 0.3 us
    each when their operands have the same shape and 1-2 us when one is broadcast, so every
    per-step operand is laid out at full size: the points are held once per part, (P, N, 2),
    with the parts' centres and half sizes expanded to that shape, and the squared distance
    sum is a product with a (2, 2) matrix of ones (exact: each entry is the one rounding of
    a_x^2 + a_y^2, as einsum gives it). :meth:`on_track` goes further for obstacles whose
    paths are known beforehand (the simulation's case): the world points and their
    velocities are computed for every step at once, leaving one subtraction of the robot's
    position per step.

    Parameters
    ----------
    model : SingleIntegrator or Unicycle
    centers, halves : numpy.ndarray
        (P, 2) centres and half sizes of the rectangles, body frame, metres.
    local, owner, offset : numpy.ndarray
        As in :class:`SampledCBF`: (N, 2) points in their obstacles' frames, (N,) owners, (N,) offsets.
    include_dh_dt : bool
        Include the time-varying term.
    """

    def __init__(self, model: RobotModel, centers: np.ndarray, halves: np.ndarray, local: np.ndarray,
                 owner: np.ndarray, offset: np.ndarray, include_dh_dt: bool = True) -> None:
        self.model = model
        self.unicycle = isinstance(model, Unicycle)
        centers = np.ascontiguousarray(centers, dtype=float)
        halves = np.ascontiguousarray(halves, dtype=float)
        self.centers = centers[:, None, :]
        self.halves = halves[:, None, :]
        self.local, self.owner, self.offset = local, owner, offset
        self.include_dh_dt = include_dh_dt
        P, N = len(centers), len(local)
        self.n_parts, self.n_points = P, N
        # Equal, contiguous blocks of points per obstacle (M on every one: the paper's sampling)
        # broadcast the obstacles' positions and velocities instead of gathering them per point.
        n_obs = int(owner.max()) + 1 if N else 0
        self._blocks = (N > 0 and N % n_obs == 0
                        and bool(np.array_equal(owner, np.repeat(np.arange(n_obs), N // n_obs))))
        self._shape4 = (P, n_obs, N // n_obs if n_obs else 0, 2)
        full = (P, N, 2)
        self._centers_full = np.ascontiguousarray(np.broadcast_to(self.centers, full))
        self._halves_full = np.ascontiguousarray(np.broadcast_to(self.halves, full))
        self._local_rep = np.ascontiguousarray(np.broadcast_to(local, full))
        self._drep = np.empty(full)  # q_w - p once per part; [0] is the (N, 2) d of eq. (15)
        self._qb = np.empty(full)
        self._r = np.empty(full)
        self._a = np.empty(full)
        self._dpos = np.empty(full)
        self._sq = np.empty(full)
        self._h2 = np.empty(full)  # the outside distance, twice (once per coordinate)
        self._grad = np.empty(full)
        self._second = np.empty((N, 2), dtype=bool)
        self._dq = np.empty((N, 2))
        self._vq = np.empty((N, 2))
        self._T = np.empty((N, 3, 2))  # the unicycle's products for L_g h and dh/dt (see _rows)
        self._drev = self._drep[0, :, ::-1]  # (d_y, d_x) of every point, a view
        self._cs = np.empty(2)  # (-cos theta, sin theta)
        self._flip = np.array((1.0, -1.0))
        self._ones = np.ones((2, 2))
        # (P N, 2) views of the per-part buffers, for the matmuls (reshaping per step costs a call each).
        self._drep2, self._qb2, self._sq2, self._h22 = (b.reshape(-1, 2) for b in (self._drep, self._qb, self._sq, self._h2))
        self._hin = np.empty((P, N))
        self._out = np.empty((P, N), dtype=bool)
        self._xa = np.empty((P, N), dtype=bool)
        # R(theta)^T and R(theta) as right factors of row vectors (frames.unrotate, frames.rotate):
        # fixed once for the single integrator's constant heading, refilled every step otherwise.
        self._Rt = np.empty((2, 2))
        self._R = np.empty((2, 2))
        if not self.unicycle:
            self._fill_rotations(*cos_sin(model.heading))
        self._rows = self._make_rows()

    @classmethod
    def for_robot(cls, model: RobotModel, robot: Shape, local: np.ndarray, owner: np.ndarray, offset: np.ndarray,
                  include_dh_dt: bool = True) -> "BoxUnionRows | None":
        """The kernel for ``robot`` if it is a Rectangle or a Union of Rectangles on a paper robot, else None."""
        if type(model) not in (SingleIntegrator, Unicycle) or len(local) == 0:
            return None
        parts = robot.parts if isinstance(robot, Union) else (robot,)
        if not all(isinstance(part, Rectangle) for part in parts):
            return None
        centers = np.array([part.center for part in parts])
        halves = np.array([(part.half_length, part.half_width) for part in parts])
        return cls(model, centers, halves, local, owner, offset, include_dh_dt)

    def _fill_rotations(self, c: float, s: float) -> None:
        """Write ((c, -s), (s, c)) and ((c, s), (-s, c)) into the preallocated 2x2 factors."""
        Rt, R = self._Rt, self._R
        Rt[0, 0] = Rt[1, 1] = R[0, 0] = R[1, 1] = c
        Rt[1, 0] = R[0, 1] = s
        Rt[0, 1] = R[1, 0] = -s
        self._cs[0], self._cs[1] = -c, s

    def rows(self, x: np.ndarray, positions: np.ndarray, velocities: np.ndarray) -> CBFRows:
        """Rows of every collision point at state x; obstacles at ``positions`` (n_obs, 2) moving at ``velocities``."""
        d = self._drep
        if self._blocks:
            np.add(self._local_rep.reshape(self._shape4), positions[None, :, None, :], out=d.reshape(self._shape4))
        else:
            np.add(self._local_rep, np.take(positions, self.owner, axis=0), out=d)
        d -= x[:2]
        if not self.include_dh_dt:
            return self._rows(x, None)
        if self._blocks:
            v = np.broadcast_to(velocities[:, None, :], self._shape4[1:]).reshape(-1, 2)
        else:
            v = np.take(velocities, self.owner, axis=0)
        return self._rows(x, v * self._flip)

    def on_track(self, positions: np.ndarray, velocities: np.ndarray) -> Callable[[int, np.ndarray], CBFRows]:
        """``rows_at(k, x)``: the rows at state x with the obstacles at step k of known tracks.

        The same rows as ``rows(x, positions[k], velocities[k])``, bit for bit; the world
        points q_w = local + position (per part) and the points' velocities are computed for
        all steps here, once.

        Parameters
        ----------
        positions, velocities : numpy.ndarray
            (T, n_obs, 2) obstacle reference points (m) and velocities (m/s) at every step.

        Returns
        -------
        callable
            ``rows_at(k, x) -> CBFRows`` for 0 <= k < T.
        """
        if positions.shape[0] * self._drep.size > TRACK_PRECOMPUTE_MAX:
            # Many points: the per-step work is arithmetic, not call overhead, and the tables would
            # cost more memory traffic than they save. The same rows, bit for bit.
            return lambda k, x: self.rows(x, positions[k], velocities[k])
        world = self._local_rep[None] + np.take(positions, self.owner, axis=1)[:, None]  # (T, P, N, 2)
        flipped_v = np.take(velocities, self.owner, axis=1) * self._flip if self.include_dh_dt else None
        d, subtract, rows = self._drep, np.subtract, self._rows

        def rows_at(k: int, x: np.ndarray) -> CBFRows:
            subtract(world[k], x[:2], out=d)
            return rows(x, None if flipped_v is None else flipped_v[k])

        return rows_at

    def _make_rows(self) -> Callable[[np.ndarray, np.ndarray | None], CBFRows]:
        """The kernel as one closure over its buffers: ``rows(x, flipped_v) -> CBFRows``.

        It reads q_w - p per part from ``self._drep`` and takes the points' velocities as
        (v_x, -v_y) (N, 2), so that dh/dt = dx v_x + dy v_y is one subtraction, dx v_x - dy (-v_y)
        (exact: the same rounding as the sum); ``flipped_v`` None: no dh/dt. A closure, because
        at these sizes (tens of points) a numpy call costs about 0.3 us and an attribute lookup
        a tenth of that: the buffers are bound once here instead of looked up every step.
        """
        # np.dot: the same BLAS gemm as the @ of frames.rotate / unrotate (same numbers), a cheaper call.
        dot, subtract, multiply, divide = np.dot, np.subtract, np.multiply, np.divide
        absolute, maximum, minimum, sqrt, copysign, less, where = (np.abs, np.maximum, np.minimum, np.sqrt,
                                                                   np.copysign, np.less, np.where)
        unicycle, fill_rotations, inside_fields = self.unicycle, self._fill_rotations, self._inside_fields
        drep2, qb, qb2, Rt, R = self._drep2, self._qb, self._qb2, self._Rt, self._R
        centers_full, halves_full, ones = self._centers_full, self._halves_full, self._ones
        r, a, dpos, sq, sq2, h2, h22, grad = (self._r, self._a, self._dpos, self._sq, self._sq2, self._h2,
                                             self._h22, self._grad)
        h2_0, h2_1, hout, grad_0, grad_1 = h2[0, :, 0], h2[-1, :, 0], h2[..., 0], grad[0], grad[-1]
        second_buf, dq_buf, vq_buf, T, drev, cs = self._second, self._dq, self._vq, self._T, self._drev, self._cs
        T0, T1, T2, T_a, T_b, T_a2, T_b2 = T[:, 0], T[:, 1], T[:, 2], T[..., 0], T[..., 1], T[:, :2, 0], T[:, :2, 1]
        P, N, owner, offset = self.n_parts, self.n_points, self.owner, self.offset
        zeros = np.zeros
        with_offset = bool(np.any(offset != 0.0))

        def rows(x: np.ndarray, flipped_v: np.ndarray | None) -> CBFRows:
            if unicycle:
                c, s = cos_sin(float(x[2]))
                fill_rotations(c, s)
            dot(drep2, Rt, out=qb2)  # eq. (15), as frames.unrotate
            # Box fields of every part (Rectangle.sdf): a = |r| - half, h = |max(a, 0)| outside,
            # max(a_x, a_y) inside; the gradient max(a, 0) / h outside, the nearer edge's normal
            # inside (ties toward x), signed like r.
            subtract(qb, centers_full, out=r)
            absolute(r, out=a)
            subtract(a, halves_full, out=a)
            maximum(a, 0.0, out=dpos)
            multiply(dpos, dpos, out=sq)
            dot(sq2, ones, out=h22)  # |max(a, 0)|^2 in both columns
            sqrt(h2, out=h2)
            if h2.min() > 0.0:
                # Every point outside every part (the usual case; False for a NaN too).
                divide(dpos, h2, out=grad)
                copysign(grad, r, out=grad)
                if P == 2:
                    second = less(h2[1], h2[0], out=second_buf)
                    h = minimum(h2_0, h2_1)  # = where(second, h_1, h_0) for positive h
                    g = where(second, grad_1, grad_0)
                elif P == 1:
                    h, g = h2_0.copy(), grad_0
                else:
                    k = np.argmin(hout, axis=0)
                    idx = np.arange(N)
                    h, g = hout[k, idx], grad[k, idx]
            else:
                h, g = inside_fields(r, a, dpos, hout)
            if with_offset:
                h = h - offset
            # eqs. (19)-(20) exactly as pose_partials and model.lie_g_h take them (same roundings).
            dq = dot(g, R, out=dq_buf)  # dh/dq_w, eq. (20), as frames.rotate
            if unicycle:
                # T[:, 0] = (dx (-c), dy s), T[:, 1] = (d_y dx, d_x dy), T[:, 2] = (dx v_x, dy (-v_y)):
                # one subtraction of T's columns gives L_g h = (dh/dp . (cos, sin), dh/dtheta) and dh/dt.
                multiply(dq, cs, out=T0)
                multiply(drev, dq, out=T1)
                if flipped_v is None:
                    Lgh = subtract(T_a2, T_b2)
                    dh_dt = zeros(N)
                else:
                    multiply(dq, flipped_v, out=T2)
                    both = subtract(T_a, T_b)
                    Lgh, dh_dt = both[:, :2], both[:, 2]
            else:
                Lgh = np.negative(dq)  # dh/dp
                if flipped_v is None:
                    dh_dt = zeros(N)
                else:
                    vq = multiply(dq, flipped_v, out=vq_buf)
                    dh_dt = subtract(vq[:, 0], vq[:, 1])  # dh/dq_w . v_o
            return CBFRows(h, zeros(N), Lgh, dh_dt, owner)

        return rows

    def _inside_fields(self, r: np.ndarray, a: np.ndarray, dpos: np.ndarray,
                       hout: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """h (N,) and dh/dq_b (N, 2) of the union when some point is inside (or on) a part (Rectangle.sdf)."""
        out, xa = self._out, self._xa
        ax, ay = a[..., 0], a[..., 1]
        np.greater(hout, 0.0, out=out)
        np.greater_equal(ax, ay, out=xa)
        hP = np.where(out, hout, np.maximum(ax, ay, out=self._hin))
        grad = dpos / np.where(out, hout, 1.0)[..., None]
        inside = ~out
        grad[..., 0] += inside & xa
        grad[..., 1] += np.greater(inside, xa)  # inside and not xa
        np.copysign(grad, r, out=grad)
        # Union: the first part with the smallest h.
        if hP.shape[0] == 1:
            return hP[0], grad[0]
        if hP.shape[0] == 2:
            second = hP[1] < hP[0]
            return np.where(second, hP[1], hP[0]), np.where(second[:, None], grad[1], grad[0])
        k = np.argmin(hP, axis=0)
        idx = np.arange(hP.shape[1])
        return hP[k, idx], grad[k, idx]


def _finite_array(value: object, name: str, shape: tuple[int | None, ...]) -> np.ndarray:
    """``value`` as a float array of ``shape`` (None: any length; a 1-D value stands for one row of a 2-D
    shape) with finite entries, or ArgumentError naming it."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ArgumentError("cbf_margin()", name, value, "must be an array of numbers") from None
    if len(shape) == 2 and a.ndim == 1:
        a = a[None, :]
    if a.ndim != len(shape) or any(want is not None and got != want for got, want in zip(a.shape, shape)):
        want = "(" + ", ".join("N" if w is None else str(w) for w in shape) + ("," if len(shape) == 1 else "") + ")"
        raise ArgumentError("cbf_margin()", name, value, f"has shape {a.shape}; expected {want}")
    if not np.isfinite(a).all():
        raise ArgumentError("cbf_margin()", name, value, "holds NaN or inf")
    return a


def cbf_margin(normals: np.ndarray, u_max: np.ndarray, v_o: np.ndarray) -> np.ndarray:
    """Definition 3's margin m(n) on the boundary h = 0, for a single integrator with an input box.

    At a boundary point with unit normal n (the gradient dh/dq_w), the time-varying condition
    (18) asks for ``sup_{u in U} (L_g h u) + dh/dt >= 0``; with ``L_g h = -n`` and
    ``dh/dt = n . v_o`` (below eq. 17) that is

        m(n) = sum_i |n_i| u_max_i + n . v_o,

    and h is a (time-varying) CBF for the box U at that point when m(n) >= 0: the obstacle
    must not approach faster than the box lets the robot back away. Computed through this
    module's own rows (:func:`point_rows`, points n on a unit-circle robot at the origin).

    Parameters
    ----------
    normals : numpy.ndarray, shape (N, 2)
        Unit normals n of the boundary (world frame), dimensionless; finite (one (2,) normal: N = 1).
    u_max : numpy.ndarray, shape (2,)
        Box bounds |u_x| <= u_max[0], |u_y| <= u_max[1], m/s, > 0.
    v_o : numpy.ndarray, shape (2,)
        Velocity of the obstacle point, m/s; finite.

    Returns
    -------
    numpy.ndarray, shape (N,)
        The margins m(n), m/s.

    Raises
    ------
    cbf_lab.errors.ArgumentError
        If an argument has the wrong shape, holds NaN or inf, or a bound is not positive.
    """
    n = _finite_array(normals, "normals", (None, 2))
    box = _finite_array(u_max, "u_max", (2,))
    if np.any(box <= 0.0):
        raise ArgumentError("cbf_margin()", "u_max", u_max, "every bound must be > 0 m/s")
    v = _finite_array(v_o, "v_o", (2,))
    rows = point_rows(SingleIntegrator(u_max=(float(box[0]), float(box[1]))), Circle(1.0), np.zeros(2), n,
                      np.tile(v, (len(n), 1)), np.zeros(len(n), dtype=int))
    return np.abs(rows.Lgh) @ box + rows.dh_dt
