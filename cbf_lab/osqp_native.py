"""OSQP called natively on a rescaled eq. (24).

Why OSQP needs help here
------------------------
Far from the goal the CLF slack is about gamma V ~ 150 with weight p = 1000, so the
objective is ~1e7 while the controls' own term is ~1. Through qpsolvers, OSQP is set up
from scratch at every step and needs tolerances of 1e-9 (thousands of ADMM iterations)
to land on the active-set solution. This module keeps one OSQP workspace per controller
and solves the same QP rescaled.

The rescaled QP is the same QP
------------------------------
Eq. (24) in z = (u, delta): minimise 1/2 u^T R u + p |delta|^2 subject to the box
u_min <= u <= u_max, the CLF rows a_i^T u - delta_i <= b_i (i < k') and the CBF rows
C u <= d. With sigma_i > 0 and c > 0 (:meth:`NativeOSQP.scaling`) substitute
delta_i = sigma_i w_i, divide CLF row i by sigma_i and the objective by c:

    min  1/2 u^T (R / c) u + sum_i (p sigma_i^2 / c) w_i^2
    s.t. u_min <= u <= u_max,   (a_i / sigma_i)^T u - w_i <= b_i / sigma_i,   C u <= d.

The map (u, delta) -> (u, w) = (u, delta / sigma) is a bijection; it maps the feasible set
of eq. (24) onto the feasible set above (an inequality divided by sigma_i > 0 holds exactly
when the original does), and the objective above is the original one divided by c > 0 at
corresponding points. So (u*, delta*) minimises eq. (24) if and only if (u*, delta*/sigma)
minimises the rescaled QP; both are strictly convex (R > 0, p > 0), so the minimiser is
unique. The multipliers map as lambda = c y for the box and CBF rows and lambda_i =
c y_i / sigma_i for the CLF rows. ``tests/test_osqp_native.py`` checks this numerically:
daqp on the rescaled QP gives daqp's minimiser of eq. (24) on recorded states of S1 and S2.

The choice: sigma_i = max(|b_i|, 1), the slack that u = 0 would need (|L_f V + gamma V|),
and c = max(2 p max_i sigma_i^2, max R), so that the objective at u = 0 is between 1/2 and
k/2 and every Hessian entry is at most 1.

How OSQP is called
------------------
* one ``osqp.OSQP`` workspace, set up once with a fixed sparsity pattern: rows [box on u (m);
  CLF rows (k); CBF rows (capacity); one row 0 = 0], columns [u (m); w (k)]. A step with fewer
  CBF rows than the capacity pads with rows of zeros and bounds -inf..inf (a dropped heading
  CLF row the same way); a step with more grows the capacity (twice the rows) with a new
  setup. The row 0 = 0 (no entries, bounds 0..0) keeps OSQP's polish from ever finding no
  active set, in which case it prints a line on stdout (into notebook outputs) and skips;
* OSQP's own equilibration is off (``scaling=0``): the rescaling above does that job;
* each step updates P's and A's values and the upper bounds in place (through the extension
  object that ``osqp.OSQP`` holds, which skips ~40 us of Python per step; the public methods
  otherwise), then warm starts primal and dual from the previous step's solution mapped into
  this step's scaling;
* loose ADMM tolerances (:data:`OSQP_SETTINGS`, 1e-3) with polishing on: the warm-started
  iterate already carries the right active set, and the polish (a reduced KKT solve) gives
  the exact solution for it;
* every answer is checked against the KKT conditions of eq. (24) in its own units
  (:func:`kkt_errors`). If the check fails (a changed active set the loose ADMM did not
  resolve, typically a row with a tiny multiplier such as a heading CLF row that is just
  met), OSQP is re-run from where it stopped at the tighter tolerances of :data:`RETRY_EPS`
  (1e-4 down to 1e-11)
  and checked again. A point is never called verified unless it passes; the controller's
  ``feasibility_tol`` check stays the final judge of what is returned.
"""

from __future__ import annotations

import math

import numpy as np

