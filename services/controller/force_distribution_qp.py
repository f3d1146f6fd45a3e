"""Force-distribution QP (Eq. 11): toe/heel ground reaction forces for a desired CoM wrench.

Decision variable f (12): the world-frame force [fx, fy, fz] on the robot at each contact
point, in CONTACT_POINTS order (left toe, left heel, right toe, right heel).

    min_f  w1 || W (G f - F_d) ||^2 + w2 || f - f0 ||^2                          # Eq. 11
    s.t.   | T f | <= tau_m        motor torque-speed limits, T = -J_MJ^T J^T (per leg)
           | f_x |, | f_y | <= mu f_z   friction pyramid
           0 <= f_z <= f_ub          no pull; a swing point's box is [0, 0], so its
                                     friction rows force f_x = f_y = 0 as well (a point
                                     being unloaded or loaded gets a ramped f_ub)

``NativeForceQP`` states f_z >= 0 through the pyramid: the two f_x rows add up to
-2 mu f_z <= 0, so explicit f_z >= 0 rows (mu > 0) would only make the solve ~13 % longer.

G is the 6x12 wrench map of Eq. 9 ([I; hat(r_i)] per point, r_i from the CoM to the point).
The paper writes the motor map as J_MJ^T J_JT^T R_BW f with a body-frame Jacobian; with the
world-frame contact Jacobian J = R J_body this is the same product, J_body^T R^T f = J^T f.
The minus sign: a stance leg produces the ground force f on the robot with joint torques
tau = -J^T f (statics of M qdd + h = S^T tau + J_c^T f); Eq. 12 uses the same T.

Two solvers of the same problem:
- ``NativeForceQP``: Clarabel's native API. P, q, A, b are assembled in numpy with a fixed
  CSC sparsity (every structurally possible entry kept, zeros included), the solver is built
  once and each tick only the values change through ``solver.update`` (presolve and chordal
  decomposition off so that in-place updates are allowed).
- ``CvxpyForceQP``: CVXPY with Parameters (DPP), solved by Clarabel through CVXPY: the
  readable specification and the test oracle.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import clarabel
import numpy as np
import scipy.sparse as sp

N_POINTS = 4
N_VARS = 3 * N_POINTS
N_MOTORS = 10
POINT_LEG = (0, 0, 1, 1)  # leg of each contact point (LEFT, LEFT, RIGHT, RIGHT)


@dataclass
class QPProblem:
    """One tick's data of Eq. 11 (all world frame)."""

    r: np.ndarray  # (4, 3) CoM -> contact point vectors
    wrench_desired: np.ndarray  # (6,) F_d = [F, tau] about the CoM
    T: np.ndarray  # (10, 12) motor torques per unit contact force (block diagonal per leg)
    motor_limit: np.ndarray  # (10,) |tau_m| bound per motor
    fz_ub: np.ndarray  # (4,) upper bound on each point's f_z; 0 = swing point (forces zero)
    f0: np.ndarray  # (12,) previous solution (solution filter)
    weights: np.ndarray | None = None  # (6,) per-axis wrench weights; None = the solver's
    G: np.ndarray | None = None  # (6, 12) wrench_map(r) if the caller has built it already


@dataclass
class QPResult:
    f: np.ndarray  # (12,)
    ok: bool
    status: str
    iterations: int
    solve_time: float  # s, wall time measured around the solver call


