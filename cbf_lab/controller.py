"""The CLF-CBF-QP of eq. (24): daqp and OSQP called directly, every other backend through qpsolvers.

Decision variable z = (u, delta) with u in R^m and one slack per CLF:

    min   1/2 u^T R u + delta^T H delta                       (24a), H = p I
    s.t.  L_f V_d + L_g V_d u + gamma_d V_d <= delta_d        (24b)
          L_f V_th + L_g V_th u + gamma_th V_th <= delta_th   (24c), unicycle only
          L_f h_ij + L_g h_ij u + dh_ij/dt + alpha h_ij >= 0  (24d), every collision point
          u_min <= u <= u_max                                 (24e)

In qpsolvers' form (1/2 z^T P z + q^T z, G z <= h, lb <= z <= ub) that is P = diag(R, 2H),
q = 0. (Erratum 8: the paper's R here is the control weight, not the rotation R(theta).)

Backend choice
--------------
The backend is a parameter (``solver``); every installed qpsolvers backend works except
those in :data:`UNSUPPORTED_BACKENDS` (proxqp), which raise a ValueError saying why. The
default is ``daqp``, chosen by measurement with ``benchmarks/controller.py`` on this
project's 2-core machine (median wall time per controller step, constraint assembly
plus solve, and the largest constraint violation over S1 / S2):

=========  ==============  ==============  =================
backend    S1 median (ms)  S2 median (ms)  max violation
=========  ==============  ==============  =================
daqp       0.034           0.042           1.5e-10
quadprog   0.083           0.087           8.3e-12
piqp       0.131           0.155           1.7e-11
clarabel   1.38            1.39            1.9e-12
osqp       0.13            0.17            2.8e-14
proxqp     refused (see UNSUPPORTED_BACKENDS)
=========  ==============  ==============  =================

docs/speed.md keeps the full, current table for every installed backend.

Speed
-----
The QP is packed into arrays allocated once per controller (grown when a step brings more
rows than any before): the CLF rows are written in place, the CBF rows copied in with one
call each. With daqp the backend is called directly on those arrays
(``daqp.solve(H, f, A, bupper, blower, sense)``, the call qpsolvers' wrapper makes, so the
same solution bit for bit); any other backend goes through ``qpsolvers.solve_problem``,
which is imported on first use together with scipy.sparse. OSQP is called natively on a
rescaled copy of the same QP, with one warm-started workspace (:mod:`cbf_lab.osqp_native`;
the table's osqp row before that, through qpsolvers: 0.83 ms, 10.3 ms, 2.6e-07).
With daqp the whole step is one closure (:meth:`CLFCBFQP._daqp_solver`) over the buffers and
settings, bound when the controller is built (its parameters are fixed from then on): at
these sizes a numpy call costs about 0.3 us and an attribute lookup a tenth of that.
``benchmarks/speed.py`` measures the step against daqp alone on the same packed QPs.

Failure is never hidden: if the backend finds no solution, :class:`InfeasibleQPError`
(when a phase-1 linear program confirms that no u in the box meets every CBF row) or
:class:`SolverError` (otherwise) is raised, carrying the step, the state, the smallest h
and the backend's status. A returned solution that violates a constraint by more than
``feasibility_tol`` also raises :class:`SolverError`.
"""

from __future__ import annotations

import importlib.util
import math
import warnings
from ctypes import c_int
from dataclasses import dataclass
from typing import NoReturn

import numpy as np

from cbf_lab.barriers.cbf import CBFRows
from cbf_lab.barriers.clf import V_d, V_theta, distance_terms, heading_terms
from cbf_lab.dynamics import RobotModel, SingleIntegrator, Unicycle, uses_heading_clf
from cbf_lab.errors import InfeasibleQPError, SolverError
from cbf_lab.geometry.frames import cos_sin

#: Backends that want scipy.sparse matrices (a dense one makes qpsolvers warn).
SPARSE_BACKENDS = frozenset({"osqp", "clarabel", "highs", "scs", "ecos", "cvxopt", "mosek", "gurobi", "piqp_sparse"})

