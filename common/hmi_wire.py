"""The HMI wire: UDP datagrams between the cRIO (or the virtual pilot) and the gateway.

Two codecs (DESIGN section 6, byte tables and hex examples in docs/protocol.md):

- ``tele-v1``: the native format. Magic ``TLM1``, version, kind, flags, seq (u32), cRIO
  time (f64), the HumanState fields as little-endian float32, CRC-32 (zlib/IEEE) over
  everything before it. The haptic reply echoes seq and time and carries force, limits
  and flags, with its own CRC-32.
- ``tello-hmi``: the packed float32 layouts the Tello lab's controller reads from its
  cRIO. Inbound 40 float32 + one 8-bit additive checksum (161 bytes); outbound 12 float32,
  either followed by a 49th checksum byte (``clean``, our default) or with the sum of
  bytes 0-43 added into byte 44 (``legacy``, the lab code's quirk).

This module is shared by the gateway and the pilot (no service imports another). It is
pure: bytes in, dataclasses out. Structural problems raise ``WireError`` with a ``reason``
from ``WIRE_REASONS``; value checks (finite, in range, seq order) are the gateway's.
"""

from __future__ import annotations

import operator
import struct
import zlib
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from common.messages import LEFT, RIGHT

CodecName = Literal["tele-v1", "tello-hmi"]
ChecksumVariant = Literal["clean", "legacy"]
CODECS: tuple[str, ...] = ("tele-v1", "tello-hmi")

# Reasons a datagram is refused by a decoder (the gateway adds source, nonfinite, range,
# duplicate, reordered).
WIRE_REASONS = ("size", "magic", "version", "kind", "checksum")


