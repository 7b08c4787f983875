"""The seeded network impairment (``[net.impair]``, ``cosim run --impair``) and the lock step
that absorbs it.

The model (:mod:`cosim.net.impair`) is tested without sockets: the same seed gives the same
drops, the rates stay within binomial bounds, Gilbert-Elliott losses come in bursts of the
predicted length, duplicates and reordering happen, no impairment is the identity, a link
class's subtable overrides the section. The schema refuses bad values in one line naming
``[net.impair].key`` (``cosim run`` exits 2, nothing created). Then one UDP run::

      plant i ──states──► router ──relay──► controller i ──setpoints──► plant i
        (every link: 20 % loss, 5 % duplication, 10 % reordering, 1 % corruption)

flight_13uav on JSBSim for :data:`UDP_S` s must end where the in-process run ends (1e-6 m),
with the same outcome, every set-point applied and the counters consistent.
"""
from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest

from cosim import cli
from cosim.errors import ScenarioError
from cosim.net.impair import (
    IMPAIR_KEYS,
    ImpairParams,
    Impairment,
    LinkImpairment,
    format_impair_spec,
    link_rng,
    parse_impair_spec,
    summarise_links,
)
from cosim.config.scenario import apply_overrides, check_impair_table, load_scenario, parse_scenario
from cosim.transport.codec import Mavlink2Codec
from cosim.transport.messages import AgentState, encode_state
from cosim.transport.outbox import Outbox

from .conftest import SCENARIOS

TEXT = (SCENARIOS / "paper_13uav.toml").read_text()
PAYLOAD = bytes(range(100))


def run_model(params: ImpairParams, n: int, seed: int = 1, name: str = "plant3>router",
              gap_s: float = 0.001):
    """``n`` datagrams through one link, one every ``gap_s``: (model, [(i, release_s, bytes)])."""
    m = LinkImpairment(params, seed, name)
    out = []
    for i in range(n):
        for t, d in m.apply(i * gap_s, PAYLOAD + i.to_bytes(4, "little")):
            out.append((i, t, d))
    return m, out


def within_binomial(k: int, n: int, p: float, z: float = 5.0) -> bool:
    """``k`` of ``n`` draws of probability ``p`` within ``z`` standard deviations."""
    return abs(k - n * p) <= z * math.sqrt(n * p * (1 - p))


# --- the model -----------------------------------------------------------------------------

def test_the_same_seed_and_link_give_the_same_drops_another_seed_or_link_others():
    p = ImpairParams(loss=0.2, dup=0.05, reorder=0.1, jitter_ms=3.0, corrupt=0.01)
    _, a = run_model(p, 3000)
    _, b = run_model(p, 3000)
    assert a == b
    _, other_seed = run_model(p, 3000, seed=2)
    _, other_link = run_model(p, 3000, name="plant4>router")
    lost = {i for i in range(3000)} - {i for i, _, _ in a}
    assert lost != {i for i in range(3000)} - {i for i, _, _ in other_seed}
    assert lost != {i for i in range(3000)} - {i for i, _, _ in other_link}
    # the stream is the seed's and the name's only (BLAKE2b of the name, not hash())
    assert link_rng(7, "router>controller1").random(4).tolist() == \
        link_rng(7, "router>controller1").random(4).tolist()


def test_rates_are_within_binomial_bounds():
    n = 20000
    p = ImpairParams(loss=0.2, dup=0.05, reorder=0.1, corrupt=0.01)
    m, out = run_model(p, n)
    c = m.counters
    assert c.sent == n
    assert within_binomial(c.dropped, n, 0.2)
    delivered = n - c.dropped
    assert within_binomial(c.duplicated, delivered, 0.05)
    copies = delivered + c.duplicated
    assert len(out) == copies
    assert within_binomial(c.reordered, copies, 0.1)
    assert within_binomial(c.corrupted, copies, 0.01)
    assert c.delayed == c.reordered  # no delay of its own: only the reordered ones wait
    # a corrupted copy differs from what was sent in exactly one bit
    flipped = [bit_errors(d, PAYLOAD + i.to_bytes(4, "little")) for i, _, d in out]
    assert sorted(set(flipped)) == [0, 1] and flipped.count(1) == c.corrupted


def bit_errors(a: bytes, b: bytes) -> int:
    return sum(bin(x ^ y).count("1") for x, y in zip(a, b))