#: Settings that make each backend meet the constraints to about 1e-7 or better, and keep it quiet.
#: (osqp is called natively, :mod:`cbf_lab.osqp_native`, with its own OSQP_SETTINGS.)
BACKEND_OPTIONS: dict[str, dict] = {
    "proxqp": {"eps_abs": 1e-10, "eps_rel": 0.0},
    # The slack term p delta^2 makes the objective ~1e7, so the interior-point methods need
    # gap tolerances far below their defaults to land on the active-set solution.
    "clarabel": {"tol_feas": 1e-12, "tol_gap_abs": 1e-14, "tol_gap_rel": 1e-14},
    "piqp": {"eps_abs": 1e-13, "eps_rel": 1e-13},
}

DEFAULT_SOLVER = "daqp"

#: Installed backends that fail on this problem, with the reason (checked with the versions named).
UNSUPPORTED_BACKENDS: dict[str, str] = {
    "proxqp": (
        "proxsuite 0.8 reports the first QP of both paper scenarios as primal infeasible or stops at "
        "its iteration limit, although a phase-1 LP and five other backends show it is feasible "
        "(slack bounds, tolerances and row scaling were tried)"
    ),
}

#: The slacks are unbounded in eq. (24f); backends get this finite stand-in for infinity
#: (proxqp reports a box with inf entries as primal infeasible; daqp treats |b| >= 1e30 as inf).
SLACK_BOUND = 1e30


def available_solvers() -> list[str]:
    """The qpsolvers backends installed here that solve this controller's QPs, sorted by name.

    Installed backends listed in :data:`UNSUPPORTED_BACKENDS` are left out.
    """
    import qpsolvers  # imported on first use: it loads scipy.sparse and every backend

    return sorted(s for s in qpsolvers.available_solvers if s not in UNSUPPORTED_BACKENDS)


def _installed(solver: str) -> bool:
    """Whether qpsolvers can use ``solver`` here (daqp: whether daqp imports, without loading qpsolvers)."""
    if solver in ("daqp", "osqp"):
        return importlib.util.find_spec(solver) is not None
    import qpsolvers

    return solver in qpsolvers.available_solvers


@dataclass(slots=True)
class QPSolution:
    """One solve of eq. (24).

    Attributes
    ----------
    u : numpy.ndarray
        (m,) control.
    delta : numpy.ndarray
        (k,) CLF slacks (delta_d[, delta_theta]); k = 1 for the single integrator.
    V : numpy.ndarray
        (k,) CLF values (V_d[, V_theta]) at this state.
    max_violation : float
        Largest violation of any constraint (CBF, CLF or box) by the returned z.
    """

    u: np.ndarray
    delta: np.ndarray
    V: np.ndarray
    max_violation: float


