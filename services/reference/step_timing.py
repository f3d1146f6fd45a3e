"""Adaptive step timing: fit the current swing's foot height to Eq. 14, during the swing.

Model (Eq. 14 with the swing's own start time t0 unknown, since the phase detector sees
the lift-off only once the foot passes 7 mm):

    z(t) = z0 + z_cl / 2 * (1 - cos(2 pi (t - t0) / T)),   t measured from detection,

with z0 the ground height, parameters p = (t0, T, z_cl). Damped least squares
(Levenberg-Marquardt, Marquardt's diagonal scaling) plus a weak prior toward the last
step's T and z_cl, warm started from the previous refit; a few iterations every
``refit_every`` ticks keep the 1 kHz budget (see bench/bench_reference.py). The sample
buffer is preallocated; a refit works on views of it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

TWO_PI = 2.0 * math.pi


@dataclass
class SwingFit:
    t0: float  # start of the Eq. 14 swing, relative to the SSP detection [s]
    t_ssp: float  # Eq. 14 period T_SSP [s]
    z_cl: float  # Eq. 14 clearance [m]
    rms: float  # residual RMS [m]
    n: int  # samples used


def swing_z_start(z_detect: float, t_ssp: float, z_cl: float) -> float:
    """t0 such that an Eq. 14 swing is at height ``z_detect`` at t = 0 (rising)."""
    c = 1.0 - 2.0 * z_detect / z_cl
    return -math.acos(min(max(c, -1.0), 1.0)) / TWO_PI * t_ssp


def _solve_marquardt(
    JtJ: list[list[float]], g: list[float], lam: float
) -> tuple[float, float, float] | None:
    """The LM step s: (J^T J + lam diag(diag(J^T J) + 1e-12)) s = -g; None if singular.

    The 3x3 system is symmetric: Cramer's rule on its cofactors. Its condition number
    stays below 1e5 on walking data (4e4 at most in bench/bench_reference.py's gait), so
    this is as accurate as numpy's LU solve, without numpy's per-call cost.
    """
    (a, d, e), (_, b, f), (_, _, c) = JtJ
    a += lam * (a + 1e-12)
    b += lam * (b + 1e-12)
    c += lam * (c + 1e-12)
    c00 = b * c - f * f
    c01 = e * f - d * c
    c02 = d * f - b * e
    det = a * c00 + d * c01 + e * c02
    if det == 0.0:
        return None
    c11 = a * c - e * e
    c12 = d * e - a * f
    c22 = a * b - d * d
    r0, r1, r2 = -g[0] / det, -g[1] / det, -g[2] / det
    return (
        c00 * r0 + c01 * r1 + c02 * r2,
        c01 * r0 + c11 * r1 + c12 * r2,
        c02 * r0 + c12 * r1 + c22 * r2,
    )


def _dot3(u: list[float] | tuple[float, ...], v: tuple[float, float, float]) -> float:
    return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]


def _quad3(M: list[list[float]], v: tuple[float, float, float]) -> float:
    """v^T M v for a symmetric 3x3 M."""
    return _dot3(M[0], v) * v[0] + _dot3(M[1], v) * v[1] + _dot3(M[2], v) * v[2]


class StepTimeFit:
    """Incremental LM fit of one swing; ``begin()`` at lift-off, ``add()`` each tick."""

    def __init__(
        self,
        z0: float,
        t_ssp_prior: float,
        z_cl_prior: float,
        *,
        max_samples: int = 2000,
        lm_iterations: int = 4,
        lm_lambda0: float = 1e-3,
        prior_weight_t: float = 0.02,
        prior_weight_z: float = 0.02,
        t_ssp_bounds: tuple[float, float] = (0.08, 1.5),
        z_cl_bounds: tuple[float, float] = (0.01, 0.3),
    ) -> None:
        self.z0 = z0
        self._t = np.zeros(max_samples)
        self._z = np.zeros(max_samples)
        self._dz = np.zeros(max_samples)  # work buffers of a refit
        self._tau = np.zeros(max_samples)
        self._rows = np.zeros((4, max_samples))
        self.n = 0
        self.iterations = lm_iterations
        self.lambda0 = lm_lambda0
        self.w_t = prior_weight_t
        self.w_z = prior_weight_z
        self.t_bounds = t_ssp_bounds
        self.z_bounds = z_cl_bounds
        self.prior = (t_ssp_prior, z_cl_prior)
        self.p = np.array([0.0, t_ssp_prior, z_cl_prior])
        self.fit: SwingFit | None = None
        self.fits = 0  # refits done (for health/bench)

    def begin(self, z_detect: float, t_ssp_prior: float, z_cl_prior: float) -> None:
        """A new swing: clear the samples, take the last step as prior and start point."""
        self.n = 0
        self.fit = None
        self.prior = (t_ssp_prior, z_cl_prior)
        self.p[:] = (swing_z_start(z_detect - self.z0, t_ssp_prior, z_cl_prior), *self.prior)

    def add(self, t: float, z: float) -> None:
        if self.n < self._t.size:
            self._t[self.n] = t
            self._z[self.n] = z
            self.n += 1

    def refit(self) -> SwingFit | None:
        """Run the LM iterations on the samples so far; returns the fit (or None)."""
        if self.n < 4:
            return None
        n = self.n
        t = self._t[:n]
        dz = np.subtract(self._z[:n], self.z0, out=self._dz[:n])
        p = tuple(self.p.tolist())
        JtJ, g, cost = self._normal_equations(t, dz, p)
        lam = self.lambda0
        for _ in range(self.iterations):
            improved = False
            for _try in range(4):  # a few damping increases, then stop for this refit
                step = _solve_marquardt(JtJ, g, lam)
                if step is None:  # singular
                    lam *= 10.0
                    continue
                # Gauss-Newton's predicted decrease: stop when there is nothing left to gain
                predicted = -_dot3(g, step) * 2.0 - _quad3(JtJ, step)
                if predicted <= max(1e-6 * cost, 1e-12):  # relative, or (1 um)^2 absolute
                    break
                trial = self._clip(p[0] + step[0], p[1] + step[1], p[2] + step[2])
                trial_JtJ, trial_g, trial_cost = self._normal_equations(t, dz, trial)
                if trial_cost < cost:
                    p, JtJ, g, cost = trial, trial_JtJ, trial_g, trial_cost
                    lam = max(lam / 3.0, 1e-9)
                    improved = True
                    break
                lam *= 3.0
            if not improved:
                break
        self.p[:] = p
        self.fits += 1
        self.fit = SwingFit(p[0], p[1], p[2], math.sqrt(max(cost, 0.0) / n), n)
        return self.fit

    # -- model ------------------------------------------------------------------------
    def _clip(self, t0: float, T: float, zc: float) -> tuple[float, float, float]:
        T = min(max(T, self.t_bounds[0]), self.t_bounds[1])
        zc = min(max(zc, self.z_bounds[0]), self.z_bounds[1])
        t0 = min(max(t0, -0.5 * T), 0.0)  # the swing began before it was detected
        return t0, T, zc

    @staticmethod
    def model(t: np.ndarray | float, p: np.ndarray) -> np.ndarray | float:
        """Eq. 14 height above z0 at time t (from detection) for p = (t0, T, z_cl)."""
        return 0.5 * p[2] * (1.0 - np.cos(TWO_PI * (t - p[0]) / p[1]))  # Eq. 14

    def _normal_equations(
        self, t: np.ndarray, dz: np.ndarray, p: tuple[float, float, float]
    ) -> tuple[list[list[float]], list[float], float]:
        """J^T J, J^T r and the cost at p (residuals of Eq. 14 plus the weak prior).

        The columns of J are c_i u_i: u = (sin phi, tau sin phi, 1 - cos phi) with the
        constants c = (-pi z_cl / T, -pi z_cl / T^2, 1/2). The rows u and r go in a
        preallocated (4, n) buffer A; one product A A^T then holds every u_i . u_j,
        u_i . r and r . r, and the constants are applied to those 10 numbers.
        """
        t0, T, zc = p
        n = t.size
        A = self._rows[:, :n]
        sin, tau_sin, one_c, r = A
        tau = np.subtract(t, t0, out=self._tau[:n])
        np.multiply(tau, TWO_PI / T, out=r)  # phi
        np.sin(r, out=sin)
        np.cos(r, out=one_c)
        np.subtract(1.0, one_c, out=one_c)
        np.multiply(one_c, 0.5 * zc, out=r)
        r -= dz  # Eq. 14 residual
        np.multiply(sin, tau, out=tau_sin)
        G = (A @ A.T).tolist()
        c0 = -0.5 * zc * TWO_PI / T  # J = [c0 sin, c1 tau sin, c2 (1 - cos)] (Eq. 14)
        c1 = c0 / T
        c2 = 0.5
        JtJ = [
            [c0 * c0 * G[0][0], c0 * c1 * G[0][1], c0 * c2 * G[0][2]],
            [c1 * c0 * G[1][0], c1 * c1 * G[1][1], c1 * c2 * G[1][2]],
            [c2 * c0 * G[2][0], c2 * c1 * G[2][1], c2 * c2 * G[2][2]],
        ]
        g = [c0 * G[0][3], c1 * G[1][3], c2 * G[2][3]]
        # weak prior rows: the damped least squares' regulariser toward the last step
        rt = self.w_t * (T - self.prior[0])
        rz = self.w_z * (zc - self.prior[1])
        JtJ[1][1] += self.w_t * self.w_t
        JtJ[2][2] += self.w_z * self.w_z
        g[1] += self.w_t * rt
        g[2] += self.w_z * rz
        return JtJ, g, G[3][3] + rt * rt + rz * rz

    # -- what the HWR needs -------------------------------------------------------------
    def predicted_touchdown(self, contact_z: float) -> float | None:
        """Time from detection at which the fitted swing falls through ``contact_z``."""
        if self.fit is None:
            return None
        t0, T, zc = self.p.tolist()
        c = 1.0 - 2.0 * (contact_z - self.z0) / zc
        return t0 + T * (1.0 - math.acos(min(max(c, -1.0), 1.0)) / TWO_PI)