def test_delay_and_jitter_stay_within_their_bounds():
    m, out = run_model(ImpairParams(delay_ms=20.0, jitter_ms=5.0), 5000)
    lag_ms = np.array([(t - i * 0.001) * 1e3 for i, t, _ in out])
    assert lag_ms.min() >= 15.0 - 1e-9 and lag_ms.max() <= 25.0 + 1e-9
    assert abs(lag_ms.mean() - 20.0) < 0.2 and lag_ms.std() > 2.0   # uniform: 5/sqrt(3)
    assert m.counters.delayed == 5000 and m.counters.dropped == 0


def test_gilbert_elliott_losses_come_in_bursts_of_mean_length_one_over_p_bg():
    p_gb, p_bg, n = 0.05, 0.25, 60000
    m, out = run_model(ImpairParams(ge_p_gb=p_gb, ge_p_bg=p_bg), n)
    got = np.zeros(n, dtype=bool)
    got[[i for i, _, _ in out]] = True
    lost = ~got
    # long-run loss rate pi_b = p_gb / (p_gb + p_bg) (ge_loss_bad = 1, ge_loss_good = 0)
    assert abs(lost.mean() - p_gb / (p_gb + p_bg)) < 0.02
    edges = np.flatnonzero(np.diff(np.r_[0, lost.astype(int), 0]))
    bursts = edges[1::2] - edges[0::2]
    # geometric with mean 1/p_bg = 4 (sd 3.5, ~2500 bursts: se 0.07); Bernoulli loss at the
    # same rate would give bursts of mean 1 / (1 - 0.167) = 1.2
    assert abs(bursts.mean() - 1 / p_bg) < 0.4, bursts.mean()
    assert m.counters.dropped == int(lost.sum())


def test_duplicates_are_copies_and_reordered_datagrams_are_overtaken():
    m, out = run_model(ImpairParams(dup=0.2, reorder=0.2, reorder_ms=10.0), 2000)
    sent_order = [i for i, _, _ in out]
    dups = [i for i in set(sent_order) if sent_order.count(i) == 2]
    assert len(dups) == m.counters.duplicated > 0
    copies = {}
    for i, _, d in out:
        copies.setdefault(i, []).append(d)
    assert all(copies[i][0] == copies[i][1] for i in dups)
    by_release = [i for i, _, _ in sorted(out, key=lambda x: x[1])]
    overtaken = sum(1 for a, b in zip(by_release, by_release[1:]) if a > b)
    assert overtaken > 0 and m.counters.reordered > 0


def test_no_impairment_is_the_identity_and_sends_through_untouched():
    p = ImpairParams()
    assert not p.active
    m, out = run_model(p, 500)
    assert out == [(i, i * 0.001, PAYLOAD + i.to_bytes(4, "little")) for i in range(500)]
    assert m.counters.as_dict() == {"sent": 500, "dropped": 0, "duplicated": 0,
                                    "reordered": 0, "corrupted": 0, "delayed": 0}
    imp = Impairment({"loss": 0.0}, 1, "plant0", {})
    assert not imp.active and Outbox(_FakeSock(), imp).impaired is False


class _FakeSock:
    def __init__(self):
        self.sent = []

    def sendto(self, data, dest):
        self.sent.append((data, dest))


def test_outbox_sends_a_delayed_copy_when_it_is_due_and_not_before():
    sock = _FakeSock()
    imp = Impairment({"delay_ms": 1e6}, 1, "router", {("h", 1): ("controller0", 0)})
    ob = Outbox(sock, imp)
    ob.send(b"x", ("h", 1))
    due = ob.next_due()
    assert sock.sent == [] and due is not None
    ob.flush(due - 1.0)
    assert sock.sent == []
    ob.flush(due)
    assert sock.sent == [(b"x", ("h", 1))] and ob.next_due() is None
    ob.send(b"y", ("h", 1))
    ob.close()
    assert ob.discarded == 1
    assert imp.report() == {"router>controller0": {
        "class": "relay", "uav": 0, "sent": 2, "dropped": 0, "duplicated": 0, "reordered": 0,
        "corrupted": 0, "delayed": 2}}


def test_a_corrupted_frame_fails_the_crc_or_the_signature_and_is_dropped():
    key = bytes(range(32))
    tx = Mavlink2Codec(1, 1, key)
    rx = Mavlink2Codec(255, 190, key)
    m = LinkImpairment(ImpairParams(corrupt=0.9), 5, "plant0>router")
    corrupted = 0
    for k in range(300):
        frame = tx.pack(encode_state(AgentState(0, k, k * 20000, np.zeros(3), np.ones(3),
                                                np.zeros(3))))
        for _, d in m.apply(0.0, frame):
            got = rx.decode_datagram(d)
            assert (d != frame) == (got == [])
            corrupted += d != frame
    c = rx.counters
    assert corrupted == m.counters.corrupted > 200
    assert c.bad_crc + c.bad_signature > 0  # most flips; the rest break the framing


