"""Faults a ``cosim run --transport udp`` must survive, and no process left behind.

Each test runs ``cosim run`` as a child process on 127.0.0.1 with its own
block of ports. The scenario is a generated swarm of :data:`N` UAVs (``cosim
generate``: UAV 0 malicious, Layer 2 = UAVs 1-4, one Layer-3 UAV) with
flight_13uav's gains on the ideal plant at 50 Hz (a stiffness the 50 Hz step
integrates): 2 N + 1 processes per run instead of the 27 of the 13-UAV
scenarios, which tests/test_net_lockstep.py runs. It stays contained for at
least :data:`LONG_S` (checked in process by
:func:`test_the_fixture_is_stable_for_as_long_as_a_fault_run_can_last`), so
no run here can end early by diverging. Nothing depends on the machine's speed:

* a controller or a plant killed at a known *simulated* time (``--kill
  NAME@S``: the orchestrator kills it when the lock step reaches S): the
  controller's plant falls back and the run finishes; a lost plant ends the
  run "diverged", with telemetry and summary written (its last state is of S
  or of the step before, as the kill races the plant's send: the test allows
  both);
* Ctrl-C (SIGINT), SIGTERM and SIGKILL of the orchestrator, sent while the
  lock step is under way (``DIR/net/running``) in a run of :data:`LONG_S`
  that cannot have ended by then: every child goes;
* :data:`FUZZ_COUNT` hostile datagrams (:mod:`cosim.transport.fuzz`: valid CRCs over
  random payloads, bit flips, truncations, random message ids, oversize datagrams,
  garbage, unsigned and forged frames spoofing any UAV) sent to every port of such a run,
  which is then interrupted: each counted by the reason predicted for it, nothing
  crashes, and every telemetry sample up to the interruption is the in-process run's,
  exactly.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from cosim.config.generate import generate
from cosim.net.common import free_base_port, processes_mentioning
from cosim.run import RunOptions, execute
from cosim.config.scenario import load_scenario, parse_scenario
from cosim.net.fuzzing import send_fuzz
from cosim.transport.codec import LinkCounters, Mavlink2Codec

from .conftest import SCENARIOS

#: UAVs of the fault runs: the fewest the generator gives a Layer 3 (UAVs 3 and 5 are killed)
N = 6
READY_S = 400.0
#: duration of the runs that a signal ends: far more lock steps (15000) than any machine
#: makes between ``net/running`` and the signal, and within the fixture's checked stability
LONG_S = 300.0


@pytest.fixture(scope="module")
def scenario_50hz(tmp_path_factory) -> Path:
    """N UAVs with flight_13uav's gains (50 Hz control, k_r = 10) on the ideal plant, as a
    file the processes load."""
    text = generate(N, layout="lattice", seed=1, base_scenario_path=SCENARIOS / "flight_13uav.toml")
    lines = [ln for ln in text.splitlines() if ln.startswith('plant = "pointmass"')]
    assert len(lines) == 1
    text = text.replace(lines[0], 'plant = "ideal"')
    assert parse_scenario(text, "generated").n == N
    path = tmp_path_factory.mktemp("scn") / f"flight_{N}uav_ideal.toml"
    path.write_text(text)
    return path


def test_the_fixture_is_stable_for_as_long_as_a_fault_run_can_last(scenario_50hz, tmp_path):
    """The runs below that a signal ends must not end first: no divergence within LONG_S."""
    s, code = execute(load_scenario(scenario_50hz),
                      RunOptions(out_dir=tmp_path, duration_s=LONG_S, record=False))
    assert code == 0 and s["outcome"] == "contained", (s["outcome"], s["error"])
    assert s["sim_time_s"] == pytest.approx(LONG_S)


#: no Rerun recording, no PNG figures (when this version of cosim run makes them)
_QUIET_OUTPUTS = [flag for field, flag in (("record", "--no-record"), ("report", "--no-report"))
                  if field in RunOptions.__dataclass_fields__]


def _start(scn: Path, out: Path, base: int, duration: float, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "cosim", "run", str(scn), "--transport", "udp", "--duration",
         str(duration), "--out", str(out), "--base-port", str(base), "--quiet",
         *_QUIET_OUTPUTS, *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def _wait_ready(proc: subprocess.Popen, out: Path, marker: str = "ready") -> None:
    """Until DIR/net/<marker> exists: ``ready`` (every process is up) or ``running`` (the lock
    step is past step 0). Polls; the deadline only bounds a hung start-up."""
    deadline = time.monotonic() + READY_S
    while not (out / "net" / marker).exists():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, f"no {marker} marker"
        time.sleep(0.1)


def _child_pid(base: int, role: str, i: int) -> int:
    port = base + 1 + i + (N if role == "controller" else 0)
    pids = [p for p in processes_mentioning(f"--port {port} ")
            if role in Path(f"/proc/{p}/cmdline").read_bytes().decode(errors="replace")]
    assert len(pids) == 1, pids
    return pids[0]


def _finish(proc: subprocess.Popen, timeout: float = 300.0) -> tuple[int, str]:
    try:
        _, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        raise
    return proc.returncode, err.decode(errors="replace")


def _none_left(base: int, within_s: float = 10.0) -> None:
    deadline = time.monotonic() + within_s
    while processes_mentioning(f"127.0.0.1:{base}"):
        assert time.monotonic() < deadline, processes_mentioning(f"127.0.0.1:{base}")
        time.sleep(0.1)


def test_controller_killed_mid_run_its_plant_falls_back_and_the_run_finishes(scenario_50hz,
                                                                            tmp_path):
    base = free_base_port(N)
    proc = _start(scenario_50hz, tmp_path, base, 8.0, "--kill", "controller3@2.0")
    code, err = _finish(proc, timeout=READY_S + 300.0)
    assert code == 0, err
    s = json.loads((tmp_path / "summary.json").read_text())
    net = s["counters"]["net"]
    (lost,) = net["controllers_lost"]
    assert lost["uav"] == 3 and lost["t_s"] == pytest.approx(2.0) and "exited" in lost["reason"]
    (fb,) = net["plant_fallbacks"]  # one episode, from the loss to the end
    assert fb["uav"] == 3 and fb["steps"] > 0 and "controller lost" in fb["reason"]
    assert abs(fb["t_s"] - lost["t_s"]) <= 0.1  # the next step or so
    assert s["counters"]["fallback_steps"][3] == fb["steps"]
    assert sum(s["counters"]["fallback_steps"]) == fb["steps"]
    assert net["exit_codes"]["controller3"] == -signal.SIGKILL
    assert s["sim_time_s"] == pytest.approx(8.0)
    _none_left(base)


def test_plant_killed_mid_run_ends_diverged_with_outputs_written(scenario_50hz, tmp_path):
    base = free_base_port(N)
    proc = _start(scenario_50hz, tmp_path, base, 60.0, "--kill", "plant5@2.0")
    code, err = _finish(proc, timeout=READY_S + 300.0)
    assert code == 1
    assert "plant of UAV 5" in err
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["outcome"] == "diverged" and "plant of UAV 5" in s["error"]
    # The kill is made when the lock step reaches 2.0 s, before that step's states are
    # gathered: whether plant 5 had already sent its state of 2.0 s is up to the machine,
    # so the last step completed is 2.0 s or the one before it (one 50 Hz period earlier).
    dt = 1.0 / 50.0
    assert 2.0 - dt - 1e-9 <= s["sim_time_s"] <= 2.0 + 0.1
    (lost,) = s["counters"]["net"]["plants_lost"]
    assert lost["uav"] == 5 and 2.0 - 1e-9 <= lost["t_s"] <= 2.0 + 0.1
    import pyarrow.parquet as pq

    tel = pq.read_table(tmp_path / "telemetry.parquet")
    assert tel.num_rows > 0 and max(tel.column("t_s").to_pylist()) <= s["sim_time_s"] + 1e-9
    _none_left(base)


def _stop_controller_at(out: Path, t_stop: float, resume_after_s: float | None):
    """A progress callback that SIGSTOPs controller 3 (alive, bound, silent) when the run
    reaches ``t_stop`` and, ``resume_after_s`` later, SIGCONTs it (None: never)."""
    done = []

    def progress(t_s, wall_s, swarm):
        if t_s >= t_stop and not done:
            pid = json.loads((out / "net" / "pids.json").read_text())["controller3"]
            os.kill(pid, signal.SIGSTOP)
            done.append(pid)
            if resume_after_s is not None:
                threading.Timer(resume_after_s, os.kill, (pid, signal.SIGCONT)).start()

    return progress, done


def test_a_live_silent_controller_is_waited_for_and_the_result_is_unchanged(scenario_50hz,
                                                                           tmp_path):
    """Lock step does not depend on the machine's speed: a controller stopped for 6 s (a
    machine stalling it; longer than the 5 s after which it used to be lost) is waited for,
    and the run equals the in-process one to the bit."""
    progress, done = _stop_controller_at(tmp_path / "udp", 0.2, 6.0)
    s, code = _udp_in_process(scenario_50hz, tmp_path / "udp", 0.6, progress)
    assert code == 0 and done, s.get("error")
    net = s["counters"]["net"]
    assert net["hung"] == [] and net["controllers_lost"] == [] and net["plant_fallbacks"] == []
    assert s["wall_time_s"] >= 6.0   # the stop did happen inside the loop
    ref, _ = execute(load_scenario(scenario_50hz), RunOptions(
        out_dir=tmp_path / "inproc", duration_s=0.6, record=False, report=False))
    assert s["final"]["positions_m"] == ref["final"]["positions_m"]


def test_a_controller_silent_past_the_hang_limit_is_reported_hung(scenario_50hz, tmp_path):
    """... up to the hang limit (here 1 s): then it is ``hung``, lost, and its plant falls
    back on the router's clock; the run finishes."""
    progress, done = _stop_controller_at(tmp_path, 0.2, None)
    s, code = execute(load_scenario(scenario_50hz), RunOptions(
        out_dir=tmp_path, duration_s=0.6, transport="udp", record=False, report=False,
        net={"base_port": free_base_port(N), "hang_s": 1.0}, progress=progress))
    assert code == 0 and done, s.get("error")
    net = s["counters"]["net"]
    (hung,) = net["hung"]
    assert hung["name"] == "controller3" and hung["uav"] == 3 and hung["waited_s"] >= 1.0
    (lost,) = net["controllers_lost"]
    assert lost["uav"] == 3 and lost["reason"].startswith("hung") and lost["step"] == hung["step"]
    (fb,) = net["plant_fallbacks"]
    assert fb["uav"] == 3 and "controller lost" in fb["reason"] and fb["step"] == lost["step"]
    assert s["sim_time_s"] == pytest.approx(0.6)