class WireError(ValueError):
    """A datagram that is not a packet of the expected codec; ``reason`` in WIRE_REASONS."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


# ----------------------------------------------------------------------------------------
# Decoded packets
# ----------------------------------------------------------------------------------------
def _z(*shape: int) -> np.ndarray:
    return field(default_factory=lambda: np.zeros(shape))  # type: ignore[return-value]


@dataclass(slots=True)
class HmiSample:
    """One cRIO sample, codec-independent (HMI frame, metres, seconds; rows LEFT, RIGHT).

    ``seq`` is None for tello-hmi (no sequence number on that wire); ``contact`` is None
    when the packet does not carry contact flags (the gateway derives them from foot z).
    """

    time: float = 0.0
    seq: int | None = None
    com_pos: np.ndarray = _z(2)
    com_vel: np.ndarray = _z(2)
    cop: np.ndarray = _z(2)
    torso_rpy: np.ndarray = _z(3)
    foot_pos: np.ndarray = _z(2, 3)
    foot_vel: np.ndarray = _z(2, 3)
    wrench: np.ndarray = _z(6)
    contact: tuple[bool, bool] | None = None
    rotation: np.ndarray | None = None  # tello-hmi: torso rotation matrix (3x3)
    arms: np.ndarray | None = None  # tello-hmi: 8 arm joint angles (TELLO_ARMS order)
    dsp_trigger: float = 0.0  # tello-hmi: DSP_ctrl_trigger_val
    values: np.ndarray | None = None  # every float of the packet as decoded (for checks)

    @classmethod
    def from_values(cls, time: float, seq: int | None, values: np.ndarray) -> HmiSample:
        """A sample whose vectors are views of ``values``, in TELE_STATE_FIELDS order."""
        return cls(
            time=time,
            seq=seq,
            com_pos=values[0:2],
            com_vel=values[2:4],
            cop=values[4:6],
            torso_rpy=values[6:9],
            foot_pos=values[9:15].reshape(2, 3),
            foot_vel=values[15:21].reshape(2, 3),
            wrench=values[21:27],
            values=values,
        )


@dataclass(slots=True)
class HapticReply:
    """The gateway's answer: force on the pilot's torso [N] (x sagittal, y frontal)."""

    seq: int = 0  # tele-v1: seq of the state packet answered
    time: float = 0.0  # tele-v1: cRIO time of the state packet answered
    force: np.ndarray = _z(2)
    limits: np.ndarray = _z(2)
    flags: int = 0  # HapticFlags (tele-v1 only)
    # tello-hmi only (sent as the lab code expects; not used by tele-v1)
    moment: np.ndarray = _z(2)  # my, mz
    moment_limits: np.ndarray = _z(2)
    gain: float = 1.0
    tare: float = 0.0
    ff: float = 0.0
    tare_arms: float = 0.0


# ----------------------------------------------------------------------------------------
# tele-v1
# ----------------------------------------------------------------------------------------
TELE_MAGIC = b"TLM1"
TELE_VERSION = 1
KIND_STATE = 1
KIND_HAPTIC = 2

# State flags (u16)
STATE_CONTACT_LEFT = 1 << 0
STATE_CONTACT_RIGHT = 1 << 1
STATE_CONTACT_VALID = 1 << 2  # contact bits are measured (else: derive from foot z)

# Float32 block of a tele-v1 state packet, in order.
TELE_STATE_FIELDS: tuple[tuple[str, tuple[int, ...]], ...] = (
    ("com_pos", (2,)),
    ("com_vel", (2,)),
    ("cop", (2,)),
    ("torso_rpy", (3,)),
    ("foot_pos", (2, 3)),
    ("foot_vel", (2, 3)),
    ("wrench", (6,)),
)
TELE_STATE_NFLOAT = 27
_TELE_STATE_VALUES = operator.attrgetter(*(name for name, _ in TELE_STATE_FIELDS))
_TELE_HEAD = struct.Struct("<4sBBHId")  # magic, version, kind, flags, seq, time: 20 bytes
_TELE_STATE = struct.Struct(f"<4sBBHId{TELE_STATE_NFLOAT}f")  # 128 bytes
_TELE_HAPTIC = struct.Struct("<4sBBHId4f")  # 36 bytes
_CRC = struct.Struct("<I")
TELE_STATE_SIZE = _TELE_STATE.size + 4  # 132
TELE_HAPTIC_SIZE = _TELE_HAPTIC.size + 4  # 40


def crc32(data: bytes | memoryview) -> int:
    """CRC-32 (IEEE 802.3, zlib's: reflected, poly 0xEDB88320, init/xorout 0xFFFFFFFF)."""
    return zlib.crc32(data) & 0xFFFFFFFF


def _tele_check(data: bytes, size: int, kind: int) -> None:
    if len(data) != size:
        raise WireError("size", f"tele-v1 kind {kind}: {len(data)} bytes, expected {size}")
    if data[:4] != TELE_MAGIC:
        raise WireError("magic", f"tele-v1: magic {bytes(data[:4])!r}, expected {TELE_MAGIC!r}")
    if data[4] != TELE_VERSION:
        raise WireError("version", f"tele-v1: version {data[4]}, expected {TELE_VERSION}")
    if data[5] != kind:
        raise WireError("kind", f"tele-v1: packet kind {data[5]}, expected {kind}")
    (want,) = _CRC.unpack_from(data, size - 4)
    got = crc32(memoryview(data)[: size - 4])
    if got != want:
        raise WireError("checksum", f"tele-v1: CRC-32 {got:#010x}, packet says {want:#010x}")


def encode_state_tele(s: HmiSample) -> bytes:
    flags = 0
    if s.contact is not None:
        flags |= STATE_CONTACT_VALID
        flags |= STATE_CONTACT_LEFT if s.contact[LEFT] else 0
        flags |= STATE_CONTACT_RIGHT if s.contact[RIGHT] else 0
    floats: list[float] = []
    for value in _TELE_STATE_VALUES(s):
        floats += np.asarray(value, dtype=float).ravel().tolist()
    body = _TELE_STATE.pack(
        TELE_MAGIC,
        TELE_VERSION,
        KIND_STATE,
        flags,
        (s.seq or 0) & 0xFFFFFFFF,
        float(s.time),
        *floats,
    )
    return body + _CRC.pack(crc32(body))


def decode_state_tele(data: bytes) -> HmiSample:
    _tele_check(data, TELE_STATE_SIZE, KIND_STATE)
    _magic, _v, _k, flags, seq, t = _TELE_HEAD.unpack_from(data, 0)
    values = np.frombuffer(data, dtype="<f4", count=TELE_STATE_NFLOAT, offset=20).astype(float)
    values.flags.writeable = False  # a decoded packet is read-only (its fields are views)
    out = HmiSample.from_values(t, seq, values)
    if flags & STATE_CONTACT_VALID:
        out.contact = (bool(flags & STATE_CONTACT_LEFT), bool(flags & STATE_CONTACT_RIGHT))
    return out


def encode_haptic_tele(r: HapticReply) -> bytes:
    body = _TELE_HAPTIC.pack(
        TELE_MAGIC,
        TELE_VERSION,
        KIND_HAPTIC,
        int(r.flags) & 0xFFFF,
        int(r.seq) & 0xFFFFFFFF,
        float(r.time),
        float(r.force[0]),
        float(r.force[1]),
        float(r.limits[0]),
        float(r.limits[1]),
    )
    return body + _CRC.pack(crc32(body))


def decode_haptic_tele(data: bytes) -> HapticReply:
    _tele_check(data, TELE_HAPTIC_SIZE, KIND_HAPTIC)
    _m, _v, _k, flags, seq, t, fx, fy, lx, ly = _TELE_HAPTIC.unpack_from(data, 0)
    return HapticReply(
        seq=seq, time=t, force=np.array([fx, fy]), limits=np.array([lx, ly]), flags=flags
    )


# ----------------------------------------------------------------------------------------
# tello-hmi
# ----------------------------------------------------------------------------------------
TELLO_STATE_NAMES: tuple[str, ...] = (
    "t", "xH", "dxH", "pxH", "yH", "dyH", "pyH",
    "r11", "r21", "r31", "r12", "r22", "r32", "r13", "r23", "r33",
    "roll", "pitch", "yaw",
    "fxH_R", "fyH_R", "fzH_R", "fxH_L", "fyH_L", "fzH_L",
    "fdxH_R", "fdyH_R", "fdzH_R", "fdxH_L", "fdyH_L", "fdzH_L",
    "r_elbow", "r_shoulder_pitch", "r_shoulder_roll", "r_shoulder_yaw",
    "l_shoulder_pitch", "l_shoulder_roll", "l_shoulder_yaw", "l_elbow",
    "DSP_ctrl_trigger_val",
)  # fmt: skip
TELLO_ARMS = TELLO_STATE_NAMES[31:39]
TELLO_HAPTIC_NAMES: tuple[str, ...] = (
    "fx", "fy", "my", "mz", "fx_lim", "fy_lim", "my_lim", "mz_lim",
    "gain", "tare", "ff", "tare_arms",
)  # fmt: skip
TELLO_STATE_NFLOAT = 40
TELLO_STATE_SIZE = TELLO_STATE_NFLOAT * 4 + 1  # 161: 160 bytes of floats + checksum
TELLO_HAPTIC_NFLOAT = 12
TELLO_HAPTIC_CLEAN_SIZE = TELLO_HAPTIC_NFLOAT * 4 + 1  # 49
TELLO_HAPTIC_LEGACY_SIZE = TELLO_HAPTIC_NFLOAT * 4  # 48
TELLO_LEGACY_SUM_END = 44  # legacy: sum of bytes 0..43 ...
TELLO_LEGACY_SUM_AT = 44  # ... added into byte 44 (first byte of tare_arms)
_TELLO_STATE = struct.Struct(f"<{TELLO_STATE_NFLOAT}f")
# Where each float of the tele-v1 block (TELE_STATE_FIELDS) is in a tello-hmi state packet;
# 40 is a zero appended after the 40 floats (no wrench on this wire).
_TELLO_AS_TELE = np.array(
    [1, 4, 2, 5, 3, 6, 16, 17, 18, 22, 23, 24, 19, 20, 21, 28, 29, 30, 25, 26, 27, *[40] * 6]
)
_TELLO_HAPTIC = struct.Struct(f"<{TELLO_HAPTIC_NFLOAT}f")


def sum8(data: bytes | memoryview) -> int:
    """8-bit additive checksum: the sum of the bytes modulo 256."""
    if len(data) <= 256:
        # Adler-32's low half is 1 + the sum of the bytes modulo 65521, and 256 bytes sum
        # to at most 65280: here that is the plain sum, computed in C.
        return (zlib.adler32(data) - 1) & 0xFF
    return sum(data) & 0xFF


def encode_state_tello(s: HmiSample) -> bytes:
    rot = np.eye(3) if s.rotation is None else np.asarray(s.rotation, dtype=float)
    arms = np.zeros(8) if s.arms is None else np.asarray(s.arms, dtype=float)
    fp, fv = np.asarray(s.foot_pos, dtype=float), np.asarray(s.foot_vel, dtype=float)
    values = [
        s.time,
        s.com_pos[0], s.com_vel[0], s.cop[0],
        s.com_pos[1], s.com_vel[1], s.cop[1],
        *rot.T.ravel().tolist(),  # r11, r21, r31, r12, ...: column-major
        *np.asarray(s.torso_rpy, dtype=float).tolist(),
        *fp[RIGHT].tolist(), *fp[LEFT].tolist(),
        *fv[RIGHT].tolist(), *fv[LEFT].tolist(),
        *arms.tolist(),
        s.dsp_trigger,
    ]  # fmt: skip
    body = _TELLO_STATE.pack(*(float(v) for v in values))
    return body + bytes([sum8(body)])


def decode_state_tello(data: bytes) -> HmiSample:
    if len(data) != TELLO_STATE_SIZE:
        raise WireError("size", f"tello-hmi state: {len(data)} bytes, expected {TELLO_STATE_SIZE}")
    got = sum8(memoryview(data)[:-1])
    if got != data[-1]:
        raise WireError("checksum", f"tello-hmi state: sum {got}, packet says {data[-1]}")
    v = np.empty(TELLO_STATE_NFLOAT + 1)
    v[:-1] = np.frombuffer(data, dtype="<f4", count=TELLO_STATE_NFLOAT)
    v[-1] = 0.0  # the wrench: the tello-hmi layout has no force plate
    v.flags.writeable = False  # a decoded packet is read-only (its fields are views)
    fields = v[_TELLO_AS_TELE]  # the HumanState fields in the tele-v1 order (rows LEFT, RIGHT)
    fields.flags.writeable = False
    return HmiSample(
        time=float(v[0]),
        seq=None,
        com_pos=fields[0:2],
        com_vel=fields[2:4],
        cop=fields[4:6],
        rotation=v[7:16].reshape(3, 3).T,
        torso_rpy=fields[6:9],
        foot_pos=fields[9:15].reshape(2, 3),
        foot_vel=fields[15:21].reshape(2, 3),
        wrench=fields[21:27],
        contact=None,
        arms=v[31:39],
        dsp_trigger=float(v[39]),
        values=v[:-1],
    )


def _tello_haptic_floats(r: HapticReply) -> bytes:
    return _TELLO_HAPTIC.pack(
        float(r.force[0]),
        float(r.force[1]),
        float(r.moment[0]),
        float(r.moment[1]),
        float(r.limits[0]),
        float(r.limits[1]),
        float(r.moment_limits[0]),
        float(r.moment_limits[1]),
        float(r.gain),
        float(r.tare),
        float(r.ff),
        float(r.tare_arms),
    )


def encode_haptic_tello(r: HapticReply, variant: ChecksumVariant = "clean") -> bytes:
    body = _tello_haptic_floats(r)
    if variant == "clean":
        return body + bytes([sum8(body)])
    if variant == "legacy":
        buf = bytearray(body)
        buf[TELLO_LEGACY_SUM_AT] = (
            buf[TELLO_LEGACY_SUM_AT] + sum8(buf[:TELLO_LEGACY_SUM_END])
        ) & 0xFF
        return bytes(buf)
    raise ValueError(f"tello-hmi checksum variant {variant!r}; allowed: 'clean', 'legacy'")


def decode_haptic_tello(data: bytes, variant: ChecksumVariant = "clean") -> HapticReply:
    """Decode a tello-hmi reply. ``legacy`` cannot be verified (the sum is folded into a
    data byte); it is undone so that ``tare_arms`` reads back as sent."""
    if variant == "clean":
        if len(data) != TELLO_HAPTIC_CLEAN_SIZE:
            raise WireError(
                "size", f"tello-hmi reply: {len(data)} bytes, expected {TELLO_HAPTIC_CLEAN_SIZE}"
            )
        got = sum8(memoryview(data)[:-1])
        if got != data[-1]:
            raise WireError("checksum", f"tello-hmi reply: sum {got}, packet says {data[-1]}")
        body = bytes(data[:-1])
    elif variant == "legacy":
        if len(data) != TELLO_HAPTIC_LEGACY_SIZE:
            raise WireError(
                "size", f"tello-hmi reply: {len(data)} bytes, expected {TELLO_HAPTIC_LEGACY_SIZE}"
            )
        buf = bytearray(data)
        buf[TELLO_LEGACY_SUM_AT] = (
            buf[TELLO_LEGACY_SUM_AT] - sum8(buf[:TELLO_LEGACY_SUM_END])
        ) & 0xFF
        body = bytes(buf)
    else:
        raise ValueError(f"tello-hmi checksum variant {variant!r}; allowed: 'clean', 'legacy'")
    v = _TELLO_HAPTIC.unpack(body)
    return HapticReply(
        force=np.array(v[0:2]),
        moment=np.array(v[2:4]),
        limits=np.array(v[4:6]),
        moment_limits=np.array(v[6:8]),
        gain=v[8],
        tare=v[9],
        ff=v[10],
        tare_arms=v[11],
    )


# ----------------------------------------------------------------------------------------
# One object per configured codec
# ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Codec:
    """Both directions of one codec, as configured (gateway and pilot use the same)."""

    name: CodecName = "tele-v1"
    checksum: ChecksumVariant = "clean"  # tello-hmi outbound variant

    def __post_init__(self) -> None:
        if self.name not in CODECS:
            raise ValueError(f"codec {self.name!r}; allowed: {', '.join(CODECS)}")
        if self.checksum not in ("clean", "legacy"):
            raise ValueError(f"checksum variant {self.checksum!r}; allowed: clean, legacy")

    @property
    def state_size(self) -> int:
        return TELE_STATE_SIZE if self.name == "tele-v1" else TELLO_STATE_SIZE

    @property
    def haptic_size(self) -> int:
        if self.name == "tele-v1":
            return TELE_HAPTIC_SIZE
        return TELLO_HAPTIC_CLEAN_SIZE if self.checksum == "clean" else TELLO_HAPTIC_LEGACY_SIZE

    def encode_state(self, s: HmiSample) -> bytes:
        return encode_state_tele(s) if self.name == "tele-v1" else encode_state_tello(s)

    def decode_state(self, data: bytes) -> HmiSample:
        return decode_state_tele(data) if self.name == "tele-v1" else decode_state_tello(data)

    def encode_haptic(self, r: HapticReply) -> bytes:
        if self.name == "tele-v1":
            return encode_haptic_tele(r)
        return encode_haptic_tello(r, self.checksum)

    def decode_haptic(self, data: bytes) -> HapticReply:
        if self.name == "tele-v1":
            return decode_haptic_tele(data)
        return decode_haptic_tello(data, self.checksum)
