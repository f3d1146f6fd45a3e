"""Golden digests of the reference core's output: a refactor of services/reference must not
change a single bit of what ReferenceCore.step returns.

Each run is digested (sha256) over every field of every tick's Reference and HapticCommand
and over the tick's events, packed exactly (floats as their bytes, events by repr). The
digests in tests/data/reference_golden.json were made by the code before the core was
split into modes.py / gait.py / frontal.py (issue 16). Three (open-loop
lingering_hold_disabled, closed-loop long-dsp and stop) were regenerated in the fourteenth
session for the new default `foothold.next_dcm_cap = "robot_speed"`; with "fixed" all
match the old ones. The eighteen with a robot state were regenerated in the fifteenth
session for the new default `dsp_hold.walking_frontal = "orbit"`; with "pilot" all 25
matched the fourteenth session's.

Two kinds of runs:
- open loop (fast): the scripted pilot of tests/test_reference_core.py, with no robot, a
  robot exactly at the reference, or a standing robot; walking, a stale pilot and its
  return, a lateral jump, a held DSP (box and polygon), standstill, engage / disengage.
  These depend on services/reference only.
- closed loop (slow): deploy/closed_loop.run_scenario with the default pilot, controller
  and sim. These also change when the pilot, controller or sim change; then regenerate
  (``python -m tests.test_reference_golden``) after checking that the reference did not.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import struct
import sys
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np
import pytest

from common import lip
from common.messages import Phase, RobotState
from services.reference.config import ReferenceConfig
from services.reference.core import ReferenceCore
from services.reference.modes import TRANSITIONS, Mode, ModeMachine
from services.reference.output import ReferenceOutput
from tests.conftest import walking_core
from tests.test_reference_core import ScriptedPilot
from tests.test_reference_engagement import PausingPilot, standing_robot

GOLDEN = Path(__file__).parent / "data" / "reference_golden.json"
DT = 0.001
OMEGA_H = lip.lip_omega(9.81, 1.05)
LEAN_02 = lip.p1_xh_for_speed(0.2, OMEGA_H, 0.2, 0.12)  # the pilot's lean for 0.2 m/s


# -- packing ---------------------------------------------------------------------------------
def _pack_value(v: object) -> bytes:
    if isinstance(v, np.ndarray):
        return f"{v.dtype.str}{v.shape}".encode() + np.ascontiguousarray(v).tobytes()
    if isinstance(v, float):
        return b"f" + struct.pack("<d", v)
    if isinstance(v, bool | int):
        return b"i" + repr(v).encode()
    return b"r" + repr(v).encode()


def _pack_message(m: object) -> bytes:
    if m is None:
        return b"None"
    parts = [type(m).__name__.encode()]
    for f in dataclasses.fields(m):
        parts += [f.name.encode(), _pack_value(getattr(m, f.name))]
    return b"|".join(parts)


def pack_output(out: ReferenceOutput) -> bytes:
    """One tick's output, every field, exactly."""
    return b"#".join(
        (_pack_message(out.reference), _pack_message(out.haptic), repr(out.events).encode())
    )


class Digest:
    def __init__(self) -> None:
        self.h = hashlib.sha256()
        self.n = 0

    def add(self, out: ReferenceOutput) -> ReferenceOutput:
        self.h.update(pack_output(out))
        self.n += 1
        return out

    def hexdigest(self) -> str:
        return f"{self.n}:{self.h.hexdigest()}"


# -- open-loop runs -----------------------------------------------------------------------------
def robot_at(ref, feet_dx: float = 0.0, inline: bool = False) -> RobotState:
    """A robot exactly at the Reference's CoM, one foot at the foothold and the other
    mirrored across the CoM (level line feet), both moved by ``feet_dx`` (a robot whose
    DCM has left its feet), or both on the CoM's line (a support polygon without area):
    the robot_ok paths without a controller."""
    feet = np.zeros((2, 3))
    st = ref.stance
    feet[1 - st, :2] = ref.foothold
    feet[st, :2] = 2.0 * ref.com_pos[:2] - ref.foothold
    feet[:, 0] += feet_dx
    if inline:
        feet[:, 1] = ref.com_pos[1]
    return RobotState(
        tick=ref.tick,
        com_pos=ref.com_pos.copy(),
        com_vel=ref.com_vel.copy(),
        foot_pos=feet,
        foot_quat=np.array([[1.0, 0.0, 0.0, 0.0]] * 2),
    )