@pytest.mark.parametrize("spawn", ["fork", "exec"])
def test_forked_or_started_children_give_the_same_run(scenario_50hz, tmp_path, spawn):
    """The children forked by the fork server (the default) or each started with
    ``python -m cosim`` (``[net].spawn = "exec"``): the same command line, the same run,
    equal to the in-process one. A forked child's process title is its command line."""
    titles = {}

    def progress(t_s, wall_s, swarm):
        if not titles:
            pids = json.loads((tmp_path / "udp" / "net" / "pids.json").read_text())
            for name in ("plant2", "controller4"):
                titles[name] = Path(f"/proc/{pids[name]}/cmdline").read_bytes()

    s, code = execute(load_scenario(scenario_50hz), RunOptions(
        out_dir=tmp_path / "udp", duration_s=0.4, transport="udp", record=False,
        report=False, net={"base_port": free_base_port(N), "spawn": spawn},
        progress=progress))
    assert code == 0, s.get("error")
    for name, title in titles.items():
        argv = title.replace(b"\0", b" ").split()
        role, uav = name.rstrip("0123456789"), name[-1]
        assert argv[1:4] == [b"-m", b"cosim", role.encode()], argv
        assert argv[argv.index(b"--id") + 1] == uav.encode()
    assert (tmp_path / "udp" / "net" / "forkserver.log").is_file() == (spawn == "fork")
    ref, _ = execute(load_scenario(scenario_50hz), RunOptions(
        out_dir=tmp_path / "inproc", duration_s=0.4, record=False, report=False))
    assert s["final"]["positions_m"] == ref["final"]["positions_m"]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_ctrl_c_or_sigterm_stops_and_reaps_every_process(scenario_50hz, tmp_path, sig):
    base = free_base_port(N)
    proc = _start(scenario_50hz, tmp_path, base, LONG_S)
    _wait_ready(proc, tmp_path, "running")
    assert len(processes_mentioning(f"127.0.0.1:{base}")) == 2 * N + 1  # + fork server
    proc.send_signal(sig)
    code, err = _finish(proc, timeout=60.0)
    assert code == 130, err
    s = json.loads((tmp_path / "summary.json").read_text())
    assert "interrupted" in s["error"] and s["sim_time_s"] < LONG_S
    assert len(s["counters"]["net"]["exit_codes"]) == 2 * N
    _none_left(base, within_s=1.0)
    # the telemetry up to the signal is kept: read it back
    import pyarrow.parquet as pq  # noqa: PLC0415

    tel = pq.read_table(tmp_path / "telemetry.parquet", columns=["t_s", "agent", "x_m"])
    t = tel.column("t_s").to_numpy()
    assert tel.num_rows >= N and t.max() <= s["sim_time_s"] + 1e-9
    assert sorted(set(tel.column("agent").to_pylist())) == list(range(N))
    assert np.all(np.isfinite(tel.column("x_m").to_numpy()))


