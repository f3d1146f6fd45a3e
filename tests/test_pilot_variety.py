"""Pilot variety: the body and gait as parameters, the seeded draw, and the matrix command."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import pytest

from common.config import ConfigError, config_sources, load
from deploy.matrix import add_arguments, main, markdown, pilot_dsps, run_matrix, write
from services.pilot.config import PilotConfig
from services.pilot.node import make_core
from services.pilot.resolve import RANGES
from services.pilot.scenario import load_scenario
from services.pilot.variety import DRAW_RANGES, NOISE_DEFAULTS, SWING_HALF, draw_pilot
from services.reference.config import ReferenceConfig

SEEDS = range(12)


def _core(*sets: str, scenario: str | None = None):
    over = list(sets) + ([f'pilot.scenario="{scenario}"'] if scenario else [])
    return make_core(load(PilotConfig, overrides=over, env={}))


# -- the draw -------------------------------------------------------------------------------
def test_draws_are_in_range_reproducible_and_varied() -> None:
    draws = [draw_pilot(s) for s in SEEDS]
    assert draws == [draw_pilot(s) for s in SEEDS]  # a seed is a fixed pilot
    assert len({(d.lip_height, d.mass, d.t_ssp) for d in draws}) == len(draws)
    for d in draws:
        for name in ("lip_height", "mass", "t_ssp", "t_dsp", "foot_width", "lateral_gain"):
            lo, hi = DRAW_RANGES[name]
            assert lo <= getattr(d, name) <= hi, (d.seed, name)
        lo, hi = d.swing_height
        assert hi - lo == pytest.approx(2 * SWING_HALF, abs=1.5e-3)
        assert 0.04 <= lo <= hi <= 0.09
    # the draw ranges are inside what the pilot accepts
    for name, key in (
        ("lip_height", "human.lip_height"),
        ("mass", "human.mass"),
        ("t_ssp", "pilot.gait.t_ssp"),
        ("t_dsp", "pilot.gait.t_dsp"),
        ("foot_width", "human.foot_width"),
        ("sagittal_stiffness", "body.sagittal_stiffness"),
        ("lateral_gain", "body.lateral_gain"),
        ("ankle_gain", "body.ankle_gain"),
    ):
        assert RANGES[key][0] <= DRAW_RANGES[name][0] <= DRAW_RANGES[name][1] <= RANGES[key][1]
    with pytest.raises(ValueError):
        draw_pilot(-1)


@pytest.mark.parametrize("seed", [0, 1, 5])
def test_overrides_load_into_pilot_and_reference(seed: int) -> None:
    d = draw_pilot(seed)
    over = d.overrides()
    assert set(over) == {"pilot", "reference"}
    pcfg = load(PilotConfig, overrides=over["pilot"], env={})
    assert pcfg.seed == seed
    core = make_core(pcfg)
    p, g = core.body.p, core.scenario.gait
    assert (p.lip_height, p.mass, p.foot_width) == (d.lip_height, d.mass, d.foot_width)
    assert (p.sagittal_stiffness, p.lateral_gain, p.ankle_gain) == (
        d.sagittal_stiffness,
        d.lateral_gain,
        d.ankle_gain,
    )
    for name, default in NOISE_DEFAULTS.items():
        assert getattr(p, name) == pytest.approx(default * d.noise_scale, rel=1e-3)
    assert (g.t_ssp, g.t_dsp, g.swing_height) == (d.t_ssp, d.t_dsp, d.swing_height)
    # what the scenario sets and the draw does not stays the scenario's
    sc = load_scenario("velocity-tracking").gait
    assert (g.t_ssp_jitter, g.long_dsp_prob) == (sc.t_ssp_jitter, sc.long_dsp_prob)
    # the reference gets what an operator types in, and never the gait
    rcfg = load(ReferenceConfig, overrides=over["reference"], env={})
    assert (rcfg.human.lip_height, rcfg.human.mass) == (d.lip_height, d.mass)
    assert all(o.split("=")[0] in ("human.lip_height", "human.mass") for o in over["reference"])


# -- config of the body and gait -----------------------------------------------------------
def test_gait_overrides_leave_the_scenario_values_they_do_not_set() -> None:
    base = _core(scenario="long-dsp").scenario.gait
    g = _core("pilot.gait.t_ssp=0.25", scenario="long-dsp").scenario.gait
    assert g.t_ssp == 0.25
    assert (g.t_dsp, g.long_dsp_prob, g.long_dsp_s) == (
        base.t_dsp,
        base.long_dsp_prob,
        base.long_dsp_s,
    )
    g = _core("pilot.gait.swing_height=[0.05, 0.06]", "pilot.gait.t_dsp=0.12").scenario.gait
    assert (g.swing_height, g.t_dsp) == ((0.05, 0.06), 0.12)


@pytest.mark.parametrize(
    ("override", "words"),
    [
        ("pilot.gait.t_ssp=0.4", ["pilot.gait.t_ssp", "0.22-0.35 s", "override"]),
        ("pilot.gait.t_dsp=0.02", ["pilot.gait.t_dsp", "0.05-0.15 s"]),
        ("pilot.gait.swing_height=[0.03, 0.05]", ["pilot.gait.swing_height", "0.04-0.09 m"]),
        ("pilot.gait.swing_height=[0.07, 0.05]", ["pilot.gait.swing_height", "low <= high"]),
        ("human.lip_height=1.3", ["human.lip_height", "0.95-1.15 m"]),
        ("human.mass=50", ["human.mass", "60-95 kg"]),
        ("human.foot_width=0.4", ["human.foot_width"]),
        ("body.lateral_gain=1.5", ["body.lateral_gain", "0.75-1.25"]),
        ("body.sagittal_stiffness=100", ["body.sagittal_stiffness", "N/m"]),
        ("body.z_noise=0.01", ["body.z_noise"]),
    ],
)
def test_out_of_range_values_name_key_source_and_range(override: str, words: list[str]) -> None:
    with pytest.raises(ConfigError) as exc:
        _core(override)
    for w in words:
        assert w in str(exc.value)


def test_loader_refuses_unknown_gait_keys_and_wrong_types() -> None:
    with pytest.raises(ConfigError, match=r"pilot\.gait\.t_swing"):
        load(PilotConfig, overrides=["pilot.gait.t_swing=0.3"], env={})
    with pytest.raises(ConfigError, match=r"pilot\.gait\.t_ssp"):
        load(PilotConfig, overrides=['pilot.gait.t_ssp="fast"'], env={})


def test_config_sources_name_where_each_key_came_from() -> None:
    cfg = load(PilotConfig, overrides=["human.mass=80"], env={})
    assert config_sources(cfg) == {"human.mass": "override 'human.mass=80'"}
    cfg = load(PilotConfig, env={"TELE_PILOT__GAIT__T_DSP": "0.1"})
    assert config_sources(cfg) == {
        "pilot.gait.t_dsp": "environment variable TELE_PILOT__GAIT__T_DSP"
    }
    assert config_sources(PilotConfig()) == {}


def _scenario_file(tmp_path: Path, body: str, gait: str = "t_ssp = 0.30") -> str:
    path = tmp_path / "custom.toml"
    path.write_text(
        f'name = "custom"\nduration_s = 5.0\n[gait]\n{gait}\n[body]\n{body}\n'
        "[[segments]]\nspeed = 0.0\nduration_s = 5.0\n"
    )
    return str(path)


def test_scenario_body_table_under_the_config(tmp_path: Path) -> None:
    path = _scenario_file(tmp_path, "mass = 90.0\nlip_height = 1.1\nsagittal_stiffness = 3000.0")
    p = _core(scenario=path).body.p
    assert (p.mass, p.lip_height, p.sagittal_stiffness) == (90.0, 1.1, 3000.0)
    p = _core("human.mass=70", "body.sagittal_stiffness=5000", scenario=path).body.p
    assert (p.mass, p.lip_height, p.sagittal_stiffness) == (70.0, 1.1, 5000.0)
    with pytest.raises(ConfigError, match=r"\[body\]\.height"):
        load_scenario(_scenario_file(tmp_path, "height = 1.0"))
    with pytest.raises(ConfigError, match=r"human.mass \(scenario .*\[body\]\).*60-95 kg"):
        _core(scenario=_scenario_file(tmp_path, "mass = 120.0"))
    with pytest.raises(ConfigError, match=r"pilot.gait.t_ssp \(scenario .*\[gait\]\)"):
        _core(scenario=_scenario_file(tmp_path, "mass = 80.0", gait="t_ssp = 0.5"))


# -- the closed loop and the matrix, without running ---------------------------------------
def test_run_scenario_refuses_unknown_services() -> None:
    from deploy.closed_loop import run_scenario

    with pytest.raises(ValueError, match="gateway"):
        run_scenario("stand", max_s=0.01, overrides={"gateway": ["seed=1"]})


def test_matrix_refuses_an_unknown_scenario_before_any_run() -> None:
    with pytest.raises(ConfigError):
        run_matrix(1, ["no-such-scenario"])
    with pytest.raises(ValueError, match="first-pilot -1"):
        run_matrix(1, ["stand"], first_pilot=-1)


def test_matrix_runs_the_seeds_from_the_first_pilot_on(tmp_path: Path) -> None:
    rows = run_matrix(2, ["stand"], max_s=0.05, jobs=1, first_pilot=30)
    assert [r["seed"] for r in rows] == [30, 31]
    assert rows[0]["pilot"] == draw_pilot(30).summary()


def test_markdown_rows_and_strict_json(tmp_path: Path) -> None:
    pilot = draw_pilot(0).summary()
    rows = [
        {
            "seed": 0,
            "scenario": "stand",
            "pilot": pilot,
            "fell": True,
            "fall_t": 3.25,
            "done": False,
            "walked_m": 0.5,
            "x_end_m": 0.4,
            "target_end_m": 0.0,
            "touchdown_sync_ms": {"p50": float("nan"), "n": 0},
            "dcm_err_rms": {"sagittal": 0.01, "frontal": 0.02},
            "sim_s": 3.25,
        },
        {"seed": 1, "scenario": "stand", "pilot": draw_pilot(1).summary(), "error": "boom"},
    ]
    md = markdown(rows)
    assert "| 0 | 1.016 | 73.1 |" in md and "yes, 3.25 s" in md and "error: boom" in md
    assert "1 of 1 runs fell; 1 runs failed to run" in md
    meta = {"mode": "lockstep", "pilots": 2, "scenarios": ["stand"]}
    js, md_path = write(rows, tmp_path, meta)
    data = json.loads(js.read_text(), parse_constant=lambda c: pytest.fail(f"{c} in JSON"))
    assert data["rows"][0]["touchdown_sync_ms"]["p50"] is None
    assert "| 0 | 1.016 |" in md_path.read_text()


def test_pilot_dsps_from_reference_events() -> None:
    def ev(kind: str, source: str, tick: int) -> dict:
        return {"kind": kind, "source": source, "tick": tick, "payload": {}}

    events = [
        ev("step_start", "reference", 600),
        ev("step_start", "controller", 601),
        ev("touchdown", "reference", 850),
        ev("touchdown", "controller", 870),
        ev("step_start", "reference", 930),
        ev("touchdown", "reference", 1180),
    ]
    assert pilot_dsps(events, 0.001) == [(0.0, 0.6), (0.85, 0.93)]


# -- one real matrix ---------------------------------------------------------------------------
@pytest.mark.slow
def test_matrix_command_two_pilots_step_in_place(tmp_path: Path) -> None:
    p = argparse.ArgumentParser()
    add_arguments(p)
    argv = ["--pilots", "2", "--scenarios", "step-in-place", "--max-s", "3", "--jobs", "2"]
    args = p.parse_args([*argv, "--out", str(tmp_path), "--quiet"])
    assert main(args) == 0
    data = json.loads((tmp_path / "matrix.json").read_text())
    rows = data["rows"]
    assert [(r["seed"], r["scenario"]) for r in rows] == [
        (0, "step-in-place"),
        (1, "step-in-place"),
    ]
    for r, seed in zip(rows, (0, 1), strict=True):
        assert r["error"] == ""
        assert r["pilot"]["mass"] == draw_pilot(seed).mass
        assert r["fell"] is False and r["sim_s"] == pytest.approx(3.0, abs=0.01)
        assert r["robot_touchdowns"] >= 3  # it stepped
        assert r["touchdown_sync_ms"]["n"] >= 3 and 0 <= r["touchdown_sync_ms"]["p50"] < 250
        for v in r["dcm_err_rms"].values():
            assert math.isfinite(v) and 0 < v < 0.2
        assert abs(r["x_end_m"]) < 0.2
        lo, hi = r["pilot_dsp_longest"]
        assert 0.02 < hi - lo < 0.3 and 0.5 < lo < 3.0
    md = (tmp_path / "matrix.md").read_text()
    assert md.count("| step-in-place |") == 2
