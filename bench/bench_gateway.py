"""Gateway latencies over real UDP and Zenoh (a router in this process), and CPU per packet.

- packet in -> HumanState published: from sendto() of a tele-v1 state packet to its
  HumanState arriving at another Zenoh peer (lockstep gateway);
- HapticCommand in -> packet out: from put() of HapticCommand(k) to the reply datagram
  arriving at the cRIO socket (lockstep: the gateway is waiting for exactly that message);
- gateway CPU per packet: the loop thread's CPU time per packet in realtime mode, and
  the pure core (decode, validate, HumanState, safety filter, encode) per packet.
"""

from __future__ import annotations

import dataclasses
import socket
import time

import numpy as np

from bench import Row, row, time_us
from common.config import ZenohConfig, load
from common.hmi_wire import Codec
from common.messages import HapticCommand, HumanState, RobotState
from common.runtime.client import Subscription, declare_publisher
from common.runtime.session import open_router, open_session
from services.hmi_gateway.config import CodecConfig, HmiGatewayConfig, UdpConfig
from services.hmi_gateway.core import GatewayCore
from services.hmi_gateway.node import HmiGatewayNode
from services.pilot.config import PilotConfig
from services.pilot.node import make_core

N = 2000


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _packets(codec: str, n: int) -> list[bytes]:
    pilot = make_core(load(PilotConfig, env={}))
    c = Codec(codec)
    return [c.encode_state(pilot.step(k, np.zeros(2), None).sample) for k in range(n)]


def _gateway(endpoint: str, mode: str, codec: str = "tele-v1"):
    zc = ZenohConfig(connect=[endpoint], listen=["tcp/127.0.0.1:0"])
    cfg = load(HmiGatewayConfig, env={})
    cfg = dataclasses.replace(
        cfg,
        zenoh=zc,
        udp=UdpConfig(bind_host="127.0.0.1", bind_port=0),
        codec=CodecConfig(name=codec),
        timing=dataclasses.replace(cfg.timing, mode=mode),
    )
    node = HmiGatewayNode(cfg)
    node.start()
    return node, zc


def _lockstep_latencies(endpoint: str) -> list[Row]:
    node, zc = _gateway(endpoint, "lockstep")
    peer = open_session(zc)  # the reference's side: another peer
    humans = Subscription(peer, node.keys.human_state, HumanState)
    haptic = declare_publisher(peer, node.keys.haptic)
    robot = declare_publisher(peer, node.keys.robot_state)
    crio = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    crio.bind(("127.0.0.1", 0))
    crio.settimeout(2.0)
    time.sleep(0.5)
    packets = _packets("tele-v1", N + 200)
    t_in, t_out = [], []
    clock = time.perf_counter_ns
    for k, pkt in enumerate(packets):
        t0 = clock()
        crio.sendto(pkt, node.address)
        _key, payload = humans.recv_raw()
        t1 = clock()
        h = HumanState.from_bytes(payload)
        robot.put(RobotState(tick=h.tick))
        t2 = clock()
        haptic.put(HapticCommand(tick=h.tick, force=np.array([1.0, 2.0])))
        crio.recvfrom(2048)
        t3 = clock()
        if k >= 200:  # warm-up
            t_in.append((t1 - t0) / 1e3)
            t_out.append((t3 - t2) / 1e3)
    node.stop()
    node.join()
    crio.close()
    peer.close()
    return [
        row("gateway packet in -> HumanState at a peer (lockstep)", t_in, note="UDP+Zenoh"),
        row("gateway HapticCommand put -> reply datagram (lockstep)", t_out, note="Zenoh+UDP"),
    ]


def _realtime_cpu(endpoint: str) -> list[Row]:
    node, _zc = _gateway(endpoint, "realtime")
    crio = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    crio.bind(("127.0.0.1", 0))
    crio.settimeout(1.0)
    time.sleep(0.3)
    packets = _packets("tele-v1", N)
    clk = time.pthread_getcpuclockid(node._loop_thread.ident)
    rtt = []
    cpu0 = time.clock_gettime(clk)
    for pkt in packets:
        t0 = time.perf_counter_ns()
        crio.sendto(pkt, node.address)
        crio.recvfrom(2048)
        rtt.append((time.perf_counter_ns() - t0) / 1e3)
    cpu = (time.clock_gettime(clk) - cpu0) / len(packets) * 1e6
    node.stop()
    node.join()
    crio.close()
    return [
        row("gateway UDP round trip packet -> reply (realtime)", rtt),
        row("gateway loop-thread CPU per packet (realtime)", [cpu], note="mean over 2000"),
    ]


def _cpu_us(fn, n: int = N, warmup: int = 100) -> list[float]:
    """Thread CPU time of each of ``n`` calls of ``fn`` [us] (not disturbed by other load)."""
    for _ in range(warmup):
        fn()
    cpu = time.thread_time_ns
    out = []
    for _ in range(n):
        c0 = cpu()
        fn()
        out.append((cpu() - c0) / 1e3)
    return out


def _core_one(codec: str, timer=time_us) -> list[float]:
    cfg = load(HmiGatewayConfig, overrides=[f'codec.name="{codec}"'], env={})
    core = GatewayCore(cfg)
    packets = iter(_packets(codec, N + 200))
    state = {"k": 0}
    cmd = HapticCommand(force=np.array([10.0, 5.0]))

    def one() -> None:
        v = core.on_datagram(next(packets), ("127.0.0.1", 1), 0.0)
        k = state["k"] = state["k"] + 1
        core.set_command(cmd, k * 1e-3)
        core.set_robot_time(k * 1e-3)
        core.reply(k * 1e-3, v.human)

    return timer(one, N)


def _core_rows() -> list[Row]:
    out = [
        row(f"gateway core per packet {codec} (validate+filter+codec)", _core_one(codec))
        for codec in ("tele-v1", "tello-hmi")
    ]
    cpu_note = "CPU, not wall time"
    samples = _core_one("tele-v1", _cpu_us)
    out.append(row("gateway core per packet tele-v1, thread CPU", samples, note=cpu_note))
    pilot = make_core(load(PilotConfig, env={}))
    ticks = iter(range(10**9))
    samples = time_us(lambda: pilot.step(next(ticks), np.zeros(2), 0.0), N)
    out.append(row("pilot core tick (human model + scenario)", samples))
    pilot = make_core(load(PilotConfig, env={}))
    codec = Codec("tele-v1")
    ticks = iter(range(10**9))
    samples = _cpu_us(lambda: codec.encode_state(pilot.step(next(ticks), np.zeros(2), 0.0).sample))
    name = "pilot core tick + encode (its node's _step), thread CPU"
    out.append(row(name, samples, note=cpu_note))
    return out


def run() -> list[Row]:
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    router = open_router([endpoint])
    try:
        rows = _core_rows()
        rows += _lockstep_latencies(endpoint)
        rows += _realtime_cpu(endpoint)
    finally:
        router.close()
    return rows
