"""What Foxglove shows of a session: frames, a 3D scene and flat plot fields. Pure (no I/O).

The recorder writes these next to the recorded messages (docs/analysis.md, "Channels"):

- ``/tf``: ``foxglove.FrameTransforms``, every body of the MuJoCo model in its parent's
  frame (the torso in ``world``), from RobotState's qpos through mj_kinematics;
- ``/scene``: ``foxglove.SceneUpdate`` with the same RobotStates (both at most
  ``scene_hz`` in sim time): the feet (green in contact), CoM, DCM
  (on the ground), the planned foothold and the reference CoM (latest Reference), the
  controller's CoP and shifted foothold (latest ControllerStatus), the support polygon and
  one arrow per contact force;
- ``/robot_model``: ``foxglove.SceneUpdate`` once, the model's visual geoms as primitives
  locked to the body frames (the MJCF itself is an MCAP attachment);
- ``/plot/<topic>``: each 1 kHz message with its arrays as flat named numbers
  (``left_foot_z``, ``left_knee``, ``tau_left_m1``, ...), JSON.

Foxglove messages are protobuf (schemas and encoding from the foxglove-sdk package);
every timestamp is sim time, like the recording's log_time.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import foxglove.messages as fm
import mujoco
import numpy as np
import orjson

from common.flat_fields import FLAT_SCHEMA_PREFIX, flat_layout, flat_schema
from common.keys import Keys
from common.kinematics import WORLD_FRAME, Kinematics
from common.messages import (
    BY_KIND,
    ControllerStatus,
    Message,
    Reference,
    RobotState,
)
from common.recording import sim_time_ns
from common.robot import RobotModel

TF_TOPIC = "/tf"
SCENE_TOPIC = "/scene"
MODEL_TOPIC = "/robot_model"
PLOT_PREFIX = "/plot/"
FLAT_KINDS = (
    "HumanState",
    "HapticCommand",
    "Reference",
    "RobotState",
    "MotorCommand",
    "ControllerStatus",
)
CONTACT_MIN_N = 1.0  # a contact point pushing at least this hard is in the support polygon
FORCE_M_PER_N = 0.002  # arrow length per newton (the robot's weight: 0.31 m)

_FRAME_TRANSFORMS = fm.FrameTransforms.get_schema()
_SCENE_UPDATE = fm.SceneUpdate.get_schema()


@dataclass(frozen=True)
class SchemaDef:
    name: str
    encoding: str  # "protobuf" or "jsonschema"
    data: bytes
    message_encoding: str  # "protobuf" or "json"


FOXGLOVE_SCHEMAS = {
    s.name: SchemaDef(s.name, s.encoding, bytes(s.data), "protobuf")
    for s in (_FRAME_TRANSFORMS, _SCENE_UPDATE)
}


@dataclass(frozen=True)
class ViewMessage:
    topic: str
    schema: str  # a key of FoxgloveView.schemas
    data: bytes
    log_time_ns: int


# ----------------------------------------------------------------------------------------
# The view
# ----------------------------------------------------------------------------------------
def _ts(t: float) -> fm.Timestamp:
    ns = sim_time_ns(t)
    return fm.Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)


def _v3(p: Any) -> fm.Vector3:
    x, y, z = p.tolist() if isinstance(p, np.ndarray) else p
    return fm.Vector3(x=x, y=y, z=z)


def _quat(q: Any) -> fm.Quaternion:  # MuJoCo (w, x, y, z)
    w, x, y, z = q.tolist() if isinstance(q, np.ndarray) else q
    return fm.Quaternion(x=x, y=y, z=z, w=w)


_IDENTITY = (1.0, 0.0, 0.0, 0.0)


def _pose(p: Any, q: Any = _IDENTITY) -> fm.Pose:
    return fm.Pose(position=_v3(p), orientation=_quat(q))


def _color(r: float, g: float, b: float, a: float = 1.0) -> fm.Color:
    return fm.Color(r=r, g=g, b=b, a=a)


def _x_to(d: Any) -> tuple[float, float, float, float]:
    """The (w, x, y, z) rotation taking +x onto unit vector d (ArrowPrimitive points along x).

    Half-way quaternion: (1 + d.x, x cross d) normalised; plain floats (numpy's cross costs
    30 us a call)."""
    dx, dy, dz = d
    w, y, z = 1.0 + dx, -dz, dy  # x cross d = (0, -dz, dy)
    n = math.sqrt(w * w + y * y + z * z)
    if n < 1e-9:  # d = -x: half a turn about z
        return (0.0, 0.0, 0.0, 1.0)
    return (w / n, 0.0, y / n, z / n)


def _hull(points: np.ndarray) -> np.ndarray:
    """The contact points in order around their centroid (at most 4: the convex outline)."""
    if len(points) < 3:
        return points
    c = points.mean(axis=0)
    return points[np.argsort(np.arctan2(points[:, 1] - c[1], points[:, 0] - c[0]))]


# built once: each foxglove object costs about a microsecond to make
GREEN, GREY = _color(0.2, 0.8, 0.3, 0.9), _color(0.5, 0.5, 0.5, 0.6)
RED, BLUE, ORANGE = _color(0.9, 0.2, 0.2), _color(0.2, 0.4, 1.0), _color(1.0, 0.6, 0.1, 0.8)
YELLOW, PINK = _color(1.0, 0.85, 0.1, 0.9), _color(0.9, 0.5, 0.9, 0.8)
BLACK, RED_ORANGE = _color(0.1, 0.1, 0.1, 0.9), _color(1.0, 0.3, 0.1, 0.9)
COM_SIZE, DCM_SIZE = _v3((0.05,) * 3), _v3((0.04,) * 3)
REF_COM_SIZE, COP_SIZE = _v3((0.03,) * 3), _v3((0.025,) * 3)
FOOTHOLD_SIZE = _v3((0.06, 0.06, 0.004))
ORIGIN = _pose((0.0, 0.0, 0.0))


class FoxgloveView:
    """Turns recorded messages into Foxglove channels; keeps the latest Reference and
    ControllerStatus to draw with each RobotState."""

    def __init__(
        self, keys: Keys, robot: RobotModel, omega: float, scene_hz: float = 100.0
    ) -> None:
        self.keys = keys
        # /tf and /scene at most this often in sim time (0: every RobotState): a 3D view
        # needs no more, and they are most of the recorder's cost at full rate
        self._scene_period_ns = int(1e9 / scene_hz) if scene_hz > 0 else 0
        self._last_scene_ns = -(2**62)
        self.robot = robot
        self.omega = omega
        self.kin = Kinematics(robot)
        model = robot.model
        self._flat = {k: flat_layout(BY_KIND[k], model) for k in FLAT_KINDS}
        self.schemas: dict[str, SchemaDef] = dict(FOXGLOVE_SCHEMAS)
        for kind, layout in self._flat.items():
            name = FLAT_SCHEMA_PREFIX + kind
            data = orjson.dumps(flat_schema(BY_KIND[kind], layout))
            self.schemas[name] = SchemaDef(name, "jsonschema", data, "json")
        self._reference: Reference | None = None
        self._status: ControllerStatus | None = None
        # the foot's visual box (tello.xml), drawn green in contact
        is_box = model.geom_type == mujoco.mjtGeom.mjGEOM_BOX
        foot_box = np.flatnonzero(is_box & (model.geom_bodyid == robot.foot_body_ids[0]))
        self._foot_size = _v3(2 * model.geom_size[foot_box[0]])
        self._by_kind: dict[str, Callable[[str, Message], list[ViewMessage]]] = {
            "RobotState": self._robot_state,
            "Reference": self._remember,
            "ControllerStatus": self._remember,
        }

    # -- flat fields --------------------------------------------------------------------
    def plot_topic(self, topic: str) -> str:
        return PLOT_PREFIX + topic.removeprefix(self.keys.ns + "/")

    def flat(self, msg: Message) -> dict[str, Any]:
        return self._flat[msg.KIND].flatten(msg, self.omega)

    # -- per message --------------------------------------------------------------------
    def update(self, topic: str, msg: Message) -> list[ViewMessage]:
        """The Foxglove messages that ``msg`` (recorded on ``topic``) adds."""
        if msg.KIND not in self._flat:
            return []
        log = sim_time_ns(msg.t)
        out = [
            ViewMessage(
                self.plot_topic(topic),
                FLAT_SCHEMA_PREFIX + msg.KIND,
                orjson.dumps(self.flat(msg)),
                log,
            )
        ]
        handler = self._by_kind.get(msg.KIND)
        if handler is not None:
            out += handler(topic, msg)
        return out

    def _remember(self, topic: str, msg: Message) -> list[ViewMessage]:
        if isinstance(msg, Reference):
            self._reference = msg
        elif isinstance(msg, ControllerStatus):
            self._status = msg
        return []

    def _robot_state(self, topic: str, msg: Message) -> list[ViewMessage]:
        assert isinstance(msg, RobotState)
        log = sim_time_ns(msg.t)
        if msg.tick < 0 or log - self._last_scene_ns < self._scene_period_ns:
            return []
        self._last_scene_ns = log
        return [
            ViewMessage(TF_TOPIC, _FRAME_TRANSFORMS.name, self.transforms(msg).encode(), log),
            ViewMessage(SCENE_TOPIC, _SCENE_UPDATE.name, self.scene(msg).encode(), log),
        ]

    def transforms(self, msg: RobotState) -> fm.FrameTransforms:
        poses = self.kin.poses(msg.qpos)
        ts = _ts(msg.t)
        return fm.FrameTransforms(
            transforms=[
                fm.FrameTransform(
                    timestamp=ts,
                    parent_frame_id=parent,
                    child_frame_id=name,
                    translation=_v3(p),
                    rotation=_quat(q),
                )
                for name, parent, p, q in zip(
                    self.kin.names,
                    self.kin.parents,
                    poses.local_pos.tolist(),
                    poses.local_quat.tolist(),
                    strict=True,
                )
            ]
        )

    def scene(self, msg: RobotState) -> fm.SceneUpdate:
        ts = _ts(msg.t)
        contacts = self.kin.data.site_xpos[self.robot.contact_site_ids].copy()  # poses() ran
        fz = msg.contact_force[:, 2]
        on = fz > CONTACT_MIN_N

        def entity(id_: str, **prims: Any) -> fm.SceneEntity:
            return fm.SceneEntity(timestamp=ts, frame_id=WORLD_FRAME, id=id_, **prims)

        feet = [
            fm.CubePrimitive(
                pose=_pose(msg.foot_pos[s], msg.foot_quat[s]),
                size=self._foot_size,
                color=GREEN if on[2 * s : 2 * s + 2].any() else GREY,
            )
            for s in range(2)
        ]
        dcm = msg.com_pos[:2] + msg.com_vel[:2] / self.omega
        entities = [
            entity("feet", cubes=feet),
            entity("com", spheres=[fm.SpherePrimitive(pose=_pose(msg.com_pos),
                                                      size=COM_SIZE, color=RED)]),
            entity("dcm", spheres=[fm.SpherePrimitive(pose=_pose((dcm[0], dcm[1], 0.0)),
                                                      size=DCM_SIZE, color=BLUE)]),
        ]  # fmt: skip
        arrows = []
        for p, f in zip(contacts[on].tolist(), msg.contact_force[on].tolist(), strict=True):
            n = math.sqrt(f[0] ** 2 + f[1] ** 2 + f[2] ** 2)
            length = n * FORCE_M_PER_N
            arrows.append(
                fm.ArrowPrimitive(
                    pose=_pose(p, _x_to((f[0] / n, f[1] / n, f[2] / n))),
                    shaft_length=0.8 * length,
                    shaft_diameter=0.008,
                    head_length=0.2 * length,
                    head_diameter=0.02,
                    color=ORANGE,
                )
            )
        entities.append(entity("contact_forces", arrows=arrows))
        outline = _hull(contacts[on])
        entities.append(
            entity(
                "support_polygon",
                lines=[
                    fm.LinePrimitive(
                        type=fm.LinePrimitiveLineType.LineLoop,
                        pose=ORIGIN,
                        thickness=0.006,
                        points=[fm.Point3(x=float(p[0]), y=float(p[1]), z=0.001) for p in outline],
                        color=GREEN,
                    )
                ]
                if len(outline)
                else [],
            )
        )
        entities += self._planned(entity)
        return fm.SceneUpdate(entities=entities)

    def _planned(self, entity: Callable[..., fm.SceneEntity]) -> list[fm.SceneEntity]:
        """The latest Reference's foothold and CoM, the latest ControllerStatus's CoP and
        shifted foothold (none before the first of each arrives)."""
        out = []
        ref, status = self._reference, self._status
        if ref is not None:
            out.append(_foothold_marker(entity, "planned_foothold", ref.foothold, 0.002, YELLOW))
            out.append(
                entity(
                    "reference_com",
                    spheres=[
                        fm.SpherePrimitive(
                            pose=_pose(ref.com_pos),
                            size=REF_COM_SIZE,
                            color=PINK,
                        )
                    ],
                )
            )
        if status is not None:
            cop = status.cop
            prims: dict[str, Any] = {
                "spheres": [
                    fm.SpherePrimitive(
                        pose=_pose((cop[0], cop[1], 0.0)),
                        size=COP_SIZE,
                        color=BLACK,
                    )
                ]
            }
            out.append(entity("controller_cop", **prims))
            if ref is not None and np.any(status.foothold_shift):
                fh = ref.foothold + status.foothold_shift
                out.append(_foothold_marker(entity, "shifted_foothold", fh, 0.003, RED_ORANGE))
        return out

    # -- once ---------------------------------------------------------------------------
    def model_scene(self) -> ViewMessage:
        """The model's visual geoms as primitives, each entity locked to its body's frame."""
        model = self.robot.model
        by_body: dict[int, dict[str, list]] = {}
        for g in range(model.ngeom):
            body = int(model.geom_bodyid[g])
            if body == 0 or model.geom_group[g] > 2 or model.geom_rgba[g, 3] == 0:
                continue  # the floor, collision geoms (group 3), hidden ones
            prims = by_body.setdefault(body, {"cubes": [], "spheres": [], "cylinders": []})
            _geom_primitives(model, g, prims)
        entities = [
            fm.SceneEntity(
                timestamp=_ts(0.0),
                frame_id=model.body(b).name,
                id=f"body/{model.body(b).name}",
                frame_locked=True,
                **prims,
            )
            for b, prims in sorted(by_body.items())
        ]
        data = fm.SceneUpdate(entities=entities).encode()
        return ViewMessage(MODEL_TOPIC, _SCENE_UPDATE.name, data, 0)


def _geom_primitives(model: mujoco.MjModel, g: int, prims: dict[str, list]) -> None:
    kind, size = model.geom_type[g], model.geom_size[g]
    pos, quat = model.geom_pos[g], model.geom_quat[g]
    color = _color(*(float(c) for c in model.geom_rgba[g]))
    T = mujoco.mjtGeom
    if kind == T.mjGEOM_BOX:
        prims["cubes"].append(
            fm.CubePrimitive(pose=_pose(pos, quat), size=_v3(2 * size), color=color)
        )
    elif kind == T.mjGEOM_SPHERE:
        d = 2 * size[0]
        prims["spheres"].append(
            fm.SpherePrimitive(pose=_pose(pos, quat), size=_v3((d, d, d)), color=color)
        )
    elif kind in (T.mjGEOM_CYLINDER, T.mjGEOM_CAPSULE):
        d, h = 2 * size[0], 2 * size[1]
        prims["cylinders"].append(
            fm.CylinderPrimitive(
                pose=_pose(pos, quat), size=_v3((d, d, h)), bottom_scale=1.0, top_scale=1.0,
                color=color,
            )
        )  # fmt: skip
        if kind == T.mjGEOM_CAPSULE:  # the two caps
            rot = np.empty(9)
            mujoco.mju_quat2Mat(rot, quat)
            axis = rot.reshape(3, 3)[:, 2] * size[1]
            for sign in (1.0, -1.0):
                prims["spheres"].append(
                    fm.SpherePrimitive(
                        pose=_pose(pos + sign * axis, quat), size=_v3((d, d, d)), color=color
                    )
                )


def _foothold_marker(entity: Callable[..., Any], name: str, fh: Any, z: float, color: Any) -> Any:
    """A flat disc at the foothold (world x, y), ``z`` above the ground."""
    return entity(
        name,
        cylinders=[
            fm.CylinderPrimitive(pose=_pose((fh[0], fh[1], z)), size=FOOTHOLD_SIZE, color=color)
        ],
    )
