"""The matrix's stop figure on hand-made traces (deploy/matrix.py, stop_overshoot)."""

from __future__ import annotations

import numpy as np
import pytest

from deploy.matrix import stop_overshoot
from deploy.metrics import error_parts
from services.pilot.scenario import TargetTrajectory, load_scenario


def _trace(t_end: float) -> np.ndarray:
    return np.arange(0.0, t_end, 0.001)


def test_overshoot_counts_only_past_the_last_stop_in_the_direction_of_travel() -> None:
    # velocity-tracking: 3 s in place, 2 m at 0.1, 2 m at 0.2, 2 m at 0.3 m/s, then 3 s of
    # stop: the target stops at 3 + 20 + 10 + 6.667 = 39.667 s, at x = 6.0 m
    target = TargetTrajectory(load_scenario("velocity-tracking"))
    t = _trace(42.0)
    x = np.where(t < 39.667, 6.5, 6.0)  # ahead before the stop: not counted
    x[np.searchsorted(t, 40.5)] = 6.08  # 8 cm past the target after it stopped
    assert stop_overshoot(target, t, x) == pytest.approx(0.08, abs=1e-9)
    # short of the target after the stop: no overshoot
    assert stop_overshoot(target, t, np.full_like(t, 5.9)) == 0.0
    # a run that ends before the stop has no figure
    assert stop_overshoot(target, _trace(30.0), np.zeros(30000)) is None


def test_overshoot_of_a_backward_then_forward_scenario_is_forward() -> None:
    # backward: -0.15 m/s for 2 m, stand, +0.15 m/s for 2 m back to 0, then stop: the last
    # moving segment goes forward, so going past 0 forward is the overshoot
    target = TargetTrajectory(load_scenario("backward"))
    t = _trace(target.end_t + 1.0)
    t_stop = target.starts[-1][0]
    x = np.where(t >= t_stop + 0.5, 0.05, -0.5)
    assert stop_overshoot(target, t, x) == pytest.approx(0.05, abs=1e-9)
    assert stop_overshoot(target, t, x - 0.1) == 0.0  # it stopped 5 cm short


def test_the_report_finds_the_same_overshoot_from_the_recorded_segments() -> None:
    from deploy.metrics import stop_overshoot

    class _Robot(dict):  # the two things the report reads of a Series: t and com_pos
        def __init__(self, t: np.ndarray, x: np.ndarray) -> None:
            super().__init__(com_pos=np.stack([x, 0 * x, 0 * x], axis=1))
            self.t = t

        def __len__(self) -> int:
            return len(self.t)

    t = _trace(12.0)
    x = 1.0 + np.where(t < 9.0, 0.3 * np.clip(t - 3.0, 0.0, None), 2.0)  # starts at x 1.0
    x[np.searchsorted(t, 10.2)] = 1.0 + 2.07  # 7 cm past the stop at 2.0, after it
    segments = [
        {"target_mps": 0.0, "t0": 0.0, "t1": 3.0, "target_x": 0.0},
        {"target_mps": 0.3, "t0": 3.0, "t1": 9.667, "target_x": 0.0},
        {"target_mps": 0.0, "t0": 9.667, "t1": None, "target_x": 2.0},
    ]
    assert stop_overshoot(segments, _Robot(t, x)) == pytest.approx(0.07, abs=1e-9)
    assert stop_overshoot(segments[:2], _Robot(t, x)) is None  # no segment after the stop


def test_matrix_settings_are_split_per_service_and_a_malformed_one_fails_before_any_run(
    tmp_path,
) -> None:
    from deploy.closed_loop import SERVICES
    from deploy.matrix import run_matrix, split_sets

    got = split_sets(["reference.foothold.dsp_model=constant_velocity", "all.record.every=1"])
    assert got[0] == ("reference", "foothold.dsp_model=constant_velocity")
    assert got[1:] == [(name, "record.every=1") for name in SERVICES]
    for bad in ("reference", "reference.foothold", "nosuch.x=1", "all.foothold.x=1"):
        with pytest.raises(ValueError, match=bad.split("=")[0].split(".")[0]):
            split_sets([bad])
    with pytest.raises(ValueError, match="SERVICE"):
        run_matrix(1, ["velocity-tracking"], out=tmp_path, sets=["nonsense"])
    assert not any(tmp_path.iterdir())


def test_matrix_config_file_reaches_every_run_before_the_sets_and_a_missing_one_fails(
    tmp_path, capsys
) -> None:
    import argparse
    import json
    from pathlib import Path

    from deploy.matrix import add_arguments, main

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    profile = Path(__file__).resolve().parents[1] / "deploy" / "profiles" / "land-with-pilot.toml"
    common = ["--pilots", "1", "--scenarios", "stand", "--max-s", "0.05", "--quiet"]
    args = parser.parse_args(
        [*common, "--out", str(tmp_path / "ok"), "--config", str(profile),
         "--set", "controller.blend.duration=0.04"]
    )  # fmt: skip
    assert main(args) == 0
    meta = json.loads((tmp_path / "ok" / "matrix.json").read_text())["meta"]
    assert meta["sets"][0] == "controller.swing.touchdown_descent=0.0"
    assert meta["sets"][-1] == "controller.blend.duration=0.04"  # the --set comes last: it wins
    args = parser.parse_args([*common, "--out", str(tmp_path / "no"), "--config", "/no/such.toml"])
    assert main(args) == 2
    assert "/no/such.toml: no such file" in capsys.readouterr().err
    assert not (tmp_path / "no").exists()


def test_error_parts_split_a_gain_from_what_is_off_its_shape() -> None:
    t = np.arange(0.0, 7.6, 0.001)  # whole periods of both
    ref = 0.02 * np.sin(2.0 * np.pi * t / 0.76)
    off = 0.01 * np.sin(2.0 * np.pi * t / 0.19)  # uncorrelated with ref over whole periods
    p = error_parts(1.8 * ref + off + 0.003, ref)
    assert p["gain"] == pytest.approx(1.8, abs=1e-3)
    assert p["mean"] == pytest.approx(0.003, abs=1e-6)
    assert p["amplitude_rms"] == pytest.approx(0.8 * ref.std(), rel=1e-3)
    assert p["residual_rms"] == pytest.approx(off.std(), rel=1e-3)
    assert p["rms"] ** 2 == pytest.approx(
        p["mean"] ** 2 + p["amplitude_rms"] ** 2 + p["residual_rms"] ** 2, rel=1e-3
    )