@pytest.mark.parametrize("sig,when", [(signal.SIGINT, "waiting"), (signal.SIGTERM, "waiting"),
                                      (signal.SIGTERM, "net_dir")])
def test_a_signal_during_start_up_writes_an_interrupted_summary_and_exits_130(
        scenario_50hz, tmp_path, sig, when):
    """Ctrl-C or SIGTERM while the processes start: the run ends at step 0 as interrupted,
    summary.json and the telemetry are written, exit 130, no process left. The run cannot
    get past start-up (controller0 is external and never started), so the signal always
    arrives during it: ``waiting`` once the orchestrator waits for controller0, ``net_dir``
    as soon as the UDP set-up has begun (kernels loading, processes starting...)."""
    base = free_base_port(N)
    proc = _start(scenario_50hz, tmp_path, base, LONG_S, "--external", "controller0")
    if when == "waiting":
        line = b""
        while b"waiting for external controller0" not in line:
            line = proc.stderr.readline()
            assert line, proc.communicate()
    else:
        _wait_ready(proc, tmp_path, "")  # DIR/net exists
    proc.send_signal(sig)
    code, err = _finish(proc, timeout=120.0)
    assert code == 130, err
    s = json.loads((tmp_path / "summary.json").read_text())
    assert "interrupted" in s["error"] and s["sim_time_s"] == 0.0, s["error"]
    assert s["counters"]["net"]["interrupted"] == "start-up"
    assert (tmp_path / "telemetry.parquet").is_file()
    _none_left(base, within_s=1.0)


