"""The candidate-pair neighbour search (controllers/neighbours.py) gives the all-pairs results.

* On random point sets (pairs exactly at R, duplicated points, moves that force the list to
  be rebuilt) the sparse edges, distances and (E1) factors equal the all-pairs ones, with the
  edge hysteresis, and the run loop's checks (min separation, edges lost) agree.
* Between rebuilds (small moves): a pair listed in the skin (R to R + skin) at the build that
  closes within R gets its edge, as in the all-pairs graph.
* Forced on paper_13uav and flight_13uav and on a generated 200-UAV lattice, the sparse path
  drives the ideal plant through exactly the states, commands, gains and estimates of the
  all-pairs path (``np.array_equal`` at every step).
* The choice by N, and forcing it.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from controllers import neighbours
from controllers.graph import geometry
from controllers.neighbours import NeighbourSearch, SparseGeometry, use_sparse
from controllers.swarm import SwarmController, preset
from cosim.config.generate import generate
from cosim.config.initial import initial_state
from cosim.measure.metrics import sample_checks
from cosim.plants.ideal import IdealPlant
from cosim.run import RunOptions, execute
from cosim.loop.runloop import _SparseChecks, setpoint_precision
from cosim.config.scenario import load_scenario, parse_scenario

from .conftest import SCENARIOS

R = 25.0


def _points(rng, n, box_m):
    """Random points with a pair exactly R apart, a pair exactly R_add apart and a duplicate."""
    p = rng.uniform(0.0, box_m, size=(n, 2))
    p[0], p[1] = [50.0, 50.0], [50.0 + R, 50.0]
    p[2], p[3] = [100.0, 100.0], [100.0, 120.0]
    p[5] = p[4]
    return p


def _assert_same(sg: SparseGeometry, dense):
    assert np.array_equal(sg.adj, dense.adj)
    rows = np.repeat(np.arange(sg.n), np.diff(sg.indptr))
    cols = sg.indices
    assert np.all(rows != cols)
    for i in range(sg.n):   # each row sorted, every pair within R listed
        assert np.all(np.diff(sg.candidates(i)) > 0)
        near = np.flatnonzero(dense.dist_m[i] <= R)
        assert set(near) - {i} <= set(sg.candidates(i).tolist())
    assert np.array_equal(sg.dist, dense.dist_m[rows, cols])
    assert np.array_equal(sg.x, dense.x_ij[rows, cols])
    assert np.array_equal(sg.v, dense.v_ij[rows, cols])
    phi_r, phi_a = dense.factors(R, 1.5)
    assert np.array_equal(sg.phi_r, phi_r[rows, cols])
    assert np.array_equal(sg.phi_a, phi_a[rows, cols])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_sparse_edges_equal_all_pairs_with_hysteresis_and_rebuilds(seed):
    rng = np.random.default_rng(seed)
    n = 120
    pos = _points(rng, n, 150.0)
    vel = rng.normal(size=(n, 2))
    search = NeighbourSearch(R, skin_m=2.0)
    prev = None
    sg0 = None
    checks = broken = initial = None
    for step in range(40):
        sg = search.geometry(pos, vel, 20.0, 1.5)
        dense = geometry(pos, vel, R, prev, 20.0, 1.5)
        _assert_same(sg, dense)
        if step == 0:
            assert dense.dist_m[0, 1] == R and not dense.adj[0, 1]   # exactly at R
            assert dense.dist_m[2, 3] == 20.0 and dense.adj[2, 3]    # at R_add, no previous
            assert not dense.adj[4, 5]                # duplicates are not neighbours
        prev = dense.adj
        if sg0 is None:
            sg0, checks = sg, _SparseChecks(sg)
            initial, broken = dense.adj.copy(), np.zeros_like(dense.adj)
        u = rng.normal(size=(n, 2))
        got = checks(sg, 0, np.ones(n, dtype=bool), u, vel)
        want = sample_checks(dense.dist_m, dense.adj, initial, broken, 0, np.ones(n, dtype=bool),
                             u, vel)
        assert got == want
        assert checks.broken_count() == int(np.triu(broken, 1).sum())
        pos = pos + rng.normal(scale=0.6, size=pos.shape) + [3.0, -1.0]   # drift + jitter
    assert search.builds > 3                  # the list was rebuilt and the edges carried over
    assert checks.broken_count() > 0


def test_a_pair_in_the_skin_that_closes_to_R_before_a_rebuild_gets_its_edge():
    """Two agents R + 1 m apart (in the skin of 2 m, not within R), then each 0.75 m closer
    (R - 0.5 m): each moved 0.75 m from the mean displacement, under the rebuild limit
    (0.45 of the skin, 0.9 m), so the list is not rebuilt and the edge must come from the
    candidates listed within R + skin at the build, as the all-pairs graph has it."""
    pos = np.array([[0.0, 0.0], [R + 1.0, 0.0], [-60.0, 0.0]])   # agent 2: far from both
    vel = np.zeros_like(pos)
    search = NeighbourSearch(R, skin_m=2.0)
    sg = search.geometry(pos, vel, None, 1.5)
    assert not sg.adj[0, 1]
    pos = pos + [[0.75, 0.0], [-0.75, 0.0], [0.0, 0.0]]
    sg = search.geometry(pos, vel, None, 1.5)
    assert search.builds == 1                                   # no rebuild: the skin's case
    dense = geometry(pos, vel, R, None, None, 1.5)
    assert dense.adj[0, 1] and dense.dist_m[0, 1] == R - 0.5
    assert sg.adj[0, 1] and sg.adj[1, 0]
    _assert_same(sg, dense)


def test_sparse_edges_equal_all_pairs_between_rebuilds():
    """As above on random point sets with small moves: the list is rebuilt far less often
    than every step, and pairs that were beyond R at the last build become edges before the
    next one, as in the all-pairs graph (no edge hysteresis here: with it a pair entering R
    gets its edge only below R_add, 5 m further than a skin of 2 m lets it move)."""
    rng = np.random.default_rng(5)
    n = 120
    pos = rng.uniform(0.0, 150.0, size=(n, 2))
    vel = np.zeros_like(pos)
    search = NeighbourSearch(R, skin_m=2.0)
    entered, steps = 0, 60
    for _ in range(steps):
        builds = search.builds
        sg = search.geometry(pos, vel, None, 1.5)
        dense = geometry(pos, vel, R, None, None, 1.5)
        _assert_same(sg, dense)
        if search.builds == builds:                  # edges of pairs beyond R at the build
            at_build = geometry(search._ref, vel, R, None, None, 1.5).dist_m
            entered += int(np.sum(np.triu(dense.adj & (at_build >= R), 1)))
        pos = pos + rng.normal(scale=0.1, size=pos.shape)
    assert search.builds < steps / 4 and entered > 0, (search.builds, entered)


def test_min_separation_beyond_R_falls_back_to_all_pairs():
    pos = np.array([[0.0, 0.0], [100.0, 0.0], [0.0, 70.0]])
    sg = NeighbourSearch(R).geometry(pos, np.zeros_like(pos), None, 1.5)
    assert len(sg.indices) == 0
    sep, *_ = _SparseChecks(sg)(sg, 0, np.ones(3, dtype=bool), np.zeros((3, 2)),
                                np.zeros((3, 2)))
    assert sep == 70.0


def test_choice_by_n_and_forcing(monkeypatch):
    assert not use_sparse(neighbours.SPARSE_ABOVE_N)
    assert use_sparse(neighbours.SPARSE_ABOVE_N + 1)
    assert use_sparse(13, "sparse") and not use_sparse(1000, "dense")
    monkeypatch.setattr(neighbours, "FORCE", "sparse")
    assert use_sparse(13)
    assert not use_sparse(13, "dense")
    with pytest.raises(ValueError, match="neighbour mode"):
        use_sparse(13, "cells")
    sc = load_scenario(SCENARIOS / "paper_13uav.toml")
    init = initial_state(sc, 1)
    cfg = preset(sc.flocking_config(), "paper")
    info = SwarmController(cfg, init.pos_m, init.vel_mps).step(init.pos_m, init.vel_mps, 0.002)
    assert isinstance(info.geo, SparseGeometry)
    monkeypatch.setattr(neighbours, "FORCE", None)
    info = SwarmController(cfg, init.pos_m, init.vel_mps).step(init.pos_m, init.vel_mps, 0.002)
    assert not isinstance(info.geo, SparseGeometry)


def _lockstep(sc, duration_s: float, controller: str = "paper", **cfg_changes):
    """Drive two ideal plants, one per neighbour mode, and compare everything at every step."""
    init = initial_state(sc, 1)
    cfg = dataclasses.replace(preset(sc.flocking_config(), controller), **cfg_changes)
    dt = 1.0 / sc["sim"]["control_rate_hz"]
    pair = [(SwarmController(cfg, init.pos_m, init.vel_mps, neighbours=mode),
             IdealPlant(init.pos_m, init.vel_mps, dt)) for mode in ("dense", "sparse")]
    for n in range(int(round(duration_s / dt))):
        out = []
        for ctrl, plant in pair:
            st = plant.state()
            info = ctrl.step(st.pos_m, st.vel_mps, dt, want_H=(n % 25 == 0))
            out.append((st, info))
            plant.step(setpoint_precision(info.u_mps2))
        (s0, i0), (s1, i1) = out
        assert isinstance(i1.geo, SparseGeometry) and not isinstance(i0.geo, SparseGeometry)
        assert np.array_equal(s0.pos_m, s1.pos_m) and np.array_equal(s0.vel_mps, s1.vel_mps)
        assert np.array_equal(i0.u_mps2, i1.u_mps2), f"u differs at step {n}"
        assert np.array_equal(i0.malicious_nbrs, i1.malicious_nbrs)
        assert np.array_equal(i0.H, i1.H, equal_nan=True)
        assert (i0.k_hat is None and i1.k_hat is None) or np.array_equal(i0.k_hat, i1.k_hat)
    (c0, _), (c1, _) = pair
    if c0.estimator is not None:
        assert np.array_equal(c0.estimator.C_F, c1.estimator.C_F)
        assert np.array_equal(c0.estimator.v_F, c1.estimator.v_F)
    law0 = getattr(c0.law, "paper", c0.law)
    if hasattr(law0, "alpha"):
        assert np.array_equal(law0.alpha, getattr(c1.law, "paper", c1.law).alpha)
    assert np.array_equal(i0.geo.adj, i1.geo.adj)
    return c1


@pytest.mark.parametrize("name, duration_s", [("paper_13uav.toml", 2.0),
                                              ("flight_13uav.toml", 2.0)])
def test_sparse_path_is_bit_equal_on_the_13_uav_scenarios(name, duration_s):
    _lockstep(load_scenario(SCENARIOS / name), duration_s)


def test_sparse_path_is_bit_equal_on_a_200_uav_lattice():
    sc = parse_scenario(generate(200, layout="lattice", seed=1,
                                 base_scenario_path=SCENARIOS / "flight_13uav.toml"), "lattice")
    ctrl = _lockstep(sc, 2.0)
    assert ctrl._search.builds >= 1


def test_sparse_path_is_bit_equal_with_the_sampled_boundary_layer():
    """[layer3].switch = "sat-sampled": each row's width from its gains over its edges, the
    same sum in the same order on both paths."""
    _lockstep(load_scenario(SCENARIOS / "paper_13uav.toml"), 2.0, switch="sat-sampled")


@pytest.mark.parametrize("controller, changes", [("conventional", {}), ("wmsr", {}),
                                                ("paper-predict", {"delay_steps": 3})])
def test_laws_without_a_sparse_kernel_get_the_same_values(controller, changes):
    """They read the (N, N) arrays the sparse geometry builds on demand."""
    _lockstep(load_scenario(SCENARIOS / "flight_13uav.toml"), 0.5, controller, **changes)


def test_one_row_per_controller_on_the_sparse_path():
    """As tests/test_controller_rows.py, forced sparse: a row evaluated alone (rows=[i], what
    one controller process per UAV does) equals the whole-swarm evaluation to the bit."""
    sc = load_scenario(SCENARIOS / "paper_13uav.toml")
    init = initial_state(sc, 1)
    cfg = preset(sc.flocking_config(), "paper")
    full = SwarmController(cfg, init.pos_m, init.vel_mps, neighbours="sparse")
    per = [SwarmController(cfg, init.pos_m, init.vel_mps, neighbours="sparse")
           for _ in range(sc.n)]
    dt = 1.0 / sc["sim"]["control_rate_hz"]
    plant = IdealPlant(init.pos_m, init.vel_mps, dt)
    for n in range(100):
        st = plant.state()
        info = full.step(st.pos_m, st.vel_mps, dt, want_H=False)
        for i, c in enumerate(per):
            ri = c.step(st.pos_m, st.vel_mps, dt, want_H=False, rows=[i])
            assert np.array_equal(ri.u_mps2[i], info.u_mps2[i]), (n, i)
        plant.step(setpoint_precision(info.u_mps2))
    for i, c in enumerate(per):
        assert np.array_equal(c.law.alpha[i], full.law.alpha[i])


def test_forced_sparse_run_has_the_same_summary(tmp_path, monkeypatch):
    """The run loop's sparse bookkeeping (min separation, edges lost, final graph) too."""
    sc = load_scenario(SCENARIOS / "flight_13uav.toml")
    out = {}
    for mode in ("dense", "sparse"):
        monkeypatch.setattr(neighbours, "FORCE", mode)
        s, code = execute(sc, RunOptions(plant="ideal", duration_s=3.0, out_dir=tmp_path / mode,
                                         record=False, report=False))
        assert code == 0
        out[mode] = s
    skip = {"wall_time_s", "real_time_factor", "run_id", "out_dir", "created_utc"}

    def strip(d):
        return {k: v for k, v in d.items() if k not in skip and "wall" not in k}

    assert strip(out["dense"]) == strip(out["sparse"])
    for name in ("telemetry.parquet", "swarm.parquet"):
        tables = [pq.read_table(next((tmp_path / mode).rglob(name)))
                  for mode in ("dense", "sparse")]
        assert tables[0].num_rows > 0
        for col in tables[0].column_names:
            assert np.array_equal(tables[0][col].to_numpy(), tables[1][col].to_numpy(),
                                  equal_nan=pa.types.is_floating(tables[0][col].type)), col