def test_a_link_class_subtable_overrides_the_section_for_its_links_only():
    table = check_impair_table("", {"loss": 0.2, "delay_ms": 5.0,
                                    "states": {"loss": 0.0, "dup": 0.1},
                                    "relay": {"delay_ms": 0.0, "loss": 0.0}})
    assert ImpairParams.of_class(table, "states") == ImpairParams(loss=0.0, dup=0.1,
                                                                  delay_ms=5.0)
    assert ImpairParams.of_class(table, "setpoints") == ImpairParams(loss=0.2, delay_ms=5.0)
    assert not ImpairParams.of_class(table, "relay").active
    peers = {("127.0.0.1", 1): ("router", None), ("127.0.0.1", 2): ("plant3", 3)}
    ctrl = Impairment(table, 1, "controller3", peers, 3)
    assert ctrl.link_class == "setpoints"
    assert ctrl.model_for(("127.0.0.1", 2)).name == "controller3>plant3"
    assert ctrl.model_for(("10.0.0.9", 5)).name == "controller3>10.0.0.9:5"
    router = Impairment(table, 1, "router", peers)
    assert router.model_for(("127.0.0.1", 2)) is None  # relay: not impaired
    links = {**ctrl.report(), "plant3>router": {"class": "states", "uav": 3, "sent": 4,
                                                 "dropped": 1}}
    s = summarise_links(links, 13)
    assert s["by_class"]["states"]["sent"] == 4 and s["by_uav"][3]["states"]["dropped"] == 1
    assert s["by_class"]["relay"]["sent"] == 0


def test_the_spec_of_the_command_line_reads_back_to_the_same_table():
    spec = "loss=0.2,dup=0.05,reorder=0.1,delay_ms=20,jitter_ms=5,corrupt=0.01,states.loss=0"
    table = check_impair_table("", parse_impair_spec(spec))
    assert table["loss"] == 0.2 and table["states"] == {"loss": 0.0}
    assert check_impair_table("", parse_impair_spec(format_impair_spec(table))) == table
    assert set(IMPAIR_KEYS) >= {"loss", "dup", "reorder", "delay_ms", "jitter_ms", "corrupt",
                                "ge_p_gb", "ge_p_bg", "ge_loss_good", "ge_loss_bad"}


# --- configuration ---------------------------------------------------------------------------

def with_impair(body: str):
    return parse_scenario(TEXT + "\n[net.impair]\n" + body + "\n", "paper_13uav.toml (impair)")


def test_a_net_impair_section_is_checked_and_filled_in():
    sc = with_impair("loss = 0.2\ndup = 0.05\n[net.impair.relay]\nloss = 0")
    imp = sc["net"]["impair"]
    assert imp["loss"] == 0.2 and imp["dup"] == 0.05 and imp["delay_ms"] == 0.0
    assert imp["relay"] == {"loss": 0.0} and imp["states"] == {}
    assert "impair" not in parse_scenario(TEXT + "\n[net]\nhold_ms = 50\n")["net"]


@pytest.mark.parametrize("body, message", [
    ("loss = 1.0", r"\[net\.impair\]\.loss must be in \[0, 1\), got 1\.0"),
    ("dup = -0.1", r"\[net\.impair\]\.dup must be in \[0, 1\), got -0\.1"),
    ("delay_ms = -1", r"\[net\.impair\]\.delay_ms must be >= 0, got -1"),
    ("jitter_ms = nan", r"\[net\.impair\]\.jitter_ms must be finite"),
    ('reorder = "often"', r"\[net\.impair\]\.reorder: expected a number, got str"),
    ("lose = 0.1", r"\[net\.impair\]\.lose: unknown key \(known: loss, "),
    ("[net.impair.states]\nloss = 2", r"\[net\.impair\.states\]\.loss must be in \[0, 1\)"),
    ("[net.impair.states]\nrelay = 0.1", r"\[net\.impair\.states\]\.relay: unknown key"),
    ("[net.impair.video]\nloss = 0.1", r"\[net\.impair\]\.video: unknown key"),
    ("ge_p_gb = 0.1", r"\[net\.impair\]: ge_p_gb and ge_p_bg go together"),
    ("ge_p_gb = 0.1\nge_p_bg = 0", r"\[net\.impair\]\.ge_p_bg must be in \(0, 1\]"),
])
def test_bad_impair_values_are_refused_naming_the_key(body, message):
    with pytest.raises(ScenarioError, match=message):
        with_impair(body)