def _wrench_map_pattern() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Where G's entries sit: flat indices of the identity entries, and of the hat(r_i)
    entries with the flat index into r (4, 3) each one copies and its sign."""
    one, hat, src, sign = [], [], [], []
    for i in range(N_POINTS):
        c = 3 * i
        x, y, z = c, c + 1, c + 2  # flat indices of r[i]
        one += [c, N_VARS + c + 1, 2 * N_VARS + c + 2]
        # hat(r) = [[0, -z, y], [z, 0, -x], [-y, x, 0]]
        for row, col, comp, sg in (
            (3, c + 1, z, -1.0),
            (3, c + 2, y, 1.0),
            (4, c, z, 1.0),
            (4, c + 2, x, -1.0),
            (5, c, y, -1.0),
            (5, c + 1, x, 1.0),
        ):
            hat.append(row * N_VARS + col)
            src.append(comp)
            sign.append(sg)
    return np.array(one), np.array(hat), np.array(src), np.array(sign)


_G_ONE, _G_HAT, _G_HAT_SRC, _G_HAT_SIGN = _wrench_map_pattern()


def wrench_map(r: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """G (6x12) of Eq. 9: net wrench about the CoM from the point forces."""  # Eq. 9
    G = np.zeros((6, N_VARS)) if out is None else out
    G.put(_G_ONE, 1.0)
    G.put(_G_HAT, r.take(_G_HAT_SRC) * _G_HAT_SIGN)  # [I; hat(r_i)] per point
    return G


def motor_map(J_points: np.ndarray, J_MJ: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """T (10x12): motor torques from point forces, T = -J_MJ^T J^T (per leg, block diagonal).

    J_points: (4, 3, 5) world-frame translational Jacobian of each contact point with respect
    to its own leg's 5 joint velocities. J_MJ: (10, 10) motor velocity -> joint velocity
    (block diagonal: the transmission couples joints of one leg only).
    """
    J_legs = J_points.reshape(2, 6, 5)  # per leg the rows of [J_toe; J_heel]
    JT = np.zeros((N_MOTORS, N_VARS))  # J^T: joint torques per unit point force
    JT[0:5, 0:6] = J_legs[0].T
    JT[5:10, 6:12] = J_legs[1].T
    return np.dot(-J_MJ.T, JT, out=out)


class MotorMap:
    """``motor_map`` bound to one J_points buffer that is updated in place every tick.

    Keeps J^T (block diagonal, the zero blocks written once) and the negated transmission,
    so a tick costs two block copies and one product; the same operands as motor_map, so
    the same bits. J^T is public: Eq. 12 maps the same forces to joint torques with it.
    """

    def __init__(self, J_points: np.ndarray, J_MJ: np.ndarray) -> None:
        J_legs = J_points.reshape(2, 6, 5)  # per leg the rows of [J_toe; J_heel]
        if not np.shares_memory(J_legs, J_points):
            raise ValueError("J_points must be C-contiguous: the map keeps a view of it")
        self.JT = np.zeros((N_MOTORS, N_VARS))  # J^T: joint torques per unit point force
        self.T = np.zeros((N_MOTORS, N_VARS))
        self._blocks = [(self.JT[0:5, 0:6], J_legs[0].T), (self.JT[5:10, 6:12], J_legs[1].T)]
        self._neg_J_MJ_T = -np.asarray(J_MJ).T

    def update(self) -> np.ndarray:
        """T (10x12) for the current J_points; J^T is updated too."""
        for block, J_leg_T in self._blocks:
            block[...] = J_leg_T
        return np.dot(self._neg_J_MJ_T, self.JT, out=self.T)


def _constraint_rows(mu: float) -> tuple[np.ndarray, int, int, int]:
    """Dense A template of the inequality system A f <= b (motor rows filled per tick).

    Rows: 0..9 +T f <= lim, 10..19 -T f <= lim, then per point 4 friction rows, then per
    point f_z <= f_ub (f_z >= 0 follows from the friction rows: see the module docstring).
    """
    if not mu > 0.0:
        raise ValueError(f"qp.mu must be > 0 (the friction pyramid bounds f_z >= 0), got {mu}")
    n_rows = 2 * N_MOTORS + 4 * N_POINTS + N_POINTS
    A = np.zeros((n_rows, N_VARS))
    fr0 = 2 * N_MOTORS
    for i in range(N_POINTS):
        c = 3 * i
        r = fr0 + 4 * i
        A[r, c], A[r, c + 2] = 1.0, -mu
        A[r + 1, c], A[r + 1, c + 2] = -1.0, -mu
        A[r + 2, c + 1], A[r + 2, c + 2] = 1.0, -mu
        A[r + 3, c + 1], A[r + 3, c + 2] = -1.0, -mu
    fz0 = fr0 + 4 * N_POINTS
    for i in range(N_POINTS):
        A[fz0 + i, 3 * i + 2] = 1.0
    return A, n_rows, fr0, fz0


class NativeForceQP:
    """Eq. 11 on Clarabel's native API, built once, data updated in place each tick."""

    def __init__(
        self,
        w_wrench: float,
        w_du: float,
        mu: float,
        fz_max: float,
        axis_weights=(1.0,) * 6,
        max_iter: int = 50,
        tol: float = 1e-7,
    ) -> None:
        self.w1 = float(w_wrench)
        self.w2 = float(w_du)
        self.fz_max = float(fz_max)
        self.W = np.asarray(axis_weights, dtype=float)
        self._A_dense, self.n_rows, self._fr0, self._fz0 = _constraint_rows(mu)
        # Motor rows may touch every force of their own leg (fixed structural pattern).
        mask = self._A_dense != 0.0
        for leg in (0, 1):
            mask[5 * leg : 5 * leg + 5, 6 * leg : 6 * leg + 6] = True
            mask[N_MOTORS + 5 * leg : N_MOTORS + 5 * leg + 5, 6 * leg : 6 * leg + 6] = True
        self._A_rows, self._A_cols, A_csc = _csc_pattern(mask)
        P_mask = np.triu(np.ones((N_VARS, N_VARS), dtype=bool))
        self._P_rows, self._P_cols, P_csc = _csc_pattern(P_mask)
        self._G = np.zeros((6, N_VARS))
        self._b = np.zeros(self.n_rows)
        self._q = np.zeros(N_VARS)
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        settings.presolve_enable = False  # keeps every row, so data updates stay allowed
        settings.chordal_decomposition_enable = False
        settings.max_iter = int(max_iter)
        settings.tol_gap_abs = settings.tol_gap_rel = float(tol)
        settings.tol_feas = float(tol)
        # Clarabel equilibrates once, on the instance it is built with; the neutral instance
        # below has unit-norm rows and columns (mu <= 1), so the scaling would be the identity
        # and would only cost a rescale per update: off (same iterates, same solution).
        settings.equilibrate_enable = mu > 1.0
        # Refinement of each KKT solve: on 1800 recorded problems (stepping and walking) it
        # moved no force by more than 3e-6 N, left every iteration count as it was, and took
        # 18 % of the solve time. Off.
        settings.iterative_refinement_enable = False
        self.settings = settings
        cones = [clarabel.NonnegativeConeT(self.n_rows)]
        # Build with a neutral feasible instance, then only update values.
        P_csc.data[:] = 1.0 * (self._P_rows == self._P_cols)
        A_csc.data[:] = self._A_dense[self._A_rows, self._A_cols]
        self._solver = clarabel.DefaultSolver(P_csc, self._q, A_csc, self._b, cones, settings)
        if not self._solver.is_data_update_allowed():
            raise RuntimeError("clarabel refuses in-place data updates with these settings")
        # CSC data order as flat indices into the dense 12x12 H and 40x12 A
        self._P_flat = self._P_rows * N_VARS + self._P_cols
        self._A_flat = self._A_rows * N_VARS + self._A_cols
        self._H = np.zeros((N_VARS, N_VARS))
        self._H_diag = self._H.reshape(-1)[:: N_VARS + 1]  # a view of H's diagonal
        self._Gw = np.zeros((6, N_VARS))
        self._2w1, self._2w2 = 2.0 * self.w1, 2.0 * self.w2
        self._b_friction = [0.0] * (self._fz0 - self._fr0)
        self._A_data = A_csc.data.copy()
        self._A_full = self._A_dense.copy()
        self._A_plus = self._A_full[:N_MOTORS]  # +T f <= lim
        self._A_minus = self._A_full[N_MOTORS : 2 * N_MOTORS]  # -T f <= lim

    def solve(self, prob: QPProblem) -> QPResult:
        G = wrench_map(prob.r, self._G) if prob.G is None else prob.G
        W = self.W if prob.weights is None else prob.weights
        Gw = np.multiply(G, W[:, None], out=self._Gw)
        # Eq. 11 as 1/2 f'Pf + q'f: P = 2(w1 G'WG + w2 I), q = -2(w1 G'W F_d + w2 f0)
        H = np.dot(Gw.T, G, out=self._H)
        H *= self._2w1
        self._H_diag += self._2w2
        # q per entry in floats, with the same roundings as the ufuncs: (G'W F_d)_i (-2 w1),
        # minus (2 w2) f0_i
        gwf = np.dot(Gw.T, prob.wrench_desired).tolist()
        c_wrench, c_du = -self._2w1, self._2w2
        q_data = [g * c_wrench - c_du * f0 for g, f0 in zip(gwf, prob.f0.tolist(), strict=True)]
        T = prob.T
        np.copyto(self._A_plus, T)
        np.negative(T, out=self._A_minus)
        self._A_data = self._A_full.take(self._A_flat)
        # b in row order: +-T f <= lim, friction rows <= 0, then per point f_z <= f_ub
        lim = np.maximum(prob.motor_limit, 0.0).tolist()
        b_data = lim + lim + self._b_friction + np.minimum(prob.fz_ub, self.fz_max).tolist()
        # lists: the binding reads a list much faster than a numpy array (same values)
        P_data, A_data = H.take(self._P_flat).tolist(), self._A_data.tolist()
        solver = self._solver
        t0 = time.perf_counter()
        solver.update(P=P_data, q=q_data, A=A_data, b=b_data)
        sol = solver.solve()
        dt = time.perf_counter() - t0
        status = str(sol.status)
        ok = status == "Solved" or status == "AlmostSolved"
        x = sol.x  # a list
        f = np.array(x, dtype=float)
        if ok and not (math.isfinite(sum(x)) or np.isfinite(f).all()):  # finite sum: all finite
            ok = False
        return QPResult(f=f, ok=ok, status=status, iterations=sol.iterations, solve_time=dt)


