"""The latest pilot and robot messages the reference core holds between ticks."""

from __future__ import annotations

import math
from dataclasses import dataclass

from common.messages import HumanState, RobotState

Vec = list[float]


@dataclass(slots=True)
class Inputs:
    """The newest HumanState and RobotState, when they came, and their vectors as float
    lists: read once per message, not once per use (the tick reads them many times)."""

    human: HumanState | None = None
    human_t: float = -math.inf
    h_com: Vec | None = None
    h_vel: Vec | None = None
    h_feet: list[Vec] | None = None
    robot: RobotState | None = None
    robot_t: float = -math.inf
    r_com: Vec | None = None
    r_vel: Vec | None = None
    r_feet: list[Vec] | None = None
    robot_ok: bool = False  # the robot's state is fresh this tick (set by the walking tick)

    def clear(self) -> None:
        """Nothing received yet."""
        self.human = self.robot = None
        self.h_com = self.h_vel = self.h_feet = self.r_com = self.r_vel = self.r_feet = None
        self.human_t = self.robot_t = -math.inf
        self.robot_ok = False

    def take(self, human: HumanState | None, robot: RobotState | None, t: float) -> bool:
        """This tick's messages (None: none arrived); True if a HumanState did."""
        if human is not None:
            self.human, self.human_t = human, t
            self.h_com = human.com_pos.tolist()
            self.h_vel = human.com_vel.tolist()
            self.h_feet = human.foot_pos.tolist()
        if robot is not None:
            self.robot, self.robot_t = robot, t
            self.r_com = robot.com_pos.tolist()
            self.r_vel = robot.com_vel.tolist()
            self.r_feet = robot.foot_pos.tolist()
        return human is not None

    def pilot_fresh(self, t: float, timeout: float) -> bool:
        return self.human is not None and (t - self.human_t) <= timeout

    def robot_fresh(self, t: float, timeout: float) -> bool:
        return self.robot is not None and (t - self.robot_t) <= timeout
