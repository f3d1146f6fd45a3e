"""Seeded pilot variety: ``draw_pilot(seed)`` is one virtual pilot (body, gait, reflexes).

A fixed seed gives a fixed pilot. ``PilotDraw.overrides()`` gives the ``--set table.key=value``
overrides, per service, that realise it:

- ``pilot``: the body (``human.*``, ``body.*``), the gait (``pilot.gait.*``, over the
  scenario's) and the pilot's seed (its per-step randomness);
- ``reference``: only what an operator types in for a new pilot, its LIP height and mass
  (``human.lip_height``, ``human.mass``). The reference estimates the gait (T_SSP, T_DSP)
  online, so the gait is never passed to it.

The draws stay inside services/pilot/resolve.RANGES (tested); DRAW_RANGES says where.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

# name -> (low, high): uniform draws (sagittal_stiffness: log-uniform)
DRAW_RANGES: dict[str, tuple[float, float]] = {
    "lip_height": (0.95, 1.15),  # h_H [m]; DESIGN default 1.05
    "mass": (60.0, 95.0),  # m_H [kg]; default 76
    "t_ssp": (0.22, 0.35),  # [s]; scenarios 0.30
    "t_dsp": (0.05, 0.15),  # [s]; scenarios 0.08
    "swing_mid": (0.05, 0.08),  # centre of the per-step z_cl range (+-SWING_HALF) [m]
    "foot_width": (0.15, 0.21),  # nominal step width [m]; default 0.175
    "noise_scale": (0.5, 2.0),  # multiplies the default sensor and placement noise
    "sagittal_stiffness": (2500.0, 6000.0),  # give to the sagittal haptic force [N/m]
    "lateral_gain": (0.85, 1.15),  # of the LQR foot placement (stable 0.75-1.25)
    "ankle_gain": (0.5, 1.0),  # SSP lateral CoP per m of DCM error
}
SWING_HALF = 0.01  # z_cl per step is uniform in swing_mid +- this [m]
# the defaults the noise scale multiplies (services/pilot/config.BodyConfig)
NOISE_DEFAULTS = {
    "z_noise": 0.0005,
    "stance_z_noise": 0.0003,
    "com_noise": 0.0003,
    "placement_noise": 0.005,
}
_SALT = 0x7E110  # the draw's random stream differs from the pilot's own (same seed)


def _r(v: float, digits: int = 4) -> float:
    return float(round(v, digits))


@dataclass(frozen=True)
class PilotDraw:
    seed: int
    lip_height: float
    mass: float
    t_ssp: float
    t_dsp: float
    swing_height: tuple[float, float]
    foot_width: float
    noise_scale: float
    sagittal_stiffness: float
    lateral_gain: float
    ankle_gain: float

    def noise(self) -> dict[str, float]:
        return {k: _r(v * self.noise_scale, 6) for k, v in NOISE_DEFAULTS.items()}

    def overrides(self) -> dict[str, list[str]]:
        """``--set`` overrides per service (the config loader's syntax) for this pilot."""
        lo, hi = self.swing_height
        pilot = [
            f"seed={self.seed}",
            f"human.lip_height={self.lip_height!r}",
            f"human.mass={self.mass!r}",
            f"human.foot_width={self.foot_width!r}",
            f"pilot.gait.t_ssp={self.t_ssp!r}",
            f"pilot.gait.t_dsp={self.t_dsp!r}",
            f"pilot.gait.swing_height=[{lo!r}, {hi!r}]",
            f"body.sagittal_stiffness={self.sagittal_stiffness!r}",
            f"body.lateral_gain={self.lateral_gain!r}",
            f"body.ankle_gain={self.ankle_gain!r}",
            *(f"body.{k}={v!r}" for k, v in self.noise().items()),
        ]
        reference = [f"human.lip_height={self.lip_height!r}", f"human.mass={self.mass!r}"]
        return {"pilot": pilot, "reference": reference}

    def summary(self) -> dict[str, float | int | list[float]]:
        d = asdict(self)
        d["swing_height"] = list(self.swing_height)
        return d


def draw_pilot(seed: int) -> PilotDraw:
    """One pilot, a pure function of ``seed``."""
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"pilot seed {seed!r}: expected an integer >= 0")
    rng = np.random.default_rng([_SALT, seed])

    def u(name: str) -> float:
        lo, hi = DRAW_RANGES[name]
        return float(rng.uniform(lo, hi))

    lip_height = _r(u("lip_height"), 3)
    mass = _r(u("mass"), 1)
    t_ssp = _r(u("t_ssp"), 3)
    t_dsp = _r(u("t_dsp"), 3)
    mid = u("swing_mid")
    swing = (_r(mid - SWING_HALF, 3), _r(mid + SWING_HALF, 3))
    foot_width = _r(u("foot_width"), 3)
    noise_scale = _r(u("noise_scale"), 2)
    lo, hi = DRAW_RANGES["sagittal_stiffness"]
    stiffness = _r(math.exp(rng.uniform(math.log(lo), math.log(hi))), -1)
    lateral_gain = _r(u("lateral_gain"), 3)
    ankle_gain = _r(u("ankle_gain"), 3)
    return PilotDraw(
        seed=seed,
        lip_height=lip_height,
        mass=mass,
        t_ssp=t_ssp,
        t_dsp=t_dsp,
        swing_height=swing,
        foot_width=foot_width,
        noise_scale=noise_scale,
        sagittal_stiffness=stiffness,
        lateral_gain=lateral_gain,
        ankle_gain=ankle_gain,
    )