def _csc_pattern(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, sp.csc_matrix]:
    """Row/col index of every kept entry in CSC order, and a CSC matrix with that pattern."""
    cols, rows = np.nonzero(mask.T)  # column-major order = CSC data order
    n_rows, n_cols = mask.shape
    mat = sp.csc_matrix((np.ones(len(rows)), (rows, cols)), shape=(n_rows, n_cols))
    mat.sort_indices()
    assert mat.nnz == len(rows)
    return rows, cols, mat


class CvxpyForceQP:
    """Eq. 11 in CVXPY with Parameters (DPP): the readable specification and the oracle."""

    def __init__(
        self,
        w_wrench: float,
        w_du: float,
        mu: float,
        fz_max: float,
        axis_weights=(1.0,) * 6,
        max_iter: int = 50,
        tol: float = 1e-7,
    ) -> None:
        import cvxpy as cp  # only this path needs the modelling layer

        self._cp = cp
        self.W = np.asarray(axis_weights, dtype=float)
        self.Gw = cp.Parameter((6, N_VARS), name="G_weighted")
        self.Fw = cp.Parameter(6, name="F_d_weighted")
        self.T = cp.Parameter((N_MOTORS, N_VARS), name="T")
        self.lim = cp.Parameter(N_MOTORS, nonneg=True, name="tau_m")
        self.fz_ub = cp.Parameter(N_POINTS, nonneg=True, name="fz_max_active")
        self.f0 = cp.Parameter(N_VARS, name="f0")
        f = cp.Variable(N_VARS, name="f")
        fx, fy, fz = f[0::3], f[1::3], f[2::3]
        # Eq. 11
        cost = w_wrench * cp.sum_squares(self.Gw @ f - self.Fw) + w_du * cp.sum_squares(f - self.f0)
        cons = [
            cp.abs(self.T @ f) <= self.lim,  # motor limits
            cp.abs(fx) <= mu * fz,  # friction pyramid
            cp.abs(fy) <= mu * fz,
            fz >= 0,  # no pull
            fz <= self.fz_ub,  # swing points: [0, 0]
        ]
        self.f = f
        self.problem = cp.Problem(cp.Minimize(cost), cons)
        assert self.problem.is_dpp()
        self.fz_max = float(fz_max)
        self._solver_opts = {
            "max_iter": int(max_iter),
            "tol_gap_abs": tol,
            "tol_gap_rel": tol,
            "tol_feas": tol,
        }

    def solve(self, prob: QPProblem) -> QPResult:
        cp = self._cp
        G = wrench_map(prob.r)
        sw = np.sqrt(self.W if prob.weights is None else prob.weights)
        self.Gw.value = G * sw[:, None]
        self.Fw.value = prob.wrench_desired * sw
        self.T.value = prob.T
        self.lim.value = np.maximum(prob.motor_limit, 0.0)
        self.fz_ub.value = np.clip(prob.fz_ub, 0.0, self.fz_max)
        self.f0.value = prob.f0
        t0 = time.perf_counter()
        try:
            self.problem.solve(solver=cp.CLARABEL, warm_start=False, **self._solver_opts)
        except cp.error.SolverError as exc:
            return QPResult(np.zeros(N_VARS), False, f"error: {exc}", 0, time.perf_counter() - t0)
        dt = time.perf_counter() - t0
        status = str(self.problem.status)
        ok = status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) and self.f.value is not None
        f = np.asarray(self.f.value, dtype=float) if self.f.value is not None else np.zeros(N_VARS)
        stats = self.problem.solver_stats
        iters = int(stats.num_iters) if stats is not None and stats.num_iters is not None else 0
        return QPResult(f=f, ok=ok, status=status, iterations=iters, solve_time=dt)


def make_qp(solver: str, **kw) -> NativeForceQP | CvxpyForceQP:
    """The QP selected in config (``qp.solver``)."""
    if solver == "clarabel":
        return NativeForceQP(**kw)
    if solver == "cvxpy":
        return CvxpyForceQP(**kw)
    raise ValueError(f"qp.solver: unknown solver {solver!r} (allowed: clarabel, cvxpy)")
