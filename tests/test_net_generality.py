"""The generality remedies over UDP lock step: the same bits as in process.

``[layer2].shape = "start"`` (the cage held where it starts, Layer 2 on C - C*) and
``[layer3].switch = "sat-sampled"`` (a boundary layer widened by the UAV's own gains) on
paper_13uav's Layer 2 turned and 10 % off regular: every controller process evaluates its
own row from the states it receives, so a lock-stepped run must equal the in-process one.
"""
from __future__ import annotations

from cosim.config.scenario import apply_overrides, load_scenario

from .conftest import SCENARIOS, inproc_and_udp


def test_lockstep_udp_reproduces_inproc_with_the_cage_held_at_its_start(tmp_path):
    sc = apply_overrides(load_scenario(SCENARIOS / "paper_13uav.toml"),
                         ["initial.layer2_perturb=0.1", "initial.layer2_rotate=true",
                          'layer2.shape="start"', 'layer3.switch="sat-sampled"'])
    path = tmp_path / "irregular.toml"
    path.write_text(sc.resolved_toml())
    sc = load_scenario(path)
    assert sc["layer2"]["shape"] == "start" and sc["layer3"]["switch"] == "sat-sampled"
    ref, udp = inproc_and_udp(sc, tmp_path, seed=6, duration_s=0.4, record=False,
                              report=False)
    assert udp["final"]["positions_m"] == ref["final"]["positions_m"]
    assert udp["final"]["velocities_mps"] == ref["final"]["velocities_mps"]
    assert udp["counters"]["net"]["controllers_lost"] == []
    # the remedy is in force: the cage is the start's, not Lemma 1's regular square
    offsets = ref["final"]["per_malicious"][0]["cage"]["offsets_m"]
    radii = sorted(round(sum(c * c for c in o) ** 0.5, 3) for o in offsets)
    assert radii[-1] - radii[0] > 0.1
