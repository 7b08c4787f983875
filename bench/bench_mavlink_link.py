"""Cost of the MAVLink 2 / UDP link per message on loopback (medians, microseconds).

Run::

    /work/venv/bin/python bench/bench_mavlink_link.py [--n 5000]

Cases (all signed with a 32-byte key, as in a run):

- codec only: ``encode_state`` + ``pack`` and ``decode_datagram`` + ``decode_state``
  of one COSIM_STATE (114 bytes), and the same for a set-point (78 bytes);
- one-way, one thread: encode + pack + sendto + recvfrom + parse + decode of one
  COSIM_STATE between two links in the same process (no scheduler wake-up);
- batch: 13 COSIM_STATE frames in 2 datagrams (``send_many``), per message;
- relayed batch: a controller's decode of the router's datagram of 13 states, with
  pymavlink message objects and as plain fields (``light_states``, the controllers');
- lock-step round trip, one thread: plant sends state k, controller decodes it
  and answers set-point k, plant decodes it (the protocol's critical path
  without process switches);
- lock-step round trip, two processes: the same with the controller in a child
  process (adds two wake-ups through the kernel), which is what a plant/
  controller pair of a run pays per step.

It prints the budget line for the team's target (13 UAVs, 50 Hz, >= 10x real
time: 6500 UAV-steps per wall second).
"""
from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cosim.transport.codec import Mavlink2Codec, resign_frames, signing_time_now  # noqa: E402
from cosim.transport.link import MavlinkUdpLink  # noqa: E402
from cosim.transport.messages import (COMPID_CONTROLLER, COMPID_PLANT, AgentState,  # noqa: E402
                                      decode_setpoint, decode_state, encode_setpoint,
                                      encode_state, step_to_time_ms)

KEY = bytes(range(32))
SYSID = 4
PERIOD_US = 20_000
LO = ("127.0.0.1", 0)


def _make_state(step: int, uav: int = 3) -> AgentState:
    return AgentState(uav, step, step * PERIOD_US, np.array([1.0, 2.0, 3.0]) * step,
                      np.array([30.0, 1.0, 0.0]), np.array([0.0, 0.0, 0.7]))


_STATES: list[AgentState] = []


def _state(step: int, uav: int = 3) -> AgentState:
    """Pre-built states (building the numpy arrays is the caller's cost, not the link's)."""
    if uav != 3:
        return _make_state(step, uav)
    while len(_STATES) <= step:
        _STATES.append(_make_state(len(_STATES)))
    return _STATES[step]


def _median_us(samples_ns: list[int]) -> tuple[float, float]:
    s = sorted(samples_ns)
    return statistics.median(s) / 1e3, s[int(0.99 * (len(s) - 1))] / 1e3


def _timeit(fn, n: int) -> tuple[float, float]:
    out = []
    for i in range(n):
        t0 = time.perf_counter_ns()
        fn(i)
        out.append(time.perf_counter_ns() - t0)
    return _median_us(out)


def bench_codec(n: int) -> dict[str, tuple[float, float]]:
    tx = Mavlink2Codec(SYSID, COMPID_PLANT, KEY)
    rx = Mavlink2Codec(SYSID, COMPID_CONTROLLER, KEY)
    frames = [tx.pack(encode_state(_state(i + 1))) for i in range(n)]
    sp_tx = Mavlink2Codec(SYSID, COMPID_CONTROLLER, KEY)
    sp_rx = Mavlink2Codec(SYSID, COMPID_PLANT, KEY)
    accel = np.array([0.1, -0.2, 0.3])
    sp_frames = [sp_tx.pack(encode_setpoint(accel, i, SYSID)) for i in range(n)]
    return {
        "encode_state + pack (signed)": _timeit(lambda i: tx.pack(encode_state(_state(i))), n),
        "decode_datagram + decode_state": _timeit(
            lambda i: decode_state(rx.decode_datagram(frames[i])[0].msg), n),
        "encode_setpoint + pack (signed)": _timeit(
            lambda i: sp_tx.pack(encode_setpoint(accel, i, SYSID)), n),
        "decode_datagram + decode_setpoint": _timeit(
            lambda i: decode_setpoint(sp_rx.decode_datagram(sp_frames[i])[0].msg), n),
    }


def bench_relayed_batch(n: int) -> dict[str, tuple[float, float]]:
    """A controller's decode of the router's batch (13 COSIM_STATE frames re-signed with
    its key, one datagram), with pymavlink message objects and as plain fields
    (``light_states``, what the controllers use)."""
    plants = [Mavlink2Codec(j + 1, COMPID_PLANT, KEY) for j in range(13)]
    frames = [plants[j].pack(encode_state(_make_state(5, j))) for j in range(13)]
    t0 = signing_time_now()
    data = [b"".join(resign_frames(frames, [KEY], 1, t0 + 20 * i)[0]) for i in range(n)]
    out = {}
    for light in (False, True):
        rx = Mavlink2Codec(4, COMPID_CONTROLLER, KEY, light_states=light)
        name = "relayed batch of 13 states, decoded" + (" as plain fields" if light else "")
        out[name] = _timeit(lambda i, rx=rx: rx.decode_datagram(data[i]), n)
    return out