class _SignalInAFinaliser:
    """Sends this process ``signum`` from its ``__del__``: the handler runs there, so its
    KeyboardInterrupt is one Python drops, as happens when a signal lands in one of the
    finalisers that loading compiled code runs. ``raised``: what was raised in there."""

    raised: list = []

    def __init__(self, signum: int):
        self.signum = signum

    def __del__(self):
        try:
            os.kill(os.getpid(), self.signum)
            for _ in range(1000):  # the handler runs at one of these bytecodes, still in here
                pass
        except BaseException as exc:
            self.raised.append(type(exc))
            raise


@pytest.fixture
def lose_a_signal(monkeypatch):
    """``lose()`` sends SIGTERM from a finaliser; the fixture is the list of what was raised
    there, and of what Python then printed as "Exception ignored" (``sys.unraisablehook``,
    which the run's handler wraps: it need not print the interruption it acts on)."""
    raised, printed = [], []
    monkeypatch.setattr(_SignalInAFinaliser, "raised", raised)
    monkeypatch.setattr(sys, "unraisablehook", lambda u: printed.append(u.exc_type))

    def lose():
        _SignalInAFinaliser(signal.SIGTERM)   # made and finalised at once

    return lose, raised, printed


def _udp_in_process(scenario: Path, out: Path, duration_s: float, progress=None):
    """A UDP run made by this process (signals reach its handler)."""
    return execute(load_scenario(scenario), RunOptions(
        out_dir=out, duration_s=duration_s, transport="udp", record=False, report=False,
        net={"base_port": free_base_port(N)}, progress=progress))


def test_a_signal_lost_in_a_finaliser_during_start_up_still_ends_it(scenario_50hz, tmp_path,
                                                                   monkeypatch, lose_a_signal):
    """The CI failure of the SIGTERM-at-``net_dir`` case above: the signal's
    KeyboardInterrupt was dropped in a finaliser while the kernels loaded, and the run
    then waited for its external controller until the test gave up. The signal is
    recorded as well as raised, and the start-up checks for it before it starts any
    process."""
    import cosim.net.orchestrator as orchestrator

    lose, raised, printed = lose_a_signal
    real_compile = orchestrator.compile_bytecode

    def compile_losing_a_signal():
        lose()
        return real_compile()

    monkeypatch.setattr(orchestrator, "compile_bytecode", compile_losing_a_signal)
    s, code = _udp_in_process(scenario_50hz, tmp_path, 2.0)
    assert raised == [KeyboardInterrupt]   # the handler's raise was in the finaliser
    assert printed == []                   # and dropped without a traceback
    assert code == 130 and s["outcome"] == "interrupted" and s["sim_time_s"] == 0.0
    assert s["interrupted_by"] == "SIGTERM"
    assert s["counters"]["net"] == {"interrupted": "start-up", "processes": 0,
                                    "exit_codes": {}}


