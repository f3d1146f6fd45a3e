"""Simulator speed: MuJoCo step, sim core tick, real-time factor, sim node tick over Zenoh.

Measures only; never asserts a time. ``python -m bench bench_sim``.
"""

from __future__ import annotations

import copy
import socket
import time

import mujoco
import numpy as np

from bench import Row, row, time_us
from common.messages import MotorCommand, RobotState
from common.robot import joint_to_motor_torque, load_robot

ROBOT = load_robot()
Q_STAND = ROBOT.stand_leg_qpos.copy()


def _pd(qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
    qj = qpos[ROBOT.qpos_idx]
    vj = qvel[ROBOT.dof_idx]
    return joint_to_motor_torque(300.0 * (Q_STAND - qj) - 8.0 * vj)


def _mujoco_rows(n: int) -> list[Row]:
    model = copy.copy(ROBOT.model)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, ROBOT.stand_key_id)
    mujoco.mj_forward(model, data)

    def step() -> None:
        data.ctrl[:] = _pd(data.qpos, data.qvel)
        mujoco.mj_step(model, data)

    def bare() -> None:
        mujoco.mj_step(model, data)

    rows = [row("sim: mj_step (standing, 4 contacts)", time_us(bare, n), "us")]
    mujoco.mj_resetDataKeyframe(model, data, ROBOT.stand_key_id)
    rows.append(row("sim: mj_step + numpy joint PD", time_us(step, n), "us"))
    return rows


def _core_rows(n: int) -> list[Row]:
    from services.sim.core import SimCore

    core = SimCore()
    cmd = MotorCommand(torque=_pd(core.state().qpos, core.state().qvel))
    rows = [row("sim: core tick (step + RobotState)", time_us(lambda: core.step(cmd), n), "us")]
    # real-time factor in lockstep with an instant controller (PD computed in the same thread)
    core = SimCore()
    st = core.state()
    t0 = time.perf_counter()
    ticks = n
    for _ in range(ticks):
        st = core.step(MotorCommand(torque=_pd(st.qpos, st.qvel), tick=st.tick))
    wall = time.perf_counter() - t0
    rtf = ticks * core.dt / wall
    rows.append(
        row("sim: core real-time factor, lockstep + instant PD", [rtf], "x", note="sim s / wall s")
    )
    return rows


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _node_rows(n: int) -> list[Row]:
    """SimNode in lockstep with a PD client over a real router on loopback."""
    import dataclasses

    from common.config import ZenohConfig
    from common.keys import Keys
    from common.runtime.client import Subscription, declare_publisher
    from common.runtime.session import open_router, open_session
    from services.sim.config import SimConfig
    from services.sim.node import SimNode

    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    router = open_router([endpoint])
    zc = ZenohConfig(connect=[endpoint], listen=["tcp/127.0.0.1:0"])
    keys = Keys("tello")
    session = open_session(zc)
    try:
        states = Subscription(session, keys.robot_state, RobotState)
        pub = declare_publisher(session, keys.motor_command)
        node = SimNode(dataclasses.replace(SimConfig(), zenoh=zc))
        time.sleep(0.3)
        node.start()
        round_trip = []
        t_start = None
        for seq in range(1, n + 1):
            t0 = time.perf_counter()
            while True:
                _k, payload = states.recv_raw()
                if payload:
                    break
            st = RobotState.from_bytes(payload)
            if t_start is None:
                t_start = time.perf_counter()
            pub.put(MotorCommand(seq=seq, tick=st.tick, torque=_pd(st.qpos, st.qvel)))
            round_trip.append((time.perf_counter() - t0) * 1e6)
        wall = time.perf_counter() - t_start
        node.stop()
        node.join(5.0)
        p50, p99 = node.stats.percentiles_us()
        return [
            row("sim: node tick over zenoh (state -> command -> state)", round_trip[10:], "us"),
            {
                "name": "sim: node step cost inside the loop",
                "p50": p50,
                "p99": p99,
                "unit": "us",
                "n": min(node.stats.count, 2000),
            },
            row("sim: node real-time factor, lockstep + PD client", [(n - 1) * 1e-3 / wall], "x"),
        ]
    finally:
        session.close()
        router.close()


def run(n: int = 3000) -> list[Row]:
    rows = _mujoco_rows(n)
    rows += _core_rows(n)
    rows += _node_rows(n)
    return rows