#: OSQP settings of the first attempt at each step (OSQP 1.x names; override per controller
#: with ``solver_options``). scaling is off: the rescaling above already makes the problem
#: O(1), and OSQP's own equilibration (10 Ruiz passes) took more iterations on S1 / S2.
#: check_dualgap is off: the gap check multiplies multipliers by the +-1e30 stand-in for an
#: infinite bound. rho adapts every 50 iterations (OSQP 1.x's default, pinned): an adaptation
#: by elapsed time would make the trajectory depend on the machine's load.
OSQP_SETTINGS: dict = {
    "scaling": 0,
    "adaptive_rho": 1,
    "adaptive_rho_interval": 50,
    "eps_abs": 1e-3,
    "eps_rel": 1e-3,
    "max_iter": 20_000,
    "polishing": True,
    "polish_refine_iter": 5,
    "warm_starting": True,
    "check_termination": 5,
    "check_dualgap": False,
    "verbose": False,
}

#: Tolerances of the re-runs when the first answer fails the KKT check, in order: one decade
#: at a time, so that a step whose active set shows at 1e-5 stops there (on S1 this halved the
#: re-runs' ADMM iterations against the ladder 1e-7, 1e-9, 1e-11; S2's cost stayed the same).
RETRY_EPS: tuple[float, ...] = (1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10, 1e-11)

#: KKT check: largest constraint violation (same units as the rows), largest relative
#: stationarity residual, largest relative complementarity product.
KKT_TOL: dict[str, float] = {"primal": 1e-9, "stationarity": 1e-6, "complementarity": 1e-9}

#: OSQP's infinity (``osqp.constant("OSQP_INFTY")``): bounds at or beyond it are absent.
OSQP_INF = 1e30


class OSQPAnswer:
    """One native OSQP solve of eq. (24).

    Attributes
    ----------
    z : numpy.ndarray or None
        (m + k,) the point (u, delta) in eq. (24)'s units; None if OSQP returned no point.
    verified : bool
        Whether z passed the KKT check (:func:`kkt_errors` within :data:`KKT_TOL`).
    attempts : int
        OSQP solves made: 1, or more when the KKT check sent it back with tighter tolerances.
    iterations : int
        ADMM iterations over all attempts.
    osqp_status : str
        OSQP's status of the last attempt (e.g. "solved").
    polish_status : int
        OSQP's polish status of the last attempt (1: the polished point was taken).
    errors : tuple of float
        The KKT errors (primal, stationarity, complementarity) of z (empty if z is None).
    """

    __slots__ = ("z", "verified", "attempts", "iterations", "osqp_status", "polish_status", "errors")

    def __init__(self, z: np.ndarray | None, verified: bool, attempts: int, iterations: int, osqp_status: str,
                 polish_status: int, errors: tuple[float, ...]) -> None:
        self.z = z
        self.verified = verified
        self.attempts = attempts
        self.iterations = iterations
        self.osqp_status = osqp_status
        self.polish_status = polish_status
        self.errors = errors

    @property
    def status(self) -> str:
        """One line: OSQP's status, the polish status, the attempts and the KKT check."""
        text = f"OSQP status {self.osqp_status!r}, polish {self.polish_status}, {self.attempts} attempt(s)"
        if self.z is None:
            return text
        check = "verified" if self.verified else "KKT check failed"
        return text + f", {check} (errors {self.errors[0]:.1e} / {self.errors[1]:.1e} / {self.errors[2]:.1e})"

    def __repr__(self) -> str:
        return f"OSQPAnswer(z={self.z!r}, {self.status})"


