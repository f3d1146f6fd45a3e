"""Adaptive step timing: fit the current swing's foot height to Eq. 17, during the swing.

Model (Eq. 17 with the swing's own start time t0 unknown, since the phase detector sees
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
    t0: float  # start of the Eq. 17 swing, relative to the SSP detection [s]
    t_ssp: float  # Eq. 17 period T_SSP [s]
    z_cl: float  # Eq. 17 clearance [m]
    rms: float  # residual RMS [m]
    n: int  # samples used


def eq17_start(z_detect: float, t_ssp: float, z_cl: float) -> float:
    """t0 such that an Eq. 17 swing is at height ``z_detect`` at t = 0 (rising)."""
    c = 1.0 - 2.0 * z_detect / z_cl
    return -math.acos(min(max(c, -1.0), 1.0)) / TWO_PI * t_ssp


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
        self.n = 0
        self.iterations = lm_iterations
        self.lambda0 = lm_lambda0
        self.w_t = prior_weight_t
        self.w_z = prior_weight_z
        self.t_bounds = t_ssp_bounds
        self.z_bounds = z_cl_bounds
        self.prior = np.array([t_ssp_prior, z_cl_prior])
        self.p = np.array([0.0, t_ssp_prior, z_cl_prior])
        self.fit: SwingFit | None = None
        self.fits = 0  # refits done (for health/bench)

    def begin(self, z_detect: float, t_ssp_prior: float, z_cl_prior: float) -> None:
        """A new swing: clear the samples, take the last step as prior and start point."""
        self.n = 0
        self.fit = None
        self.prior[:] = (t_ssp_prior, z_cl_prior)
        self.p[:] = (eq17_start(z_detect - self.z0, t_ssp_prior, z_cl_prior), *self.prior)

    def add(self, t: float, z: float) -> None:
        if self.n < self._t.size:
            self._t[self.n] = t
            self._z[self.n] = z
            self.n += 1

    def refit(self) -> SwingFit | None:
        """Run the LM iterations on the samples so far; returns the fit (or None)."""
        if self.n < 4:
            return None
        t = self._t[: self.n]
        dz = self._z[: self.n] - self.z0
        p = self.p.copy()
        JtJ, g, cost = self._normal_equations(t, dz, p)
        lam = self.lambda0
        for _ in range(self.iterations):
            improved = False
            for _try in range(4):  # a few damping increases, then stop for this refit
                H = JtJ + lam * np.diag(np.diag(JtJ) + 1e-12)
                try:
                    step = np.linalg.solve(H, -g)
                except np.linalg.LinAlgError:
                    lam *= 10.0
                    continue
                # Gauss-Newton's predicted decrease: stop when there is nothing left to gain
                predicted = -(g @ step) * 2.0 - step @ JtJ @ step
                if predicted <= max(1e-6 * cost, 1e-12):  # relative, or (1 um)^2 absolute
                    break
                trial = self._clip(p + step)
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
        self.fit = SwingFit(
            float(p[0]),
            float(p[1]),
            float(p[2]),
            float(math.sqrt(max(cost, 0.0) / self.n)),
            self.n,
        )
        return self.fit

    # -- model ------------------------------------------------------------------------
    def _clip(self, p: np.ndarray) -> np.ndarray:
        p[1] = min(max(p[1], self.t_bounds[0]), self.t_bounds[1])
        p[2] = min(max(p[2], self.z_bounds[0]), self.z_bounds[1])
        p[0] = min(max(p[0], -0.5 * p[1]), 0.0)  # the swing began before it was detected
        return p

    @staticmethod
    def model(t: np.ndarray | float, p: np.ndarray) -> np.ndarray | float:
        """Eq. 17 height above z0 at time t (from detection) for p = (t0, T, z_cl)."""
        return 0.5 * p[2] * (1.0 - np.cos(TWO_PI * (t - p[0]) / p[1]))  # Eq. 17

    def _normal_equations(
        self, t: np.ndarray, dz: np.ndarray, p: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, float]:
        """J^T J, J^T r and the cost at p (residuals of Eq. 17 plus the weak prior)."""
        t0, T, zc = float(p[0]), float(p[1]), float(p[2])
        tau = t - t0
        phi = tau * (TWO_PI / T)
        one_c = 1.0 - np.cos(phi)
        r = (0.5 * zc) * one_c - dz
        a = np.sin(phi) * (-0.5 * zc * TWO_PI / T)
        J = np.empty((3, t.size))
        J[0] = a  # d/dt0
        np.multiply(a, tau, out=J[1])
        J[1] *= 1.0 / T  # d/dT
        np.multiply(one_c, 0.5, out=J[2])  # d/dz_cl
        JtJ = J @ J.T
        g = J @ r
        # weak prior rows: the damped least squares' regulariser toward the last step
        rt = self.w_t * (T - self.prior[0])
        rz = self.w_z * (zc - self.prior[1])
        JtJ[1, 1] += self.w_t * self.w_t
        JtJ[2, 2] += self.w_z * self.w_z
        g[1] += self.w_t * rt
        g[2] += self.w_z * rz
        return JtJ, g, float(r @ r + rt * rt + rz * rz)

    # -- what the HWR needs -------------------------------------------------------------
    def predicted_touchdown(self, contact_z: float) -> float | None:
        """Time from detection at which the fitted swing falls through ``contact_z``."""
        if self.fit is None:
            return None
        t0, T, zc = self.p
        c = 1.0 - 2.0 * (contact_z - self.z0) / zc
        return t0 + T * (1.0 - math.acos(min(max(c, -1.0), 1.0)) / TWO_PI)