class CLFCBFQP:
    """The controller of eq. (24) for one robot model and one parameter set.

    Parameters
    ----------
    model : RobotModel
        Robot dynamics; its ``u_max`` gives the box (24e).
    R : sequence of float
        (m,) diagonal of the control weight R in 1/2 u^T R u.
    slack_weight : float
        Diagonal entry p of the slack weight H = p I (Table I: 1000).
    gamma_d : float
        Class-K gain of V_d (Table I: 1.0), 1/s.
    gamma_theta : float
        Class-K gain of V_theta (Table I: 3.0), 1/s.
    alpha : float
        Class-K gain of every CBF (Table I: 1.0), 1/s.
    solver : str
        qpsolvers backend name (default ``"daqp"``; see the module docstring).
    heading_clf : bool or None
        Whether to include (24c). None: the model's ``heading_clf`` (for the paper's robots:
        only the unicycle; :func:`cbf_lab.dynamics.uses_heading_clf`).
    drop_degenerate_heading_row : bool
        The authors' setting: skip (24c) in a step where L_g V_theta is exactly 0.
    feasibility_tol : float
        Largest accepted constraint violation of a returned solution.
    solver_options : dict or None
        Extra keyword arguments for the backend (override :data:`BACKEND_OPTIONS`; for
        ``"osqp"``, OSQP settings that override :data:`cbf_lab.osqp_native.OSQP_SETTINGS`).
    """

    def __init__(
        self,
        model: RobotModel,
        R,
        slack_weight: float,
        gamma_d: float,
        gamma_theta: float,
        alpha: float,
        solver: str = DEFAULT_SOLVER,
        heading_clf: bool | None = None,
        drop_degenerate_heading_row: bool = False,
        feasibility_tol: float = 1e-6,
        solver_options: dict | None = None,
    ) -> None:
        if solver in UNSUPPORTED_BACKENDS:
            raise ValueError(
                f"QP backend {solver!r} is not supported: {UNSUPPORTED_BACKENDS[solver]}; "
                f"use one of {', '.join(available_solvers())}"
            )
        if not _installed(solver):
            raise ValueError(
                f"QP backend {solver!r} is not installed; installed backends: {', '.join(available_solvers())}"
            )
        R = np.asarray(R, dtype=float).reshape(-1)
        if R.shape != (model.m,) or np.any(R <= 0) or not np.all(np.isfinite(R)):
            raise ValueError(f"R must be {model.m} positive numbers (diagonal of the control weight), got {R!r}")
        for name, value in (("slack_weight", slack_weight), ("gamma_d", gamma_d), ("gamma_theta", gamma_theta), ("alpha", alpha)):
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")
        self.model = model
        self.solver = solver
        self.alpha = float(alpha)
        self.gamma_d = float(gamma_d)
        self.gamma_theta = float(gamma_theta)
        self.heading_clf = uses_heading_clf(model) if heading_clf is None else bool(heading_clf)
        self.drop_degenerate_heading_row = drop_degenerate_heading_row
        self.feasibility_tol = float(feasibility_tol)
        self.options = {**BACKEND_OPTIONS.get(solver, {}), **(solver_options or {})}
        m = model.m
        self.k = 2 if self.heading_clf else 1
        nz = m + self.k
        self.P = np.diag(np.concatenate((R, np.full(self.k, 2.0 * slack_weight))))
        big = SLACK_BOUND
        self.lb = np.concatenate((model.u_min_array, np.full(self.k, -big)))
        self.ub = np.concatenate((model.u_max_array, np.full(self.k, big)))
        self.q = np.zeros(nz)
        self._u_max_list = [float(v) for v in model.u_max_array]
        self._sparse = solver in SPARSE_BACKENDS
        self._P_solver = None  # built on the first qpsolvers call (scipy.sparse only if needed)
        self._daqp = None  # daqp.solve when daqp is the backend (imported here, not per step)
        if solver == "daqp":
            import daqp

            self._daqp = daqp.solve
        self._osqp = None
        self.osqp_answer = None  # the last native OSQP answer (attempts, iterations, status), for inspection
        if solver == "osqp":  # OSQP natively: one rescaled, warm-started workspace (cbf_lab/osqp_native.py)
            from cbf_lab.osqp_native import NativeOSQP

            self._osqp = NativeOSQP(R, slack_weight, self.k, model.u_min_array, model.u_max_array, settings=solver_options)
        if type(model) is Unicycle:  # written-out CLF rows for the paper's robots only (a subclass may differ)
            self._clf_kind = "unicycle"
        elif type(model) is SingleIntegrator and not self.heading_clf:
            self._clf_kind = "single_integrator"
        else:
            self._clf_kind = "general"
        # dV/dx of both CLFs (2, 3) and g(x) (3, 2) of the unicycle, refilled per step: L_g V is
        # then one matmul into a buffer, the product clf_rows takes (model.g(x) has these entries).
        self._dV = np.zeros((2, 3))
        self._gx = np.array(((0.0, 0.0), (0.0, 0.0), (0.0, 1.0)))
        self._LgV = np.empty((2, 2))
        self._slack_eye = -np.eye(self.k)  # the slack columns of the CLF rows
        self._n_z = m + self.k
        self._reserve(64)
        self._clf = self._make_clf()
        self._daqp_step = self._daqp_solver() if self._daqp is not None else None

    def _reserve(self, n_cbf: int) -> None:
        """Preallocate the packed QP for up to ``n_cbf`` CBF rows (grown, never shrunk).

        daqp's form: ``blower <= [z; A z] <= bupper`` with the box (24e)-(24f) as the first
        m + k entries, then the CLF rows (24b)-(24c), then the CBF rows (24d). The slack
        columns of the CBF rows stay zero; ``sense`` (all 0: inequalities) is never changed.
        """
        nz = self.P.shape[0]
        cap = self.k + n_cbf
        self._cap = n_cbf
        self._G = np.zeros((cap, nz))
        self._bupper = np.empty(nz + cap)
        self._bupper[:nz] = self.ub
        self._blower = np.full(nz + cap, -SLACK_BOUND)
        self._blower[:nz] = self.lb
        self._sense = np.zeros(nz + cap, dtype=c_int)
        self._residual = np.empty(cap)
        self._views: dict[tuple[int, int], tuple[np.ndarray, ...]] = {}
        self._nc_last = 0  # CLF rows written last (fresh zeros: nothing to clear)
        self._b_all = self._bupper[nz:]  # right-hand sides of the CLF and CBF rows

    def _views_for(self, nc: int, n_cbf: int) -> tuple[np.ndarray, ...]:
        """Views of the packed arrays for nc CLF rows and n_cbf CBF rows (made once per pair, then reused).

        Returns G (n, m+k), h (n,), the CBF block of G's control columns (n_cbf, m), the CBF
        block of h (n_cbf,), daqp's bupper, blower and sense (m+k+n,) and the residual buffer (n,).
        """
        views = self._views.get((nc, n_cbf))
        if views is None:
            nz, m, n = self.P.shape[0], self.model.m, nc + n_cbf
            G, h = self._G[:n], self._bupper[nz:nz + n]
            views = (G, h, G[nc:, :m], h[nc:], self._bupper[:nz + n], self._blower[:nz + n], self._sense[:nz + n],
                     self._residual[:n])
            self._views[(nc, n_cbf)] = views
        return views

    def clf_rows(self, x: np.ndarray, goal: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """CLF constraint rows (24b)-(24c) as G_clf z <= h_clf.

        Returns
        -------
        G : numpy.ndarray
            (k', m + k) rows (k' = k, or k - 1 when the heading row is dropped).
        h : numpy.ndarray
            (k',) right-hand sides.
        V : numpy.ndarray
            (k,) CLF values.
        """
        m = self.model.m
        Vd, LfVd, LgVd = V_d(self.model, x, goal)
        if not self.heading_clf:
            G = np.zeros((1, m + 1))
            G[0, :m] = LgVd
            G[0, m] = -1.0
            return G, np.array((-LfVd - self.gamma_d * Vd,)), np.array((Vd,))
        Vt, LfVt, LgVt = V_theta(self.model, x, goal)
        V = np.array((Vd, Vt))
        if self.drop_degenerate_heading_row and not LgVt.any():
            G = np.zeros((1, m + 2))
            G[0, :m] = LgVd
            G[0, m] = -1.0
            return G, np.array((-LfVd - self.gamma_d * Vd,)), V
        G = np.zeros((2, m + 2))
        G[0, :m] = LgVd
        G[1, :m] = LgVt
        G[0, m] = G[1, m + 1] = -1.0
        return G, np.array((-LfVd - self.gamma_d * Vd, -LfVt - self.gamma_theta * Vt)), V

    def _make_clf(self):
        """``clf(x, goal, G, b) -> (nc, V)``: the CLF rows (24b)-(24c) written into the first rows of G and b.

        The same numbers as :meth:`clf_rows` (bit for bit), without its temporaries, as a closure
        over the controller's constants and buffers. When a step has fewer CLF rows than the last
        (the authors' rule dropped (24c)), the rows that held them become CBF rows: their slack
        columns are cleared, or the first CBF row would keep the -1 of delta_theta and could be
        bought off with slack.

        For the paper's two robots V and dV/dx come straight from the scalar kernels
        :func:`~cbf_lab.barriers.clf.distance_terms` and ``heading_terms`` (eqs. 12-14), the
        one definition of the CLFs' math that :func:`~cbf_lab.barriers.clf.V_d` and ``V_theta``
        use too, without their arrays of dV/dx and g(x) per call; the unicycle's
        L_g V of both CLFs is one (2, 3) @ (3, 2) product with g(x), rounded as
        :meth:`clf_rows` rounds it (this matters: the authors' rule drops (24c) when
        L_g V_theta is exactly 0). Any other model goes through
        :func:`~cbf_lab.barriers.clf.V_d` / ``V_theta``. The slack columns of the CLF rows
        are written only when the number of CLF rows changes (or the buffers were regrown).
        """
        m, kind, gamma_d, gamma_theta = self.model.m, self._clf_kind, self.gamma_d, self.gamma_theta
        heading, drop = self.heading_clf, self.drop_degenerate_heading_row
        gx, dV, LgV_buf, slack_eye, matmul, array = self._gx, self._dV, self._LgV, self._slack_eye, np.matmul, np.array
        d_terms, h_terms = distance_terms, heading_terms  # the CLFs' math (cbf_lab.barriers.clf)

        def layout(G: np.ndarray, nc: int) -> None:
            """The slack columns of the first rows for nc CLF rows (rows after them hold CBF rows: 0)."""
            last = self._nc_last
            if nc != last:
                G[:max(nc, last), m:] = 0.0
                if nc == 1:
                    G[0, m] = -1.0
                else:
                    G[:nc, m:] = slack_eye  # row 0 takes delta_d, row 1 delta_theta
                self._nc_last = nc

        def clf(x: np.ndarray, goal: np.ndarray, G: np.ndarray, b: np.ndarray) -> tuple[int, np.ndarray]:
            if kind == "general":
                G_clf, h_clf, V = self.clf_rows(x, goal)
                nc = G_clf.shape[0]
                if nc < self._nc_last:
                    G[nc:self._nc_last, m:] = 0.0
                G[:nc] = G_clf
                b[:nc] = h_clf
                self._nc_last = nc
                return nc, V
            if kind == "unicycle":
                x0, x1, theta = x.tolist()
            else:
                x0, x1 = x.tolist()
            g0, g1 = goal[:2].tolist()
            Vd, dVd_dx, dVd_dy = d_terms(x0, x1, g0, g1)  # eq. (12)
            b[0] = -gamma_d * Vd
            if kind == "single_integrator":
                layout(G, 1)
                row = G[0]
                row[0], row[1] = dVd_dx, dVd_dy
                return 1, array((Vd,))
            c, s = cos_sin(theta)
            gx[0, 0], gx[1, 0] = c, s  # g(x) of eq. (2)
            dV[0, 0], dV[0, 1] = dVd_dx, dVd_dy
            if not heading:
                layout(G, 1)
                row = G[0]
                row[0], row[1] = matmul(dV[0], gx).tolist()  # (3,) @ (3, 2), as clf_rows
                return 1, array((Vd,))
            # eq. (13) corrected (errata 2-3); x_d - x passed as -(x - x_d), as the rows were
            # written before the kernels: the same bits, to the sign of a zero
            Vt, dV[1, 0], dV[1, 1], dV[1, 2] = h_terms(c, s, -(x0 - g0), -(x1 - g1))
            # L_g V = dV/dx g(x) for both CLFs in one product, rounded as clf_rows rounds it.
            LgV = np.dot(dV, gx, out=LgV_buf)  # BLAS gemm, as matmul (np.dot is the cheaper call)
            if drop:
                (Ld0, Ld1), (Lg0, Lg1) = LgV.tolist()
                if Lg0 == 0.0 and Lg1 == 0.0:
                    layout(G, 1)
                    row = G[0]
                    row[0], row[1] = Ld0, Ld1
                    return 1, array((Vd, Vt))
            layout(G, 2)
            G[:2, :m] = LgV
            b[1] = -gamma_theta * Vt
            return 2, array((Vd, Vt))

        return clf

    def _pack(self, x: np.ndarray, goal: np.ndarray, rows: CBFRows) -> tuple[int, np.ndarray, tuple[np.ndarray, ...]]:
        """Write eq. (24)'s rows into the preallocated arrays: (number of CLF rows, V, :meth:`_views_for`'s views)."""
        n_cbf = rows.h.shape[0]
        if n_cbf > self._cap:
            self._reserve(2 * n_cbf)
        nc, V = self._clf(x, goal, self._G, self._b_all)
        views = self._views_for(nc, n_cbf)
        G_cbf, h_cbf = views[2], views[3]
        # (24d): -L_g h u <= L_f h + dh/dt + alpha h
        np.negative(rows.Lgh, out=G_cbf)
        np.multiply(rows.h, self.alpha, out=h_cbf)
        h_cbf += rows.Lfh
        h_cbf += rows.dh_dt
        return nc, V, views

    def qp(self, x: np.ndarray, goal: np.ndarray, rows: CBFRows) -> tuple[np.ndarray, ...]:
        """Eq. (24) at state x in qpsolvers' form, exactly as :meth:`solve` packs it (copies).

        Returns
        -------
        tuple of numpy.ndarray
            P (m+k, m+k), q (m+k,), G (k'+N, m+k), h (k'+N,), lb (m+k,), ub (m+k,) for
            1/2 z^T P z + q^T z, G z <= h, lb <= z <= ub with z = (u, delta); the slacks'
            bounds are +-:data:`SLACK_BOUND`.
        """
        _, _, (G, h, *_) = self._pack(x, goal, rows)
        return self.P.copy(), self.q.copy(), G.copy(), h.copy(), self.lb.copy(), self.ub.copy()

    def _daqp_solver(self):
        """:meth:`solve` for the daqp backend as one closure over what it needs (no per-step attribute lookups).

        The same packing and checks as the general path of :meth:`solve`, in the same order (so
        the same solution bit for bit). The controller's settings are read here, once: they are
        fixed when the controller is built.
        """
        P, q, daqp_solve, options = self.P, self.q, self._daqp, self.options
        alpha, m, nz, tol = self.alpha, self.model.m, self._n_z, self.feasibility_tol
        u_max = self._u_max_list
        clf, views_for = self._clf, self._views_for
        negative, multiply, add, dot, subtract = np.negative, np.multiply, np.add, np.dot, np.subtract
        isfinite = math.isfinite

        def solve(x: np.ndarray, goal: np.ndarray, rows: CBFRows, step: int = -1) -> QPSolution:
            n_cbf = rows.h.shape[0]
            if n_cbf > self._cap:
                self._reserve(2 * n_cbf)
            nc, V = clf(x, goal, self._G, self._b_all)
            views = self._views.get((nc, n_cbf))
            G, h, G_cbf, h_cbf, bupper, blower, sense, residual = views or views_for(nc, n_cbf)
            # (24d): -L_g h u <= L_f h + dh/dt + alpha h
            negative(rows.Lgh, out=G_cbf)
            multiply(rows.h, alpha, out=h_cbf)
            add(h_cbf, rows.Lfh, out=h_cbf)
            add(h_cbf, rows.dh_dt, out=h_cbf)
            if options:
                z, _, exitflag, _ = daqp_solve(P, q, G, bupper, blower, sense, **options)
            else:
                z, _, exitflag, _ = daqp_solve(P, q, G, bupper, blower, sense)
            zl = z.tolist()
            if exitflag <= 0 or not all(map(isfinite, zl)):
                self._raise_failure(x, rows, G_cbf.copy(), h_cbf.copy(), step,
                                    f"backend 'daqp': found=False; exitflag {exitflag}")
            # Largest violation of any row: the inequalities G z <= h and the input box (24e).
            dot(G, z, out=residual)
            subtract(residual, h, out=residual)
            violation = float(residual.max()) if n_cbf + nc else 0.0
            for i in range(m):
                violation = max(violation, abs(zl[i]) - u_max[i])
            violation = max(violation, 0.0)
            if violation > tol:
                self._raise_failure(x, rows, G_cbf.copy(), h_cbf.copy(), step, "backend 'daqp'",
                                    f"backend 'daqp' returned a point violating a constraint by {violation:.3g} "
                                    f"(> feasibility_tol {tol:g})")
            return QPSolution(z[:m], z[m:], V, violation)

        return solve

    def solve(self, x: np.ndarray, goal: np.ndarray, rows: CBFRows, step: int = -1) -> QPSolution:
        """Solve eq. (24) at state x.

        The QP is packed into arrays allocated once (grown when a step has more rows than
        any before). With daqp, the backend is called directly on them
        (``daqp.solve(H, f, A, bupper, blower, sense)``, the call qpsolvers makes, without
        qpsolvers' per-step Problem and copies); every other backend goes through
        ``qpsolvers.solve_problem``.

        Parameters
        ----------
        x : numpy.ndarray
            (n,) robot state.
        goal : numpy.ndarray
            (2,) or (3,) goal (x_d, y_d[, theta_d]).
        rows : CBFRows
            CBF rows of every collision point at this step.
        step : int
            Simulation step, only for error messages.

        Returns
        -------
        QPSolution

        Raises
        ------
        InfeasibleQPError
            No u in the input box satisfies every CBF row.
        SolverError
            The backend failed for another reason, or returned a point that violates a
            constraint by more than ``feasibility_tol``.
        """
        if self._daqp_step is not None:
            return self._daqp_step(x, goal, rows, step)
        m = self.model.m
        nc, V, (G, h, _, _, _, _, _, residual) = self._pack(x, goal, rows)
        if self._osqp is not None:
            z = self._solve_osqp(x, rows, G, h, nc, step)
            caught, solution = [], None
        else:
            z, solution, caught = self._solve_qpsolvers(x, rows, G, h, nc, step)
        zl = z.tolist()
        # Largest violation of any row: the inequalities G z <= h and the input box (24e).
        np.dot(G, z, out=residual)
        residual -= h
        violation = float(residual.max()) if residual.shape[0] else 0.0
        for i in range(m):
            violation = max(violation, abs(zl[i]) - self._u_max_list[i])
        violation = max(violation, 0.0)
        if violation > self.feasibility_tol:
            if self._osqp is not None:
                status = f"backend 'osqp': {self.osqp_answer.status}"
            else:
                status = _status(self.solver, solution, caught)
            self._raise_failure(x, rows, G[nc:, :m].copy(), h[nc:].copy(), step, status,
                                f"backend {self.solver!r} returned a point violating a constraint by {violation:.3g} "
                                f"(> feasibility_tol {self.feasibility_tol:g})")
        return QPSolution(z[:m], z[m:], V, violation)

    def _solve_osqp(self, x, rows: CBFRows, G: np.ndarray, h: np.ndarray, nc: int, step: int) -> np.ndarray:
        """OSQP natively (:class:`~cbf_lab.osqp_native.NativeOSQP`); an unverified point goes on to the violation check."""
        answer = self._osqp.solve(G, h, nc)
        self.osqp_answer = answer
        if answer.z is None:
            m = self.model.m
            self._raise_failure(x, rows, G[nc:, :m].copy(), h[nc:].copy(), step, f"backend 'osqp': {answer.status}")
        return answer.z

    def _solve_qpsolvers(self, x, rows: CBFRows, G: np.ndarray, h: np.ndarray, nc: int, step: int):
        """Any other backend through ``qpsolvers.solve_problem`` (fresh copies: backends may keep them)."""
        import qpsolvers

        m = self.model.m
        if self._P_solver is None:
            if self._sparse:
                from scipy import sparse

                self._P_solver = sparse.csc_matrix(self.P)
            else:
                self._P_solver = self.P
        G = G.copy()
        h = h.copy()
        if self._sparse:
            from scipy import sparse

            G_solver = sparse.csc_matrix(G)
        else:
            G_solver = G
        problem = qpsolvers.Problem(self._P_solver, self.q, G_solver, h, lb=self.lb, ub=self.ub)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            solution = qpsolvers.solve_problem(problem, solver=self.solver, **self.options)
        found = solution.found or _inaccurate_but_usable(solution)
        if not found or solution.x is None or not np.isfinite(solution.x).all():
            status = _status(self.solver, solution, caught)
            self._raise_failure(x, rows, G[nc:, :m], h[nc:], step, status)
        return solution.x, solution, caught

    def _raise_failure(self, x, rows: CBFRows, A_u: np.ndarray, b: np.ndarray, step: int, status: str,
                       problem: str | None = None) -> NoReturn:
        """Tell an infeasible QP from a solver failure with :func:`phase1_margin`, then raise.

        Parameters
        ----------
        A_u, b : numpy.ndarray
            The CBF rows as A_u u <= b.
        status : str
            What the backend reported.
        problem : str or None
            The failure when the QP is feasible (default: the backend found no solution).

        Raises
        ------
        InfeasibleQPError
            When no u in the input box meets every CBF row (whatever the backend did).
        SolverError
            Otherwise: the QP is feasible, or the phase-1 LP could not tell.
        """
        margin = phase1_margin(A_u, b, self.model.u_min_array, self.model.u_max_array)
        if margin < -1e-9:
            raise InfeasibleQPError(
                f"the CLF-CBF-QP is infeasible: no control in the input box satisfies all {len(rows)} CBF rows "
                f"(best achievable worst-row margin {margin:.3g} m/s; try a larger alpha, larger input bounds, "
                f"a smaller margin, or check that the robot does not start inside an obstacle)",
                step=step, state=x, min_h=_min(rows.h), status=status,
            )
        if problem is None and math.isnan(margin):
            problem = (f"backend {self.solver!r} found no solution, and the phase-1 LP could not tell whether "
                       f"the problem is feasible (the CBF rows hold numbers it cannot handle); try another backend")
        elif problem is None:
            problem = (f"backend {self.solver!r} found no solution although the problem is feasible "
                       f"(phase-1 margin {margin:.3g}); try another backend")
        raise SolverError(problem, step=step, state=x, min_h=_min(rows.h), status=status)


def phase1_margin(A_u: np.ndarray, b: np.ndarray, u_min: np.ndarray, u_max: np.ndarray) -> float:
    """Largest t such that some u in [u_min, u_max] has A_u u + t <= b for every row.

    The CLF rows always hold with a large enough slack, so the QP of eq. (24) is feasible
    exactly when this margin is >= 0 for the CBF rows alone.

    The margin is at most that of the worst single row, ``min_i (b_i - min_u A_i u)`` (the
    minimum over the box in closed form). When the LP cannot answer (HiGHS reads numbers of
    1e20 and more as infinite, so a huge ``margin`` parameter, h of -1e20 m, made it fail) and
    that bound is negative, the bound is returned: the QP is infeasible whatever the LP says.

    Parameters
    ----------
    A_u : numpy.ndarray
        (N, m) CBF rows in the form A_u u <= b, i.e. A_u = -L_g h.
    b : numpy.ndarray
        (N,) right-hand sides L_f h + dh/dt + alpha h.
    u_min, u_max : numpy.ndarray
        (m,) input box.

    Returns
    -------
    float
        The margin (inf when there are no rows); NaN when the LP failed and no single row
        shows the QP infeasible.
    """
    from scipy.optimize import linprog

    if A_u.shape[0] == 0:
        return float("inf")
    with np.errstate(invalid="ignore", over="ignore"):
        row_bound = float(np.min(b - np.minimum(A_u * u_min, A_u * u_max).sum(axis=1)))
    m = A_u.shape[1]
    c = np.zeros(m + 1)
    c[-1] = -1.0
    A = np.hstack((A_u, np.ones((A_u.shape[0], 1))))
    bounds = [(lo, hi) for lo, hi in zip(u_min, u_max)] + [(None, 1e6)]
    if np.all(np.isfinite(A)) and np.all(np.isfinite(b)):
        res = linprog(c, A_ub=A, b_ub=b, bounds=bounds, method="highs")
        if res.status == 0:
            return float(-res.fun)
    return row_bound if row_bound < 0 else float("nan")


def _inaccurate_but_usable(solution) -> bool:
    """OSQP's "solved inaccurate": keep the point, the violation check below decides."""
    info = (getattr(solution, "extras", None) or {}).get("info")
    return info is not None and getattr(info, "status", "") == "solved inaccurate"


def _min(h: np.ndarray) -> float:
    return float(np.min(h)) if h.size else float("inf")


def _status(solver: str, solution, caught) -> str:
    parts = [f"backend {solver!r}: found={solution.found}"]
    info = (getattr(solution, "extras", None) or {}).get("info")
    if info is not None and hasattr(info, "status"):
        parts.append(f"status {info.status!r}")
    parts.extend(str(w.message) for w in caught)
    return "; ".join(parts)
