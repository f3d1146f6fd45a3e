"""Force-distribution QP (Eq. 11): Clarabel native vs the CVXPY specification, constraints."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from common.robot import J_MJ, load_robot
from services.controller.force_distribution_qp import (
    N_VARS,
    CvxpyForceQP,
    MotorMap,
    NativeForceQP,
    QPProblem,
    make_qp,
    motor_map,
    wrench_map,
)
from services.controller.kinematics import RobotKinematics

KW = dict(w_wrench=100.0, w_du=1.0, mu=0.8, fz_max=400.0, tol=1e-10, max_iter=100)
SCHEDULES = (
    np.array([1, 1, 1, 1], bool),
    np.array([1, 1, 0, 0], bool),
    np.array([0, 0, 1, 1], bool),
)


def _random_instance(rng: np.random.Generator, kin: RobotKinematics, robot, schedule):
    """A feasible Eq. 11 instance from a random standing-like configuration of the real model."""
    qpos = np.array(robot.stand_qpos)
    qpos[robot.qpos_idx] += rng.normal(0.0, 0.08, 10)
    qpos[robot.qpos_idx] = np.clip(
        qpos[robot.qpos_idx], robot.joint_range[:, 0], robot.joint_range[:, 1]
    )
    quat = np.array([1.0, *rng.normal(0.0, 0.05, 3)])
    qpos[3:7] = quat / np.linalg.norm(quat)
    qvel = rng.normal(0.0, 0.5, 16)
    kin.update(qpos, qvel, with_bias=False)
    mg = 15.8 * 9.81
    Fd = np.array([*rng.normal(0.0, 15.0, 2), mg + rng.normal(0.0, 20.0), *rng.normal(0.0, 3.0, 3)])
    lim = np.clip(15.0 - 0.358 * np.abs(rng.normal(0.0, 5.0, 10)), 2.0, 15.0)
    fz_ub = np.where(schedule, 400.0, 0.0)
    if rng.random() < 0.3:  # a point being loaded or unloaded (ramped bound)
        fz_ub = fz_ub * np.where(schedule, rng.uniform(0.1, 1.0, 4), 1.0)
    f0 = np.tile([0.0, 0.0, mg / schedule.sum()], 4) * schedule.repeat(3)
    f0 += rng.normal(0.0, 3.0, N_VARS) * schedule.repeat(3)
    return QPProblem(
        r=kin.point_pos - kin.com,
        wrench_desired=Fd,
        T=motor_map(kin.J_points, J_MJ),
        motor_limit=lim,
        fz_ub=fz_ub,
        f0=f0,
        weights=np.array([1.0, rng.uniform(0.2, 1.0), 1.0, 1.0, 1.0, 1.0]),
    )


@pytest.fixture(scope="module")
def solvers():
    return NativeForceQP(**KW), CvxpyForceQP(**KW)


@pytest.fixture(scope="module")
def kin():
    return RobotKinematics(load_robot())


def _check_constraints(prob: QPProblem, f: np.ndarray, mu: float, tol: float = 1e-6) -> None:
    fx, fy, fz = f[0::3], f[1::3], f[2::3]
    assert np.all(fz >= -tol), "pull force"
    assert np.all(fz <= prob.fz_ub + tol), "f_z over its bound (swing point loaded)"
    assert np.all(np.abs(fx) <= mu * fz + tol), "friction x"
    assert np.all(np.abs(fy) <= mu * fz + tol), "friction y"
    tau_m = prob.T @ f
    assert np.all(np.abs(tau_m) <= prob.motor_limit + 1e-5), "motor limit"
    swing = prob.fz_ub == 0
    assert np.all(np.abs(f.reshape(4, 3)[swing]) < 1e-6), "swing point carries force"


def test_native_matches_cvxpy_on_random_feasible_instances(solvers, kin):
    native, oracle = solvers
    robot = load_robot()
    rng = np.random.default_rng(5)
    n = 0
    worst = 0.0
    for i in range(60):
        prob = _random_instance(rng, kin, robot, SCHEDULES[i % 3])
        a = native.solve(prob)
        b = oracle.solve(prob)
        assert a.ok, a.status
        assert b.ok, b.status
        rel = np.linalg.norm(a.f - b.f) / max(np.linalg.norm(b.f), 1.0)
        worst = max(worst, rel)
        assert rel < 1e-4, f"instance {i}: relative difference {rel:.2e}"
        n += 1
    assert n == 60
    print(f"native vs CVXPY: worst relative difference {worst:.2e} over {n} instances")


def test_solutions_satisfy_every_constraint(solvers, kin):
    native, _ = solvers
    robot = load_robot()
    rng = np.random.default_rng(11)
    active_limit = 0
    for i in range(90):
        prob = _random_instance(rng, kin, robot, SCHEDULES[i % 3])
        if i % 2:  # tight motor limits so that they bind
            prob.motor_limit = np.full(10, rng.uniform(0.5, 3.0))
        res = native.solve(prob)
        assert res.ok, res.status
        _check_constraints(prob, res.f, KW["mu"])
        active_limit += int(np.max(np.abs(prob.T @ res.f) - prob.motor_limit) > -1e-4)
    assert active_limit > 5  # the motor-limit rows really were exercised


def test_unconstrained_optimum_reproduces_the_wrench(solvers, kin):
    """With loose limits and f0 at the answer, the QP returns forces with G f = F_d."""
    native, _ = solvers
    robot = load_robot()
    kin.update(np.array(robot.stand_qpos), np.zeros(16), with_bias=False)
    r = kin.point_pos - kin.com
    Fd = np.array([5.0, -3.0, 155.0, 0.4, -0.6, 0.2])
    G = wrench_map(r)
    f_ls = np.linalg.lstsq(G, Fd, rcond=None)[0]
    prob = QPProblem(
        r=r,
        wrench_desired=Fd,
        T=motor_map(kin.J_points, J_MJ),
        motor_limit=np.full(10, 1e3),
        fz_ub=np.full(4, 1e3),
        f0=f_ls,
    )
    res = native.solve(prob)
    assert res.ok
    np.testing.assert_allclose(G @ res.f, Fd, atol=1e-3)


def test_swing_points_are_fixed_to_zero_by_bounds(solvers, kin):
    native, oracle = solvers
    robot = load_robot()
    rng = np.random.default_rng(3)
    for schedule in SCHEDULES[1:]:
        prob = _random_instance(rng, kin, robot, schedule)
        for solver in (native, oracle):
            f = solver.solve(prob).f.reshape(4, 3)
            assert np.all(np.abs(f[~schedule]) < 1e-7)
            assert f[schedule, 2].sum() > 50.0  # the stance foot carries the weight


def test_infeasible_data_is_reported_not_raised():
    """Negative-definite nonsense cannot happen; a NaN in the data must come back as not ok."""
    native = NativeForceQP(**KW)
    prob = QPProblem(
        r=np.zeros((4, 3)) + np.nan,
        wrench_desired=np.zeros(6),
        T=np.zeros((10, 12)),
        motor_limit=np.ones(10),
        fz_ub=np.ones(4),
        f0=np.zeros(12),
    )
    try:
        res = native.solve(prob)
    except Exception as exc:  # clarabel may refuse NaN data outright
        pytest.fail(f"solve raised {type(exc).__name__}: {exc}")
    assert not res.ok


def test_pyramid_alone_keeps_f_z_non_negative_even_when_pulling_pays(solvers, kin):
    """The native QP has no f_z >= 0 rows (the pyramid implies them): a wrench that only a
    pull could give must still get no pull, as the CVXPY oracle with explicit rows."""
    native, oracle = solvers
    rng = np.random.default_rng(3)
    prob = _random_instance(rng, kin, load_robot(), SCHEDULES[0])
    prob.wrench_desired = np.array([0.0, 0.0, -200.0, 0.0, 0.0, 0.0])  # "pull me down"
    prob.f0 = np.zeros(N_VARS)
    a, b = native.solve(prob), oracle.solve(prob)
    assert a.ok and b.ok
    _check_constraints(prob, a.f, KW["mu"])
    assert np.linalg.norm(a.f - b.f) < 1e-4


def test_mu_must_be_positive():
    with pytest.raises(ValueError, match=r"qp\.mu"):
        NativeForceQP(**{**KW, "mu": 0.0})


def test_config_selects_the_solver():
    assert isinstance(make_qp("clarabel", **KW), NativeForceQP)
    assert isinstance(make_qp("cvxpy", **KW), CvxpyForceQP)
    with pytest.raises(ValueError, match=r"qp\.solver"):
        make_qp("osqp", **KW)


def test_wrench_map_matches_cross_products():
    rng = np.random.default_rng(0)
    r = rng.normal(size=(4, 3))
    f = rng.normal(size=12)
    G = wrench_map(r)
    F = f.reshape(4, 3)
    np.testing.assert_allclose(G[:3] @ f, F.sum(axis=0))
    np.testing.assert_allclose(G[3:] @ f, np.cross(r, F).sum(axis=0))


def test_motor_map_is_minus_J_MJ_T_J_T(kin):
    """T f equals the motor torques of tau_j = -J^T f, built from MuJoCo's full Jacobian."""
    robot = load_robot()
    kin.update(np.array(robot.stand_qpos), np.zeros(16), with_bias=False)
    m, d = kin.m, kin.d
    rng = np.random.default_rng(1)
    f = rng.normal(size=12)
    tau = np.zeros(m.nv)
    jacp = np.zeros((3, m.nv))
    for i, sid in enumerate(robot.contact_site_ids):
        mujoco.mj_jacSite(m, d, jacp, None, int(sid))
        tau -= jacp.T @ f[3 * i : 3 * i + 3]
    tau_m = J_MJ.T @ tau[robot.dof_idx]
    np.testing.assert_allclose(motor_map(kin.J_points, J_MJ) @ f, tau_m, atol=1e-12)


def test_motor_map_in_place_follows_the_kinematics_buffer(kin):
    """MotorMap (the core's per-tick T) is motor_map to the bit, tick after tick."""
    robot = load_robot()
    mm = MotorMap(kin.J_points, J_MJ)
    rng = np.random.default_rng(3)
    for _ in range(3):
        qpos = np.array(robot.stand_qpos)
        qpos[7:] += rng.normal(0.0, 0.1, len(qpos) - 7)
        kin.update(qpos, np.zeros(16), with_bias=False)
        np.testing.assert_array_equal(mm.update(), motor_map(kin.J_points, J_MJ))
        J_legs = kin.J_points.reshape(2, 6, 5)
        expected = np.zeros((10, N_VARS))
        expected[:5, :6], expected[5:, 6:] = J_legs[0].T, J_legs[1].T
        np.testing.assert_array_equal(mm.JT, expected)