def kkt_errors(P_diag: np.ndarray, G: np.ndarray, h: np.ndarray, u_min: np.ndarray, u_max: np.ndarray,
               z: np.ndarray, lam_rows: np.ndarray, lam_box: np.ndarray) -> tuple[float, float, float]:
    """How far (z, multipliers) is from the KKT conditions of eq. (24), in eq. (24)'s units.

    Parameters
    ----------
    P_diag : numpy.ndarray
        (m + k,) diagonal of P = diag(R, 2 p I).
    G, h : numpy.ndarray
        (n, m + k) and (n,) rows G z <= h (CLF, then CBF).
    u_min, u_max : numpy.ndarray
        (m,) input box.
    z : numpy.ndarray
        (m + k,) the point.
    lam_rows : numpy.ndarray
        (n,) multipliers of the rows (>= 0 at an optimum).
    lam_box : numpy.ndarray
        (m,) multipliers of the box (> 0 at u_max, < 0 at u_min).

    Returns
    -------
    primal : float
        Largest violation of a row or of the box (units of the row; 0 if none).
    stationarity : float
        Largest component of P z + G^T lam + lam_box relative to the largest term in it.
    complementarity : float
        Largest multiplier times its row's slack (or its wrong sign), relative to the
        largest multiplier (at least 1).
    """
    m = u_min.shape[0]
    slack = h - G @ z
    primal = max(0.0, -float(slack.min())) if slack.size else 0.0
    zl, lo, hi, lb = z.tolist(), u_min.tolist(), u_max.tolist(), lam_box.tolist()
    comp, lam_max = 0.0, 1.0
    for i in range(m):
        primal = max(primal, zl[i] - hi[i], lo[i] - zl[i])
        comp = max(comp, lb[i] * (hi[i] - zl[i]) if lb[i] > 0 else -lb[i] * (zl[i] - lo[i]))
        lam_max = max(lam_max, abs(lb[i]))
    # P z + G^T lam + lam_box over the rows with a multiplier (a handful), in plain floats
    grad = [d * v for d, v in zip(P_diag.tolist(), zl)]
    residual = grad.copy()
    scale = [abs(g) for g in grad]
    active = lam_rows.nonzero()[0]
    if active.size:
        for row, lam, s in zip(G[active].tolist(), lam_rows[active].tolist(), slack[active].tolist()):
            lam_max = max(lam_max, abs(lam))
            comp = max(comp, lam * s if lam > 0 else -lam)  # a row's slack is >= 0 up to `primal`
            for j, a in enumerate(row):
                t = a * lam
                residual[j] += t
                scale[j] = max(scale[j], abs(t))
    stationarity = 0.0
    for j, (r, sc) in enumerate(zip(residual, scale)):
        if j < m:
            r += lb[j]
            sc = max(sc, abs(lb[j]))
        if r != 0.0:
            stationarity = max(stationarity, abs(r) / sc if sc > 0 else float("inf"))
    return primal, stationarity, comp / lam_max


