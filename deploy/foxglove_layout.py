"""The Foxglove layout shipped in deploy/foxglove/layout.json: a 3D view of the robot and plots
of the paper's figures (speed tracking, DCM, haptic force), over the recorder's channels.

Built with the foxglove-sdk layout classes so the JSON is the app's own format;
``python -m deploy.foxglove_layout`` rewrites the file (tests check it is up to date).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import foxglove.layouts as fl

from common.foxglove_view import MODEL_TOPIC, SCENE_TOPIC

LAYOUT_FILE = Path(__file__).resolve().parent / "foxglove" / "layout.json"
ROBOT, HUMAN, REF = "/plot/robot/state", "/plot/human/state", "/plot/reference"
HAPTIC_SENT, HAPTIC = "/plot/human/haptic_sent", "/plot/human/haptic"


def _plot(title: str, ylabel: str, *series: tuple[str, str]) -> fl.PlotPanel:
    return fl.PlotPanel(
        title=title,
        config=fl.PlotConfig(
            paths=[
                # receiveTime is the MCAP log_time: sim time (docs/analysis.md, time base)
                fl.PlotSeries(value=path, label=label, enabled=True, timestamp_method="receiveTime")
                for path, label in series
            ],
            y_axis_label=ylabel,
            show_legend=True,
            legend_display="top",
            is_synced=True,
        ),
    )


def layout() -> fl.Layout:
    three_d = fl.ThreeDeePanel(
        title="Tello",
        config=fl.ThreeDeeConfig(
            follow_tf="torso",
            follow_mode="follow-position",
            topics={
                MODEL_TOPIC: fl.BaseRendererSceneUpdateTopicSettings(visible=True),
                SCENE_TOPIC: fl.BaseRendererSceneUpdateTopicSettings(visible=True),
            },
        ),
    )
    speed = _plot(
        "speed tracking (Fig. 6)", "m/s",
        (f"{ROBOT}.com_vx", "robot CoM vx"),
        (f"{REF}.com_vx", "reference CoM vx"),
        (f"{HUMAN}.com_vx", "pilot CoM vx"),
    )  # fmt: skip
    dcm = _plot(
        "DCM (Fig. 7)", "m",
        (f"{ROBOT}.dcm_x", "robot DCM x"),
        (f"{REF}.dcm_x", "reference DCM x"),
        (f"{ROBOT}.dcm_y", "robot DCM y"),
        (f"{REF}.dcm_y", "reference DCM y"),
    )  # fmt: skip
    haptic = _plot(
        "haptic force on the pilot (Fig. 7)", "N",
        (f"{HAPTIC_SENT}.force_x", "sent Fx (sagittal)"),
        (f"{HAPTIC_SENT}.force_y", "sent Fy (frontal)"),
        (f"{HAPTIC}.force_x", "commanded Fx"),
    )  # fmt: skip
    feet = _plot(
        "feet z", "m",
        (f"{ROBOT}.left_foot_z", "robot left"),
        (f"{ROBOT}.right_foot_z", "robot right"),
        (f"{HUMAN}.left_foot_z", "pilot left"),
        (f"{HUMAN}.right_foot_z", "pilot right"),
    )  # fmt: skip
    plots = fl.SplitContainer(
        direction="column",
        items=[fl.SplitItem(content=p) for p in (speed, dcm, haptic, feet)],
    )
    return fl.Layout(
        content=fl.SplitContainer(
            direction="row",
            items=[fl.SplitItem(proportion=1, content=three_d), fl.SplitItem(content=plots)],
        )
    )


def layout_json() -> str:
    return json.dumps(json.loads(layout().to_json()), indent=1) + "\n"  # diffable


def main() -> int:
    LAYOUT_FILE.write_text(layout_json())
    print(LAYOUT_FILE)
    return 0


if __name__ == "__main__":
    sys.exit(main())
