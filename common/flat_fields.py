"""Each message's arrays as flat named numbers, for plots (``left_foot_z``, ``left_knee``,
``tau_left_m1``, ``right_heel_fz``, ``com_vx``, ...): the ``/plot/**`` channels of the
recording (common/foxglove_view.py). Pure; names come from the robot model and the per-side
and per-contact orders of common/messages/indices.py.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from common.messages import CONTACT_POINTS, SIDES, Message, Reference, RobotState
from common.robot import MOTORS

FLAT_SCHEMA_PREFIX = "telelocomotion.flat."


_AXES = {2: ("x", "y"), 3: ("x", "y", "z"), 4: ("qw", "qx", "qy", "qz")}
_WRENCH = ("fx", "fy", "fz", "mx", "my", "mz")


def _qpos_names(model: mujoco.MjModel) -> list[str]:
    names = [""] * model.nq
    for j in range(model.njnt):
        adr, name = model.jnt_qposadr[j], model.joint(j).name
        if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
            for k, a in enumerate(("x", "y", "z", "qw", "qx", "qy", "qz")):
                names[adr + k] = f"base_{a}"
        else:
            names[adr] = name
    return names


def _qvel_names(model: mujoco.MjModel) -> list[str]:
    names = [""] * model.nv
    for j in range(model.njnt):
        adr, name = model.jnt_dofadr[j], model.joint(j).name
        if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
            for k, a in enumerate(("vx", "vy", "vz", "wx", "wy", "wz")):
                names[adr + k] = f"base_{a}"
        else:
            names[adr] = f"{name}_vel"
    return names


def _axes(field_name: str, n: int) -> tuple[str, ...]:
    base = _AXES.get(n)
    if base is None:
        return tuple(str(i) for i in range(n))
    return tuple("v" + a for a in base) if field_name.endswith("vel") else base


def _element_names(f: dataclasses.Field, model: mujoco.MjModel) -> list[str]:
    """The flat name of each element of array field ``f`` (C order)."""
    name, shape = f.name, f.metadata["shape"]
    stem = name.removesuffix("_pos").removesuffix("_vel").removesuffix("_quat")
    if name == "qpos":
        return _qpos_names(model)
    if name == "qvel":
        return _qvel_names(model)
    if name in ("motor_torque", "torque"):
        return [f"tau_{m}" for m in MOTORS]
    if name == "torso_rpy":
        return ["torso_roll", "torso_pitch", "torso_yaw"]
    if name.startswith("wrench"):
        return [f"{name}_{a}" for a in _WRENCH]
    if name.startswith("hwr_"):
        return [f"{name}_x", f"{name}_xdot"]
    if len(shape) == 1 and shape[0] in (2, 4) and f.metadata["dtype"].kind == "b":
        rows = SIDES if shape[0] == 2 else CONTACT_POINTS
        return [f"{r}_{name}" for r in rows]
    if len(shape) == 2:
        rows = SIDES if shape[0] == 2 else CONTACT_POINTS
        if name == "contact_force":
            return [f"{r}_f{a}" for r in rows for a in ("x", "y", "z")]
        return [f"{r}_{stem}_{a}" for r in rows for a in _axes(name, shape[1])]
    return [f"{stem}_{a}" for a in _axes(name, shape[0])]


@dataclass(frozen=True)
class FlatLayout:
    scalars: tuple[str, ...]
    arrays: tuple[tuple[str, tuple[str, ...]], ...]
    extra: tuple[str, ...]  # derived numbers (dcm_x, ...)

    def names(self) -> list[str]:
        return [*self.scalars, *(n for _, names in self.arrays for n in names), *self.extra]

    def flatten(self, msg: Message, omega: float) -> dict[str, Any]:
        """``msg`` as {name: number}; dcm = com + com_vel / omega where ``extra`` has it."""
        d = msg.__dict__
        out: dict[str, Any] = {name: d[name] for name in self.scalars}
        for field_name, names in self.arrays:
            out.update(zip(names, np.ravel(d[field_name]).tolist(), strict=True))
        if self.extra:
            dcm = d["com_pos"][:2] + d["com_vel"][:2] / omega
            out["dcm_x"], out["dcm_y"] = float(dcm[0]), float(dcm[1])
        return out


def flat_layout(cls: type[Message], model: mujoco.MjModel) -> FlatLayout:
    scalars, arrays = [], []
    for f in dataclasses.fields(cls):
        if "shape" in f.metadata:
            arrays.append((f.name, tuple(_element_names(f, model))))
        elif str(f.type).split("[")[0] != "dict":  # payloads and counters: not plottable
            scalars.append(f.name)
    extra = ("dcm_x", "dcm_y") if cls in (RobotState, Reference) else ()
    return FlatLayout(tuple(scalars), tuple(arrays), extra)


_JSON_TYPE = {"int": "integer", "float": "number", "bool": "boolean", "str": "string"}


def flat_schema(cls: type[Message], layout: FlatLayout) -> dict[str, Any]:
    props: dict[str, Any] = {}
    types = {f.name: str(f.type) for f in dataclasses.fields(cls)}
    for name in layout.scalars:
        props[name] = {"type": _JSON_TYPE[types[name]]}
    dtypes = {f.name: f.metadata["dtype"] for f in dataclasses.fields(cls) if "shape" in f.metadata}
    for field_name, names in layout.arrays:
        kind = "boolean" if dtypes[field_name].kind == "b" else "number"
        props.update((n, {"type": kind}) for n in names)
    for n in layout.extra:
        props[n] = {"type": "number"}
    return {"title": FLAT_SCHEMA_PREFIX + cls.KIND, "type": "object", "properties": props}