ROBOTS: dict[str, Callable] = {
    "follow": robot_at,
    "behind": lambda ref: robot_at(ref, feet_dx=-0.25),
    "inline": lambda ref: robot_at(ref, inline=True),
}


def _drive(
    core: ReferenceCore,
    human: Callable[[int], object],
    ticks: Iterable[int],
    d: Digest,
    robot: str = "none",
    hooks: dict[int, Callable[[ReferenceCore], None]] | None = None,
) -> None:
    """``robot``: "none", "standing", or one of ROBOTS (made from the previous Reference)."""
    prev = None
    for k in ticks:
        if hooks and k in hooks:
            hooks[k](core)
        if robot in ROBOTS:
            r = ROBOTS[robot](prev) if prev is not None else None
        elif robot == "standing":
            r = standing_robot(k - 1) if k > 0 else None
        else:
            r = None
        out = d.add(core.step(human(k), r, k, k * DT))
        prev = out.reference if out.reference is not None else prev


def _speed_schedule(t: float) -> float:
    for t_end, v in ((2.0, 0.0), (5.0, 0.2), (8.0, 0.35), (10.0, 0.1)):
        if t < t_end:
            return lip.p1_xh_for_speed(v, OMEGA_H, 0.2, 0.12)
    return 0.0


def run_walk_no_robot() -> str:
    d, pilot = Digest(), ScriptedPilot(x_h=_speed_schedule)
    _drive(walking_core(), pilot.state, range(11000), d)
    return d.hexdigest()


def run_walk_noisy_following() -> str:
    d, pilot = Digest(), ScriptedPilot(x_h=0.12, noise=0.001, seed=3)
    _drive(walking_core(), pilot.state, range(5000), d, robot="follow")
    return d.hexdigest()


def run_walk_following_polygon() -> str:
    cfg = ReferenceConfig()
    cfg.scaling.origin_from_robot = False
    cfg.dsp_hold.cop_bound = "polygon"
    d, pilot = Digest(), ScriptedPilot(x_h=_speed_schedule)
    _drive(walking_core(cfg), pilot.state, range(8000), d, robot="follow")
    return d.hexdigest()


def _stale_then_back(robot: str, cfg: ReferenceConfig | None = None) -> str:
    d, pilot = Digest(), ScriptedPilot(x_h=LEAN_02)

    def human(k: int):
        return None if 2100 <= k < 4100 else pilot.state(k)

    _drive(walking_core(cfg), human, range(6100), d, robot=robot)
    return d.hexdigest()


def run_stale_no_robot() -> str:
    return _stale_then_back("none")


def run_stale_following() -> str:
    return _stale_then_back("follow")


def run_stale_following_robot_width() -> str:
    cfg = ReferenceConfig()
    cfg.foothold.width_source = "robot"
    return _stale_then_back("follow", cfg)


def run_walk_following_law_options() -> str:
    """The non-default bilateral, scaling and foothold options."""
    cfg = ReferenceConfig()
    cfg.bilateral.compare_to = "pilot"
    cfg.bilateral.frontal_force_source = "force_plate"
    cfg.scaling.velocity = "dcm"
    cfg.foothold.dsp_model = "constant_velocity"
    cfg.foothold.max_overstep = cfg.foothold.max_next_dcm = None
    d, pilot = Digest(), ScriptedPilot(x_h=_speed_schedule)
    _drive(walking_core(cfg), pilot.state, range(6000), d, robot="follow")
    return d.hexdigest()


def run_non_finite() -> str:
    """A corrupted HWR state: the last Reference held, one fault event per episode."""
    d, pilot = Digest(), ScriptedPilot(x_h=LEAN_02)
    hooks = {1500: _corrupt, 1600: _corrupt}
    _drive(walking_core(), pilot.state, range(1800), d, hooks=hooks)
    return d.hexdigest()