def test_a_signal_lost_in_a_finaliser_in_the_loop_still_stops_the_run(scenario_50hz,
                                                                      tmp_path, lose_a_signal):
    """The same in the lock step: the loop stops at its next sample, the processes exit
    cleanly, nothing is left."""
    lose, raised, printed = lose_a_signal
    lost = []

    def progress(t_s, wall_s, swarm):
        if t_s >= 0.2 and not lost:
            lost.append(t_s)
            lose()

    s, code = _udp_in_process(scenario_50hz, tmp_path, 20.0, progress)
    assert raised == [KeyboardInterrupt] and printed == []
    assert code == 130 and s["outcome"] == "interrupted", s["error"]
    assert s["interrupted_by"] == "SIGTERM"
    assert lost[0] <= s["sim_time_s"] <= lost[0] + 0.2   # the next telemetry sample or so
    net = s["counters"]["net"]
    assert set(net["exit_codes"].values()) == {0}, _children_errors(net, tmp_path / "net")
    _none_left(net["ports"]["router"], within_s=1.0)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_while_a_udp_run_writes_its_telemetry_waits_for_it(scenario_50hz, tmp_path,
                                                                    monkeypatch, sig):
    """After the loop (the processes stopped, their reports read) a signal waits for the
    telemetry and summary.json. SIGTERM did not: the start-up's handler, put back when the
    processes had been stopped, left SIGTERM's default there, which killed the run in the
    middle of writing its data."""
    from cosim.output.telemetry import TelemetryBuffer

    real_write = TelemetryBuffer.write

    def signal_then_write(self, *a, **kw):
        os.kill(os.getpid(), sig)
        return real_write(self, *a, **kw)

    monkeypatch.setattr(TelemetryBuffer, "write", signal_then_write)
    s, code = _udp_in_process(scenario_50hz, tmp_path, 0.5)
    assert code == 130 and s["sim_time_s"] == pytest.approx(0.5)
    assert s["outcome"] != "interrupted" and s["error"] is None   # it came after the run
    import pyarrow.parquet as pq

    assert pq.read_table(tmp_path / "telemetry.parquet").num_rows == N * 6   # 0 to 0.5 s
    assert json.loads((tmp_path / "summary.json").read_text())["run_id"] == s["run_id"]


def _children_errors(net: dict, net_dir: Path) -> dict:
    """Each child that did not exit 0: its code, the error its report gives and the end
    of its log (DIR/net/NAME.log), for the message of a failed assertion."""
    procs = net["per_process"]
    reports = {f"{role[:-1]}{r.get('uav')}": r for role in ("plants", "controllers")
               for r in procs[role] if r}
    out = {}
    for name, code in net["exit_codes"].items():
        if code != 0:
            log = net_dir / f"{name}.log"
            out[name] = (code, (reports.get(name) or {}).get("error"),
                         log.read_text(errors="replace")[-800:] if log.is_file() else None)
    return out


def test_orchestrator_killed_children_exit_by_themselves(scenario_50hz, tmp_path):
    base = free_base_port(N)
    proc = _start(scenario_50hz, tmp_path, base, LONG_S)
    _wait_ready(proc, tmp_path)
    assert len(processes_mentioning(f"127.0.0.1:{base}")) == 2 * N + 1  # + fork server
    proc.kill()
    proc.communicate()
    _none_left(base, within_s=15.0)


#: hostile datagrams sent to a running swarm: 2000, or the environment's COSIM_FUZZ_COUNT
#: (``COSIM_FUZZ_COUNT=100000 python -m pytest -n 0 tests/test_net_faults.py -k garbage``,
#: bench/fuzz_link.py's count: 22 s on 2 quiet cores; tests/test_transport_codec.py passes
#: 10^5 through the codecs in CI, socket-free)
FUZZ_COUNT = int(os.environ.get("COSIM_FUZZ_COUNT", "2000"))
#: counters no clean lock-step run on a loopback touches, so a fuzz run's are the fuzz's
#: (not: stale, duplicate and replayed, which a re-send of a step's frames after a time-out
#: gives, and socket errors; the fuzz reaches none of them, as it holds no key)
_FUZZ_COUNTERS = [k for k in LinkCounters.RX_DROPS
                  if k not in ("stale", "duplicate", "replayed", "rx_errors", "rx_kernel_drops")]