@pytest.mark.parametrize("spec, message", [
    ("loss=1.5", r"^cosim: --impair: \[net\.impair\]\.loss must be in \[0, 1\), got 1\.5$"),
    ("loss=abc", r"^cosim: --impair loss=abc: \[net\.impair\]\.loss: expected a number"),
    ("drop=0.1", r"^cosim: --impair drop=0\.1: expected KEY=NUMBER"),
    ("video.loss=0.1", r"^cosim: --impair video\.loss=0\.1: expected KEY=NUMBER"),
    ("delay_ms=-5", r"^cosim: --impair: \[net\.impair\]\.delay_ms must be >= 0"),
])
def test_cosim_run_refuses_a_bad_impair_in_one_line_exit_2_nothing_created(
        tmp_path, capsys, spec, message):
    out = tmp_path / "run"
    code = cli.main(["run", str(SCENARIOS / "paper_13uav.toml"), "--transport", "udp",
                     "--impair", spec, "--out", str(out), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err
    assert re.search(message, err[0]), err[0]
    assert not out.exists()


def test_impair_is_for_udp_only(tmp_path, capsys):
    out = tmp_path / "run"
    code = cli.main(["run", str(SCENARIOS / "paper_13uav.toml"), "--impair", "loss=0.1",
                     "--out", str(out), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and err == ["cosim: --impair / --set net.impair: the network impairment "
                                 "is for --transport udp only"]
    assert not out.exists()


def test_impair_replaces_the_scenarios_keys_one_by_one_and_is_recorded_as_an_override(
        tmp_path):
    path = tmp_path / "impaired.toml"
    path.write_text(TEXT + "\n[net.impair]\nloss = 0.3\ndup = 0.1\n[net.impair.relay]\n"
                    "loss = 0\n")
    args = cli_args(["run", str(path), "--impair", "loss=0.2,states.dup=0"])
    sc = cli._scenario_of(args)
    imp = sc["net"]["impair"]
    assert (imp["loss"], imp["dup"], imp["relay"], imp["states"]) == (0.2, 0.1, {"loss": 0.0},
                                                                      {"dup": 0.0})
    assert len(sc.overrides) == 1 and sc.overrides[0].startswith("net.impair={")
    # the override, applied to the file again, is the same scenario (what the UDP run checks)
    again = apply_overrides(load_scenario(path), sc.overrides)
    assert again.sections == sc.sections


def cli_args(argv):
    import argparse

    from cosim.cli import net as cli_net

    ap = argparse.ArgumentParser(prog="cosim")
    sub = ap.add_subparsers(dest="command", required=True)
    cli._add_run(sub)
    cli_net.add_parsers(sub)
    return ap.parse_args(argv)


# --- the lock step absorbs it (UDP: 27 processes) --------------------------------------------

UDP_S = 2.0
IMPAIR = "loss=0.2,dup=0.05,reorder=0.1,corrupt=0.01"


def _free_port_block(n: int) -> int:
    from cosim.net.common import free_base_port

    return free_base_port(n)


@pytest.mark.parametrize("k", [1, 13])
def test_lockstep_over_an_impaired_network_reproduces_inproc_on_jsbsim(tmp_path, k):
    """K = 13: the 13 plants in one process, the 13 controllers in another, each UAV's
    links impaired as its own process's would be (its delayed datagrams sent when due)."""
    pytest.importorskip("jsbsim")
    from cosim.run import RunOptions, execute

    path = SCENARIOS / "flight_13uav.toml"
    sc = load_scenario(path)
    kw = dict(plant="jsbsim", duration_s=UDP_S, record=False, report=False)
    ref, code_ref = execute(sc, RunOptions(out_dir=tmp_path / "inproc", **kw))
    impaired = apply_overrides(sc, {"net.impair": check_impair_table("",
                                                                     parse_impair_spec(IMPAIR))})
    udp, code_udp = execute(impaired, RunOptions(
        out_dir=tmp_path / "udp", transport="udp",
        # re-sends every 20 ms instead of 50: the same result (stamps decide, not timers), a
        # shorter stall per lost datagram
        net={"base_port": _free_port_block(sc.n), "resend_ms": 20.0, "uavs_per_process": k},
        **kw))
    assert code_ref == code_udp == 0, (ref.get("error"), udp.get("error"))
    # why a run would differ, before whether it does
    net = udp["counters"]["net"]
    assert net["controllers_lost"] == [] and net["plant_fallbacks"] == []
    n_steps = round(UDP_S * 50)
    c = udp["counters"]
    assert c["fallback_steps"] == [0] * 13 and c["lost_setpoints"] == [0] * 13
    ctrls = [json.loads(p.read_text()) for p in (tmp_path / "udp" / "net").glob("controller*.json")]
    assert len(ctrls) == 13 and all(x["skipped_steps"] == 0 for x in ctrls)
    assert udp["outcome"] == ref["outcome"]
    p_ref, p_udp = np.array(ref["final"]["positions_m"]), np.array(udp["final"]["positions_m"])
    assert np.max(np.abs(p_udp - p_ref)) <= 1e-6
    assert all(s in (n_steps, n_steps + 1) for s in c["setpoints_applied"])
    imp = net["impair"]
    assert imp["config"]["loss"] == 0.2
    for cls, counts in imp["by_class"].items():
        sent = counts["sent"]
        assert sent > 13 * n_steps * 0.99, (cls, counts)
        assert within_binomial(counts["dropped"], sent, 0.2), (cls, counts)
        assert counts["duplicated"] > 0 and counts["reordered"] > 0, (cls, counts)
        assert counts["corrupted"] > 0, (cls, counts)
    assert all(u[cls]["sent"] > 0 for u in imp["by_uav"] for cls in u)
    # plant>router (its state and the set-point it applied), controller>plant,
    # controller>router (its hellos only), router>controller (no ticks: no controller was
    # lost)
    assert len(imp["links"]) == 13 * 4
    # what the network lost or spoiled the receivers dropped, and the lock step recovered
    tot = net["link_totals"]
    assert tot["bad_crc"] + tot["bad_signature"] + tot["truncated"] > 0
    assert tot["replayed"] + tot["duplicate"] + tot["stale"] > 0
    assert json.loads((tmp_path / "udp" / "summary.json").read_text())["overrides"] == \
        impaired.overrides


def test_a_link_sends_its_delayed_datagrams_while_it_waits_in_recv():
    """MavlinkUdpLink on loopback: a datagram delayed 5 ms (and duplicated) leaves while the
    sender waits in its own recv(); the receiver takes the first copy, drops the second."""
    from cosim.transport import MavlinkUdpLink

    key = bytes(range(32))
    rx_link = MavlinkUdpLink(("127.0.0.1", 0), None, 255, 190, key)
    dest = rx_link.local_addr
    imp = Impairment({"delay_ms": 5.0, "dup": 0.999}, 1, "plant0", {dest: ("router", None)}, 0)
    tx_link = MavlinkUdpLink(("127.0.0.1", 0), dest, 1, 1, key, impairment=imp)
    try:
        tx_link.send(encode_state(AgentState(0, 7, 7 * 20000, np.zeros(3), np.ones(3),
                                             np.zeros(3))))
        assert tx_link.outbox.next_due() is not None  # held, not sent
        assert tx_link.recv(timeout_s=0.2) is None    # waits 0.2 s: past the 5 ms release
        assert tx_link.outbox.next_due() is None
        got = rx_link.recv(timeout_s=30.0)
        assert got is not None and got.msg.step == 7
        assert rx_link.recv(timeout_s=0.5) is None   # the copy: a duplicate stamp
        assert rx_link.counters.duplicate + rx_link.counters.replayed == 1
        assert imp.report()["plant0>router"]["duplicated"] == 1
    finally:
        tx_link.close()
        rx_link.close()


def test_real_time_repeats_the_start_epoch_to_a_plant_still_saying_hello():
    from cosim.net.clock import Lockstep, Realtime
    from cosim.net.common import Ports

    class Router:
        t0, last_state, ports = 100.0, {}, Ports(20000, 13)

        class link:  # noqa: N801 - stands in for the router's MavlinkUdpLink
            sent: list = []

            @classmethod
            def send(cls, msg, addr):
                cls.sent.append((msg, addr))

    Lockstep().on_plant_hello(Router, 3)
    assert Router.link.sent == []
    Realtime().on_plant_hello(Router, 3)
    (msg, addr), = Router.link.sent
    assert addr == Router.ports.plant(3) and msg.get_type() == "TIMESYNC" and \
        msg.ts1 == 100 * 10**9 and msg.tc1 == 0
    Router.last_state[3] = object()   # its first state is in: started
    Realtime().on_plant_hello(Router, 3)
    assert len(Router.link.sent) == 1