def _corrupt(core: ReferenceCore) -> None:
    core.hwr.x_plus = core.hwr.x = math.nan


def run_lateral_jump() -> str:
    d, pilot = Digest(), ScriptedPilot()

    def human(k: int):
        h = pilot.state(k)
        return h.replace(com_pos=h.com_pos + np.array([0.0, 0.15])) if k >= 800 else h

    _drive(walking_core(), human, range(1600), d, robot="follow")
    return d.hexdigest()


def _lingering(cfg: ReferenceConfig, robot: str) -> str:
    """Walk at 0.2 m/s, then stand 3 s in a DSP, then walk again."""
    pilot = ScriptedPilot(x_h=LEAN_02)
    k0 = next(k for k in range(2000, 3000) if pilot.phase_at(k * DT)[0] == Phase.DSP)

    def human(k: int):
        if k0 <= k < k0 + 3000:
            return pilot.state(k0).replace(tick=k, t=k * DT)
        return pilot.state(k - 3000) if k >= k0 + 3000 else pilot.state(k)

    d = Digest()
    _drive(walking_core(cfg), human, range(k0 + 5000), d, robot=robot)
    return d.hexdigest()


def run_lingering_box_no_robot() -> str:
    return _lingering(ReferenceConfig(), "none")


def run_lingering_box_following() -> str:
    cfg = ReferenceConfig()
    cfg.dsp_hold.cop_bound = "box"
    return _lingering(cfg, "follow")


def run_lingering_polygon_following() -> str:
    cfg = ReferenceConfig()
    cfg.scaling.origin_from_robot = False
    cfg.dsp_hold.cop_bound = "polygon"
    return _lingering(cfg, "follow")


def run_lingering_polygon_options() -> str:
    cfg = ReferenceConfig()
    cfg.dsp_hold.polygon_rest = "stop"
    cfg.dsp_hold.polygon_outside = "lateral"
    cfg.dsp_hold.polygon_start_x = "reference"
    return _lingering(cfg, "behind")


def run_lingering_polygon_inline() -> str:
    cfg = ReferenceConfig()
    cfg.foothold.width_source = "robot"
    return _lingering(cfg, "inline")


def run_lingering_hold_disabled() -> str:
    cfg = ReferenceConfig()
    cfg.dsp_hold.enabled = False
    return _lingering(cfg, "follow")


def run_lingering_polygon_capture() -> str:
    cfg = ReferenceConfig()
    cfg.dsp_hold.cop_bound = "polygon"
    cfg.dsp_hold.capture_outside = 0.0
    cfg.dsp_hold.early = True
    return _lingering(cfg, "behind")


def run_quiet_while_standing() -> str:
    d, pilot = Digest(), PausingPilot()
    pilot.pauses = ((0.0, 100.0),)

    def human(k: int):
        return pilot.state(k) if k < 1000 else None

    _drive(walking_core(), human, range(3000), d)
    return d.hexdigest()


def run_standstill_request() -> str:
    d, pilot = Digest(), ScriptedPilot(x_h=LEAN_02)
    hooks = {
        2150: lambda c: c.request_standstill(True),
        4000: lambda c: c.request_standstill(False),
    }
    _drive(walking_core(), pilot.state, range(6000), d, robot="follow", hooks=hooks)
    return d.hexdigest()


def run_engage_disengage() -> str:
    """Standby, an engage mid-stride (coupled at the pause), a disengage while walking (the
    standstill, then standby), an engage asked while coming to rest, a disengage."""
    d, pilot = Digest(), PausingPilot(x_h=0.05)
    pilot.pauses = ((1.0, 2.0), (4.5, 6.0))
    hooks = {
        500: lambda c: c.engage(True),
        3000: lambda c: c.engage(False),
        3100: lambda c: c.engage(True),
        7000: lambda c: c.engage(False),
    }
    _drive(ReferenceCore(ReferenceConfig()), pilot.state, range(8000), d, "standing", hooks)
    return d.hexdigest()