def bench_one_way(n: int) -> tuple[float, float]:
    with MavlinkUdpLink(LO, None, SYSID, COMPID_CONTROLLER, KEY) as rx, \
         MavlinkUdpLink(LO, rx.local_addr, SYSID, COMPID_PLANT, KEY) as tx:
        def one(i: int) -> None:
            tx.send(encode_state(_state(i + 1)))
            r = rx.recv(timeout_s=1.0)
            decode_state(r.msg)
        return _timeit(one, n)


def bench_batch(n: int) -> tuple[float, float]:
    with MavlinkUdpLink(LO, None, SYSID, COMPID_CONTROLLER, KEY) as rx, \
         MavlinkUdpLink(LO, rx.local_addr, SYSID, COMPID_PLANT, KEY) as tx:
        swarms = [[_make_state(i + 1, uav) for uav in range(13)] for i in range(max(1, n // 13))]

        def swarm(i: int) -> None:
            tx.send_many([encode_state(s) for s in swarms[i]])
            got = 0
            while got < 13:
                decode_state(rx.recv(timeout_s=1.0).msg)
                got += 1
        med, p99 = _timeit(swarm, max(1, n // 13))
        return med / 13, p99 / 13


def _controller_loop(plant_addr, port_q, n: int) -> None:
    with MavlinkUdpLink(LO, plant_addr, SYSID, COMPID_CONTROLLER, KEY) as link:
        port_q.put(link.local_addr)
        accel = np.array([0.1, -0.2, 0.3])
        for _ in range(n):
            r = link.recv(timeout_s=5.0)
            if r is None:
                return
            s = decode_state(r.msg)
            link.send(encode_setpoint(accel, step_to_time_ms(s.step, PERIOD_US), SYSID))


def bench_round_trip(n: int, two_processes: bool) -> tuple[float, float]:
    plant = MavlinkUdpLink(LO, None, SYSID, COMPID_PLANT, KEY)
    accel = np.array([0.1, -0.2, 0.3])
    with plant:
        if two_processes:
            q: mp.Queue = mp.Queue()
            child = mp.get_context("fork").Process(target=_controller_loop,
                                                   args=(plant.local_addr, q, n + 1))
            child.start()
            plant.remote_addr = q.get(timeout=10)
            ctrl = None
        else:
            ctrl = MavlinkUdpLink(LO, plant.local_addr, SYSID, COMPID_CONTROLLER, KEY)
            plant.remote_addr = ctrl.local_addr

        def step(k: int) -> None:
            plant.send(encode_state(_state(k + 1)))
            if ctrl is not None:
                s = decode_state(ctrl.recv(timeout_s=1.0).msg)
                ctrl.send(encode_setpoint(accel, step_to_time_ms(s.step, PERIOD_US), SYSID))
            r = plant.recv(timeout_s=5.0)
            decode_setpoint(r.msg)

        step(-1)  # warm-up: state 0
        samples = []
        for k in range(1, n + 1):
            t0 = time.perf_counter_ns()
            step(k)
            samples.append(time.perf_counter_ns() - t0)
        if ctrl is not None:
            ctrl.close()
        else:
            child.join(timeout=10)
        drops = plant.counters.rx_dropped()
    assert drops == 0, drops
    return _median_us(samples)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=5000, help="samples per case")
    args = ap.parse_args(argv)
    n = args.n
    _state(n + 2)
    print(f"python {sys.version.split()[0]}, {os.cpu_count()} CPUs, n = {n}, signed, loopback")
    print(f"{'case':58s} {'median us':>10s} {'p99 us':>9s}")
    rows = list(bench_codec(n).items()) + list(bench_relayed_batch(n).items())
    rows.append(("one-way state: encode+pack+send+recv+parse+decode", bench_one_way(n)))
    rows.append(("batch of 13 states (2 datagrams), per message", bench_batch(n)))
    rt1 = bench_round_trip(n, two_processes=False)
    rows.append(("lock-step round trip state->set-point, one thread", rt1))
    rt2 = bench_round_trip(n, two_processes=True)
    rows.append(("lock-step round trip state->set-point, two processes", rt2))
    for name, (med, p99) in rows:
        print(f"{name:58s} {med:10.1f} {p99:9.1f}")
    need = 13 * 50 * 10
    print(f"\ntarget: 13 UAVs x 50 Hz x 10 = {need} UAV-steps per wall second")
    print(f"link CPU per UAV-step (one thread, state + set-point): {rt1[0]:.1f} us "
          f"-> {need * rt1[0] / 1e6:.2f} CPU-s per wall s for the link alone")
    print(f"two-process round trip {rt2[0]:.1f} us -> at most {1e6 / rt2[0]:.0f} steps/s per "
          f"plant/controller pair ({1e6 / rt2[0] / 500:.1f}x the 500 steps/s one UAV needs at 10x)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
