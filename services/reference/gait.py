"""The pilot's gait as Algorithm 1 plans with it: the phase of the pilot's feet (phase.py),
the Eq. 14 fit of the swing (step_timing.py), and the T_SSP, T_DSP and z_cl estimates.

T_SSP is the fitted swing's predicted touchdown (its 4 mm crossing), before the first
refit of a step the last step's measured SSP; T_DSP is a running estimate of the measured
walking DSP (docs/reference.md, "Step timing"). Both start at what the thresholded
detector sees of the nominal gait (`lip.detected_gait`).
"""

from __future__ import annotations

import math

from common import lip
from common.messages import Phase

from .config import ReferenceConfig
from .phase import HumanPhaseDetector, PhaseUpdate
from .step_timing import StepTimeFit


class GaitEstimator:
    def __init__(self, cfg: ReferenceConfig, swing_on_z: float, contact_z: float) -> None:
        self.dt = cfg.timing.dt
        self.st = cfg.step_timing
        self.gait = cfg.gait
        self.contact_z = contact_z
        # What the thresholded detector sees of the nominal gait (Eq. 14 swing).
        self.nominal_ssp, self.nominal_dsp = lip.detected_gait(
            cfg.gait.t_ssp, cfg.gait.t_dsp, cfg.gait.z_cl, swing_on_z, contact_z
        )
        st = self.st
        self.fit = StepTimeFit(
            cfg.phase.ground_z,
            cfg.gait.t_ssp,
            cfg.gait.z_cl,
            max_samples=st.max_samples,
            lm_iterations=st.lm_iterations,
            lm_lambda0=st.lm_lambda0,
            prior_weight_t=st.prior_weight_t,
            prior_weight_z=st.prior_weight_z,
            t_ssp_bounds=(st.t_ssp_min, st.t_ssp_max),
            z_cl_bounds=(st.z_cl_min, st.z_cl_max),
        )
        self.detector = HumanPhaseDetector(swing_on_z, contact_z, cfg.phase.ground_z)
        self.reset()

    def reset(self) -> None:
        # the fit itself is not reset: each swing's begin() restarts it
        self.detector.reset()
        self.t_ssp = self.nominal_ssp  # detected SSP duration, current step
        self.t_ssp_prior = self.nominal_ssp  # last step's measured SSP duration
        self.t_dsp = self.nominal_dsp
        self.swing_z_prior = (self.gait.t_ssp, self.gait.z_cl)  # last step's Eq. 14 fit
        self.z_cl = self.gait.z_cl
        self.swing_ticks = 0
        self.dsp_valid = False  # the DSP under way began at a pilot's touchdown

    def detect(self, feet: list[list[float]]) -> PhaseUpdate:
        """The pilot's phase from its foot heights (rows LEFT, RIGHT)."""
        return self.detector.update(feet[0][2], feet[1][2])

    def touchdown(self, measured: float, autonomous: bool) -> None:
        """SSP -> DSP after ``measured`` s of SSP (this tick's included): a pilot's SSP is
        measured, its fit kept as the next swing's prior."""
        self.dsp_valid = not autonomous  # a pilot touchdown: its DSP can be timed
        if not autonomous:
            st = self.st
            self.t_ssp_prior = min(max(measured, st.t_ssp_min), st.t_ssp_max)
            if self.fit.fit is not None:
                self.swing_z_prior = (self.fit.fit.t_ssp, self.fit.fit.z_cl)

    def liftoff(self, measured: float, held: bool, autonomous: bool, z_swing: float) -> None:
        """DSP -> SSP after ``measured`` s of DSP (this tick's included): T_DSP filtered,
        the swing's fit begun."""
        # a held DSP (the pilot lingered) is not the walking DSP Eq. 6 plans with:
        # it would make the next steps plan for a coasting DSP that is then held
        if self.dsp_valid and not held:
            a = self.st.dsp_filter
            self.t_dsp = (1.0 - a) * self.t_dsp + a * measured
        self.fit.begin(z_swing, *self.swing_z_prior)
        self.swing_ticks = 0
        if not autonomous:
            self.t_ssp = self.t_ssp_prior

    def swing_sample(self, t_phase: float, z_swing: float) -> None:
        """One pilot swing sample ``t_phase`` s into the SSP; refit Eq. 14 every few."""
        st = self.st
        self.fit.add(t_phase, z_swing)
        self.swing_ticks += 1
        if self.fit.n >= st.min_samples and self.swing_ticks % st.refit_every == 0:
            fit = self.fit.refit()
            if fit is not None:
                touchdown = self.fit.predicted_touchdown(self.contact_z)
                if touchdown is not None and math.isfinite(touchdown):
                    self.t_ssp = min(max(touchdown, st.t_ssp_min), st.t_ssp_max)
                self.z_cl = fit.z_cl
        # the SSP lasts at least as long as it has so far
        self.t_ssp = max(self.t_ssp, t_phase + self.dt)

    def whole_ticks(self, phase: int, t_phase: float) -> None:
        """Round the estimates to whole ticks for the autonomous standstill, so its phases
        last exactly what the plans assume and the deadbeat (sagittal) and the two-step
        plan (frontal) land exactly at rest."""
        dt = self.dt
        ssp_ticks = round(self.t_ssp / dt)
        if phase == Phase.SSP:  # mid-step: this SSP lasts at least as long as it has
            ssp_ticks = max(ssp_ticks, round(t_phase / dt) + 1)
        self.t_ssp = ssp_ticks * dt
        self.t_dsp = max(round(self.t_dsp / dt), 1) * dt