def run_engage_no_robot_stale() -> str:
    """Standby without a robot state, a pilot that goes stale in standby and while engaged."""
    cfg = ReferenceConfig()
    cfg.engage.require_robot = False
    d, pilot = Digest(), PausingPilot(x_h=0.05)
    pilot.pauses = ((0.5, 1.5), (3.0, 3.6), (4.2, 5.0))

    def human(k: int):
        return None if (1200 <= k < 1400 or 2200 <= k < 2600) else pilot.state(k)

    hooks = {
        100: lambda c: c.engage(True),
        3200: lambda c: c.engage(False),
        4000: lambda c: c.engage(True),
    }
    _drive(ReferenceCore(cfg), human, range(5000), d, hooks=hooks)
    return d.hexdigest()


OPEN_LOOP: dict[str, Callable[[], str]] = {
    name[4:]: fn for name, fn in sorted(globals().items()) if name.startswith("run_")
}


# -- closed-loop runs ---------------------------------------------------------------------------
CLOSED_LOOP: dict[str, dict] = {
    "velocity-tracking": {"scenario": "velocity-tracking", "max_s": 10.0},
    "long-dsp": {"scenario": "long-dsp", "max_s": 10.0},
    "stop": {"scenario": "stop", "max_s": 14.0},
    "pause-engage": {"scenario": "pause", "max_s": 6.0, "engage_at_s": 1.5},
}


def run_closed_loop(name: str) -> str:
    import deploy.closed_loop as cl
    import services.reference.node as reference_node  # the node builds its core

    d = Digest()

    class Recorded(ReferenceCore):
        def step(self, human, robot, tick, t, ticks=1):  # type: ignore[override]
            return d.add(super().step(human, robot, tick, t, ticks))

    saved = reference_node.ReferenceCore
    reference_node.ReferenceCore = Recorded
    try:
        cl.run_scenario(**CLOSED_LOOP[name])
    finally:
        reference_node.ReferenceCore = saved
    return d.hexdigest()


def _golden() -> dict[str, dict[str, str]]:
    return json.loads(GOLDEN.read_text())


@pytest.mark.parametrize("name", sorted(OPEN_LOOP))
def test_open_loop_output_is_bit_identical(name: str) -> None:
    assert OPEN_LOOP[name]() == _golden()["open_loop"][name]


@pytest.mark.slow
@pytest.mark.timeout(600)
@pytest.mark.parametrize("name", sorted(CLOSED_LOOP))
def test_closed_loop_output_is_bit_identical(name: str) -> None:
    assert run_closed_loop(name) == _golden()["closed_loop"][name]


if __name__ == "__main__":  # regenerate: python -m tests.test_reference_golden [--open-only]
    old = _golden() if GOLDEN.exists() else {"open_loop": {}, "closed_loop": {}}
    new = {"open_loop": {n: fn() for n, fn in OPEN_LOOP.items()}}
    if "--open-only" in sys.argv:
        new["closed_loop"] = old.get("closed_loop", {})
    else:
        new["closed_loop"] = {n: run_closed_loop(n) for n in CLOSED_LOOP}
    GOLDEN.parent.mkdir(exist_ok=True)
    GOLDEN.write_text(json.dumps(new, indent=1, sort_keys=True) + "\n")
    for kind in new:
        for n, v in new[kind].items():
            was = old.get(kind, {}).get(n)
            print(kind, n, v, "" if was in (None, v) else f"(was {was})")


def test_the_mode_machine_makes_only_its_listed_transitions(monkeypatch) -> None:
    """Every mode change of the open-loop runs is one modes.TRANSITIONS lists, and every
    listed transition but one is taken by them (a standstill that stops being at rest
    needs the HWR or the frontal model to start moving again with no step)."""
    seen: set[tuple[Mode, Mode]] = set()
    go = ModeMachine._go

    def recording(self: ModeMachine, to: Mode) -> None:
        if to is not self.mode:
            seen.add((self.mode, to))
        go(self, to)

    monkeypatch.setattr(ModeMachine, "_go", recording)
    for run in OPEN_LOOP.values():
        run()
    assert seen <= set(TRANSITIONS), seen - set(TRANSITIONS)
    assert set(TRANSITIONS) - seen == {(Mode.STANDSTILL, Mode.AUTONOMOUS)}