class NativeOSQP:
    """One OSQP workspace for the QPs of one controller (eq. 24), rescaled, warm started, padded.

    Parameters
    ----------
    R : numpy.ndarray
        (m,) diagonal of the control weight.
    slack_weight : float
        p in p |delta|^2.
    k : int
        Number of CLF slacks (1 or 2); the QP variable is z = (u, delta), m + k entries.
    u_min, u_max : numpy.ndarray
        (m,) input box.
    settings : dict or None
        OSQP settings that override :data:`OSQP_SETTINGS` (``eps_abs`` and ``eps_rel`` are the
        first attempt's; the re-runs use :data:`RETRY_EPS`).

    Raises
    ------
    ValueError
        If ``settings`` names a setting the installed OSQP does not have.
    capacity : int
        CBF rows the first setup makes room for (grown when a step brings more).
    """

    def __init__(self, R: np.ndarray, slack_weight: float, k: int, u_min: np.ndarray, u_max: np.ndarray,
                 settings: dict | None = None, capacity: int = 64) -> None:
        import osqp  # imported on first use: it loads scipy.sparse

        self._osqp = osqp
        self.R = np.asarray(R, dtype=float).copy()
        self.m = self.R.shape[0]
        self.k = int(k)
        self.p = float(slack_weight)
        self.u_min = np.asarray(u_min, dtype=float).copy()
        self.u_max = np.asarray(u_max, dtype=float).copy()
        self.settings = {**OSQP_SETTINGS, **(settings or {})}
        known = {k for k in vars(osqp.OSQP().ext.OSQPSettings) if not k.startswith("_")}
        known |= {"solver_type", "cg_preconditioner"}  # the Python wrapper's own names
        unknown = sorted(set(self.settings) - known)
        if unknown:
            raise ValueError(f"unknown OSQP setting(s) {unknown} for osqp {osqp.__version__}; "
                             f"known settings: {', '.join(sorted(known))}")
        self.P_diag = np.concatenate((self.R, np.full(self.k, 2.0 * self.p)))
        self._solver = None
        self._cap = 0
        self._previous: tuple[np.ndarray, np.ndarray] | None = None  # z, multipliers (workspace's rows)
        self._R_max = float(np.max(self.R))
        #: smallest slack scale: where 2 p sigma^2 = max R, the slack weight meets the control weight
        self.sigma_min = 1.0
        self._tol = tuple(KKT_TOL.values())
        self._ext = None
        self._cold = False
        self.setups = 0
        self._layout(int(capacity))

    # ------------------------------------------------------------------ layout
    @property
    def capacity(self) -> int:
        """CBF rows the current sparsity pattern holds."""
        return self._cap

    def _layout(self, cap: int) -> None:
        """The fixed pattern for ``cap`` CBF rows: CSC of A (rows [box; CLF; CBF; 0 = 0], columns [u; w]).

        The last row has no entries and bounds 0..0: an equality that always holds, so that
        OSQP's polish always finds an active set (with none it prints a line on stdout and
        skips polishing); it changes neither the feasible set nor the solution.
        """
        m, k = self.m, self.k
        self._cap = cap
        self._rows = m + k + cap + 1
        stride = 1 + k + cap  # entries of one u column: its box row, every CLF row, every CBF row
        col = np.concatenate(([0], np.arange(m, m + k + cap)))
        self._A_indices = np.concatenate([np.where(col == 0, j, col) for j in range(m)] + [np.arange(m, m + k)])
        self._A_indptr = np.concatenate((np.arange(m + 1) * stride, m * stride + np.arange(1, k + 1)))
        self._Ax = np.zeros(m * stride + k)
        self._Ax_u = self._Ax[: m * stride].reshape(m, stride)  # row j: the entries of column u_j
        self._Ax_u[:, 0] = 1.0
        self._Ax_w = self._Ax[m * stride:]
        self._lower = np.full(self._rows, -OSQP_INF)
        self._lower[:m] = self.u_min
        self._upper = np.full(self._rows, OSQP_INF)
        self._upper[:m] = self.u_max
        self._lower[-1] = self._upper[-1] = 0.0
        self._Px = np.empty(m + k)
        self._y_scale = np.empty(self._rows)  # y = lam * _y_scale
        self._filled = (-1, -1)  # (CLF rows, CBF rows) whose values the arrays hold; the rest is padding
        self._solver = None
        self._ext = None
        if self._previous is not None:  # keep the warm start across a re-layout: pad the multipliers
            z0, y0 = self._previous
            y = np.zeros(self._rows)
            y[: min(y0.shape[0], self._rows)] = y0[: self._rows]
            self._previous = (z0, y)

    def scaling(self, h_clf: np.ndarray) -> tuple[np.ndarray, float]:
        """The rescaling of this step: (sigma, c) from the CLF right-hand sides.

        Parameters
        ----------
        h_clf : numpy.ndarray
            (k',) right-hand sides b_i = -(L_f V_i + gamma_i V_i) of the CLF rows present (k' <= k).

        Returns
        -------
        sigma : numpy.ndarray
            (k,) slack scales (1 for a dropped row): delta_i = sigma_i w_i.
        c : float
            The objective is divided by c.
        """
        sigma = np.ones(self.k)
        np.maximum(np.abs(h_clf), self.sigma_min, out=sigma[: h_clf.shape[0]])
        c = max(2.0 * self.p * float(np.max(sigma)) ** 2, self._R_max)
        return sigma, c

    def scaled_qp(self, G: np.ndarray, h: np.ndarray, nc: int) -> tuple[np.ndarray, ...]:
        """The rescaled QP of this step as dense arrays (for checks; :meth:`solve` packs it sparse).

        Parameters
        ----------
        G, h : numpy.ndarray
            (nc + N, m + k) and (nc + N,) eq. (24)'s rows G z <= h, the nc CLF rows first.
        nc : int
            Number of CLF rows in G (k, or k - 1 when the heading row is dropped).

        Returns
        -------
        tuple of numpy.ndarray
            P_s (m+k, m+k), G_s (nc+N, m+k), h_s (nc+N,), sigma (k,), c (shape ()) with
            1/2 x^T P_s x s.t. G_s x <= h_s and the box on x[:m]; z = (x[:m], sigma x[m:]).
        """
        sigma, c = self.scaling(h[:nc])
        D = np.concatenate((np.ones(self.m), sigma))
        E = np.ones(G.shape[0])
        E[:nc] = 1.0 / sigma[:nc]
        return (np.diag(self.P_diag * D * D / c), G * E[:, None] * D[None, :], h * E, sigma, np.array(c))

    # ------------------------------------------------------------------ solve
    def _setup(self) -> None:
        from scipy import sparse

        m, k = self.m, self.k
        A = sparse.csc_matrix((self._Ax.copy(), self._A_indices, self._A_indptr), shape=(self._rows, m + k))
        P = sparse.csc_matrix((self._Px.copy(), np.arange(m + k), np.arange(m + k + 1)), shape=(m + k, m + k))
        self._solver = self._osqp.OSQP()
        self._solver.setup(P, np.zeros(m + k), A, self._lower.copy(), self._upper.copy(), **self.settings)
        # The wrapper's update()/solve() add ~40 us of Python per step (bound clipping, an info
        # namespace); the extension object it holds takes the same calls directly.
        self._ext = getattr(self._solver, "_solver", None)
        status = self._osqp.SolverStatus
        self._no_point = {int(status[name]) for name in ("OSQP_PRIMAL_INFEASIBLE", "OSQP_PRIMAL_INFEASIBLE_INACCURATE",
                                                          "OSQP_DUAL_INFEASIBLE", "OSQP_DUAL_INFEASIBLE_INACCURATE",
                                                          "OSQP_NON_CVX")}
        self.setups += 1

    def reset(self) -> None:
        """Forget the previous solution: the next solve starts cold, from x = 0, y = 0."""
        self._previous = None
        self._cold = True

    def solve(self, G: np.ndarray, h: np.ndarray, nc: int) -> OSQPAnswer:
        """Solve eq. (24) for these rows: rescale, update the workspace, warm start, solve, check.

        Parameters
        ----------
        G, h : numpy.ndarray
            (nc + N, m + k) and (nc + N,) rows G z <= h: the nc CLF rows first (CLF row i has
            its slack in column m + i and no other), then the N CBF rows (slack columns 0).
        nc : int
            Number of CLF rows (k, or k - 1 when the heading row is dropped).

        Returns
        -------
        OSQPAnswer
        """
        n_cbf = G.shape[0] - nc
        if n_cbf > self._cap:
            self._layout(2 * n_cbf)
        sigma, ys = self._fill(G, h, nc, n_cbf)
        self._update_workspace(sigma, ys)
        return self._attempts(G, h, nc, n_cbf, sigma, ys)

    def _fill(self, G: np.ndarray, h: np.ndarray, nc: int, n_cbf: int) -> tuple[list[float], np.ndarray]:
        """Write the rescaled P, A and upper bounds of these rows into the workspace's arrays.

        Returns
        -------
        sigma : list of float
            (k,) the slack scales (|h| of each CLF row, at least ``sigma_min``; 1 for a dropped row).
        ys : numpy.ndarray
            The multipliers' scale per workspace row: y = lam * ys.
        """
        m, k = self.m, self.k
        hl = h[:nc].tolist()
        floor = self.sigma_min
        sigma = [max(abs(v), floor) for v in hl] + [1.0] * (k - nc)
        c = max(2.0 * self.p * max(sigma) ** 2, self._R_max)
        # P = diag(R, 2 p sigma^2) / c
        Px = self._Px
        np.multiply(self.R, 1.0 / c, out=Px[:m])
        Px[m:] = [2.0 * self.p * s * s / c for s in sigma]
        # A's values in the fixed pattern (row j of Au: the entries of column u_j); padding stays 0
        Au, up = self._Ax_u, self._upper
        for i in range(nc):
            np.multiply(G[i, :m], 1.0 / sigma[i], out=Au[:, 1 + i])
            self._Ax_w[i] = G[i, m + i]  # -1: (row / sigma_i) (column * sigma_i)
            up[m + i] = hl[i] / sigma[i]
        Au[:, 1 + k:1 + k + n_cbf] = G[nc:, :m].T
        up[m + k:m + k + n_cbf] = h[nc:]
        if (nc, n_cbf) != self._filled:  # rows that became padding: zero values, bounds -inf..inf
            Au[:, 1 + nc:1 + k] = 0.0
            self._Ax_w[nc:] = 0.0
            up[m + nc:m + k] = OSQP_INF
            Au[:, 1 + k + n_cbf:] = 0.0
            up[m + k + n_cbf:m + k + self._cap] = OSQP_INF
            self._filled = (nc, n_cbf)
        # y = lam * scale: 1 / c for the box and CBF rows, sigma_i / c for CLF row i
        ys = self._y_scale
        ys.fill(1.0 / c)
        ys[m:m + k] = [s / c for s in sigma]
        return sigma, ys

    def _update_workspace(self, sigma: list[float], ys: np.ndarray) -> None:
        """Hand the filled arrays to OSQP (set up on first use) and warm start it from the last answer."""
        m, k = self.m, self.k
        if self._solver is None:
            self._setup()
        elif self._ext is not None:
            self._ext.update_data_mat(P_x=self._Px, P_i=None, A_x=self._Ax, A_i=None)
            self._ext.update_data_vec(q=None, l=None, u=self._upper)
        else:
            self._solver.update(Px=self._Px, Ax=self._Ax, u=self._upper)
        if self._cold and self._solver is not None:
            self._solver.warm_start(x=np.zeros(m + k), y=np.zeros(self._rows))
        self._cold = False
        if self._previous is not None:
            z0, y0 = self._previous  # z in eq. (24)'s units, multipliers in the workspace's row order
            x0 = z0.copy()
            x0[m:] /= sigma
            self._solver.warm_start(x=x0, y=y0 * ys)

    def _attempts(self, G: np.ndarray, h: np.ndarray, nc: int, n_cbf: int, sigma: list[float],
                  ys: np.ndarray) -> OSQPAnswer:
        """Solve at the set tolerances, then at each of :data:`RETRY_EPS` until the KKT check passes.

        Each answer is unscaled (z = x with the slacks times sigma, lam = y / ys) and checked
        with :func:`kkt_errors`; the last one is returned, and the tolerances are set back
        when a retry changed them.
        """
        m, k = self.m, self.k
        attempts, iterations = 0, 0
        for eps in (None, *RETRY_EPS):
            if eps is not None:
                self._solver.update_settings(eps_abs=eps, eps_rel=eps)
            if self._ext is not None:
                self._ext.solve()
                info, solution = self._ext.info, self._ext.solution
            else:
                result = self._solver.solve(raise_error=False)
                info, solution = result.info, result
            attempts += 1
            iterations += int(info.iter)
            x = np.asarray(solution.x, dtype=float)
            if info.status_val in self._no_point or x.shape != (m + k,) or not math.isfinite(sum(x.tolist())):
                # infeasible (certificate) or no finite point: try the tighter tolerances, then give up
                answer = OSQPAnswer(None, False, attempts, iterations, info.status, int(info.status_polish), ())
                self._previous = None
                continue
            z = x
            z[m:] *= sigma
            lam = np.asarray(solution.y, dtype=float)
            lam /= ys
            lam_rows = lam[m:m + k + n_cbf] if nc == k else np.concatenate((lam[m:m + nc], lam[m + k:m + k + n_cbf]))
            errors = kkt_errors(self.P_diag, G, h, self.u_min, self.u_max, z, lam_rows, lam[:m])
            verified = errors[0] <= self._tol[0] and errors[1] <= self._tol[1] and errors[2] <= self._tol[2]
            answer = OSQPAnswer(z, verified, attempts, iterations, info.status, int(info.status_polish), errors)
            self._previous = (z, lam)
            if verified:
                break
        if attempts > 1:
            self._solver.update_settings(eps_abs=self.settings["eps_abs"], eps_rel=self.settings["eps_rel"])
        return answer