def test_fuzz_is_the_seeds_and_stops_where_predicted_whatever_the_receivers_keys():
    """In process, no sockets: the same seed gives the same datagrams (of every kind), and
    a plant's codec (its own key) and the router's (a key per sender) count each datagram
    as :func:`~cosim.transport.fuzz.predict` does, accepting none."""
    import itertools  # noqa: PLC0415

    from cosim.transport.fuzz import KINDS, FuzzFrames, predict  # noqa: PLC0415
    from cosim.transport.keys import derive_uav_keys  # noqa: PLC0415

    a = list(itertools.islice(FuzzFrames(N, 3), 400))
    assert a == list(itertools.islice(FuzzFrames(N, 3), 400))
    assert a != list(itertools.islice(FuzzFrames(N, 4), 400))
    assert {k for k, _ in a} == set(KINDS)
    keys = derive_uav_keys(bytes(range(32)), N)
    plant = Mavlink2Codec(1, 1, keys[0])
    router = Mavlink2Codec(255, 190, bytes(32), rx_keys={j + 1: k for j, k in enumerate(keys)})
    for _, data in a:
        want, accepted = predict(data)
        assert accepted == 0
        for codec in (plant, router):
            codec.counters = LinkCounters()
            assert codec.decode_datagram(data) == []
            got = {k: v for k in LinkCounters.RX_DROPS if (v := getattr(codec.counters, k))}
            assert got == dict(want)


def _check_fuzz_counted(rep, totals: dict) -> None:
    """Every fuzz datagram is counted by the reason :func:`cosim.transport.fuzz.predict`
    gives. A loopback loses a datagram only to a full receive buffer, which the kernel
    counts: with none lost the counts are exact (but for the sentinels a process may not
    have counted when the run was stopped: :mod:`cosim.net.fuzzing`), else each loss may
    take off at most what one datagram adds."""
    assert rep.total == FUZZ_COUNT and rep.expected_accepted == 0
    assert set(rep.expected) <= set(_FUZZ_COUNTERS), rep.expected
    lost = max(rep.kernel_drops, totals["rx_kernel_drops"])
    for k in _FUZZ_COUNTERS:
        want, got = rep.expected.get(k, 0), totals[k]
        low = want - lost * rep.max_per_datagram.get(k, 0) - rep.in_flight.get(k, 0)
        assert low <= got <= want, (k, got, want, lost)


def test_garbage_truncated_and_unsigned_to_every_port_counted_result_unchanged(
        scenario_50hz, tmp_path):
    import pyarrow.parquet as pq

    base = free_base_port(N)
    out = tmp_path / "udp"
    proc = _start(scenario_50hz, out, base, LONG_S)
    _wait_ready(proc, out, "running")
    rep = send_fuzz(list(range(base, base + 2 * N + 1)), FUZZ_COUNT, N, seed=1)
    proc.send_signal(signal.SIGINT)  # a run of LONG_S cannot have ended: see the module doc
    code, err = _finish(proc)
    assert code == 130, err
    s = json.loads((out / "summary.json").read_text())
    assert s["counters"]["net"]["signing"] != "off"  # unsigned, fuzz could be accepted
    _check_fuzz_counted(rep, s["counters"]["net"]["link_totals"])
    assert set(s["counters"]["net"]["exit_codes"].values()) == {0}, \
        _children_errors(s["counters"]["net"], out / "net")
    # every sample the UDP run recorded is the in-process run's, to the bit
    cols = ["t_s", "agent", "x_m", "y_m", "vx_mps", "vy_mps", "ux_mps2", "uy_mps2"]
    udp = np.column_stack([pq.read_table(out / "telemetry.parquet").column(c).to_numpy()
                           for c in cols])
    t_last = float(udp[:, 0].max())  # as far as the run got: any length compares
    ref_s, _ = execute(load_scenario(scenario_50hz),
                       RunOptions(out_dir=tmp_path / "inproc", duration_s=t_last, record=False))
    assert ref_s["error"] is None
    ref = np.column_stack([pq.read_table(tmp_path / "inproc" / "telemetry.parquet").column(c)
                           .to_numpy() for c in cols])
    ref = ref[ref[:, 0] <= t_last + 1e-9]
    assert udp.shape == ref.shape
    # the telemetry's u: the law's float64 in process, the float32 set-points over UDP
    ref[:, 6:] = ref[:, 6:].astype(np.float32)
    assert (udp == ref).all(), np.max(np.abs(udp - ref), axis=0)
    _none_left(base)
