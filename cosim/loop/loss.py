"""Set-point loss in process: the radio losing set-points, made deterministic.

``[sim].setpoint_loss`` = p (``cosim run --setpoint-loss P``) loses each UAV's set-point
of each control period with probability p, and the plant does what the UDP plant does
in real time (:mod:`cosim.net.plant_proc`, clock ``realtime``) when the set-point of a
period is missing::

    controller.step(state_n) -> u_n        # the N set-points computed at step n
    SetpointLoss: row i of u_n lost?       #   delivered: u_n[i] is applied (and remembered)
                                           #   lost, the last delivered one u_m[i] is at most
                                           #   hold_steps periods old (n - m <= hold_steps):
                                           #   u_m[i] again ("held")
                                           #   lost and older (or none yet): zero
                                           #   acceleration ("fallback")
    [DelayedPlant: D periods later]  ->  plant.step(...)

``hold_steps`` = floor([sim].setpoint_hold_ms / control period), as the UDP plant
computes it from ``--hold-ms`` / ``[net].hold_ms`` (the same default, 100 ms: 5
periods at 50 Hz). With a control delay (``[sim].delay_steps`` = D, :mod:`cosim.loop.delay`)
the loss acts before the delay line: a set-point is lost or delivered when it is
computed and what the plant gets is that decision D periods later, so the age of a held
set-point is counted from the period it was due, as the UDP plant counts it from its
stamp. Zero acceleration is the fallback of every plant (the ideal plant keeps its
velocity; the aircraft plants' flight computers fly straight and level).

Losses. One uniform draw per UAV per control period, whatever happens, from a stream of
its own: ``numpy.random.SeedSequence(seed, spawn_key=(0x5E7105,))`` with ``seed`` the
run's seed (:func:`loss_rng`), in PCG64; period n's draws are ``rng.random(N)`` (UAV
i's is element i). The initial state (``default_rng(seed)``), the JSBSim turbulence
(``seed * 1000 + k``) and the UDP impairment (its own tag) use the seed otherwise, so
the losses are independent of them and the same seed gives the same losses.

* Bernoulli (``[sim].setpoint_loss_burst_periods`` unset): lost when the draw is < p.
* Gilbert-Elliott (``setpoint_loss_burst_periods`` = L, the mean length of a run of
  lost periods): per UAV a two-state chain, lost in the bad state, starting in the
  stationary distribution (bad when period 0's draw is < p), then

  .. math:: P(\\text{good} \\to \\text{bad}) = p_{gb} = \\frac{p}{L (1 - p)}, \\qquad
            P(\\text{bad} \\to \\text{good}) = p_{bg} = \\frac{1}{L}

  (bad -> good when the draw is < p_bg; good -> bad when it is < p_gb), whose stationary
  loss rate is p :math:`= p_{gb} / (p_{gb} + p_{bg})`. L = 1 / (1 - p) is the Bernoulli
  channel again; p_gb <= 1 needs L >= p / (1 - p) (:func:`check_setpoint_loss`).

Counted per UAV (lists of N, in summary.json ``counters``): ``setpoint_lost`` (set-points
lost, including any of the last D still in the delay line at the end), of them
``setpoint_held`` and ``setpoint_fallback`` (lost = held + fallback). p = 0 is no
wrapper at all (the run is the lossless one to the bit). In process only: over UDP the
links are impaired by ``[net.impair]`` instead (:mod:`cosim.net.impair`).
"""
from __future__ import annotations

import numpy as np

from cosim.errors import ScenarioError
from cosim.plants.base import PlantWrapper

__all__ = ["LOSS_KEYS", "SetpointLoss", "check_setpoint_loss", "hold_steps", "loss_rng"]

#: Tags this use of the run's seed apart from its others (initial state, turbulence,
#: the UDP impairment's 0x1A7A1E).
_STREAM_TAG = 0x5E7105
#: the [sim] keys of the set-point loss
LOSS_KEYS = ("setpoint_loss", "setpoint_loss_burst_periods", "setpoint_hold_ms")


def loss_rng(seed: int) -> np.random.Generator:
    """The set-point loss stream of a run of seed ``seed`` (see the module docstring)."""
    ss = np.random.SeedSequence(int(seed), spawn_key=(_STREAM_TAG,))
    return np.random.Generator(np.random.PCG64(ss))


def hold_steps(hold_ms: float, dt_s: float) -> int:
    """Control periods a lost set-point's predecessor is held: floor(hold / period), as the
    UDP plant's ``--hold-ms`` (:class:`cosim.net.plant_proc.PlantServer`)."""
    return int(hold_ms / 1e3 / dt_s + 1e-9)


def check_setpoint_loss(sim: dict, transport: str, in_process: bool) -> None:
    """Refuse (ScenarioError, one line) a loss the run cannot have: over a transport that is
    not in process (``in_process``), or a burst length whose Gilbert-Elliott chain does not
    exist (p_gb > 1). The ranges of the keys themselves are the schema's
    (:mod:`cosim.config.scenario`)."""
    p, burst = sim["setpoint_loss"], sim["setpoint_loss_burst_periods"]
    if p > 0 and not in_process:
        raise ScenarioError(f"[sim].setpoint_loss = {p:g}: the set-point loss is in-process "
                            f"only (--transport inproc); over {transport} use [net.impair] / "
                            "--impair")
    if p > 0 and burst is not None and burst < p / (1.0 - p):
        raise ScenarioError(f"[sim].setpoint_loss_burst_periods must be >= p / (1 - p) = "
                            f"{p / (1.0 - p):.4g} for [sim].setpoint_loss = {p:g}, got {burst:g}")


class SetpointLoss(PlantWrapper):
    """``plant`` behind a lossy set-point link (see the module docstring).

    Parameters
    ----------
    plant : any :class:`cosim.plants.base.Plant` (or a :class:`cosim.loop.delay.DelayedPlant`),
        local ENU, (N, m) arrays.
    loss : p in (0, 1), the probability (stationary rate) that a UAV's set-point of a
        period is lost.
    hold_steps : periods the last delivered set-point is held after it was due (>= 0).
    seed : the run's seed (:func:`loss_rng`).
    burst_periods : L, the mean length of a loss burst (Gilbert-Elliott); None: Bernoulli.

    Attributes
    ----------
    delivered_mps2 : (N, m) what was passed on at the last step, m/s^2, ENU (None before).
    lost, held, fallback : (N,) int arrays, the counts of the module docstring.
    """

    def __init__(self, plant, loss: float, hold_steps: int, seed: int,
                 burst_periods: float | None = None):
        if not 0.0 < loss < 1.0:
            raise ValueError(f"loss must be in (0, 1) for a SetpointLoss, got {loss!r}")
        if int(hold_steps) < 0:
            raise ValueError(f"hold_steps must be >= 0, got {hold_steps!r}")
        self._plant = plant
        # a hold longer than any run is "forever" (and stays an int64 in the comparison)
        self.loss, self.hold_steps = float(loss), min(int(hold_steps), 2**62)
        self.n_agents, self.dim = plant.n_agents, plant.dim
        self._rng = loss_rng(seed)
        self._ge = None
        if burst_periods is not None:
            p_bg = 1.0 / float(burst_periods)
            p_gb = self.loss * p_bg / (1.0 - self.loss)
            if not 0.0 < p_gb <= 1.0:
                raise ValueError(f"no Gilbert-Elliott chain for loss {loss!r}, burst "
                                 f"{burst_periods!r} (p_gb = {p_gb:g})")
            self._ge = (p_gb, p_bg)
        self._bad: np.ndarray | None = None    # Gilbert-Elliott state, (N,) bool
        n = self.n_agents
        self._last = np.zeros((n, self.dim))   # the last delivered set-point of each UAV
        self._last_step = np.full(n, -1, dtype=np.int64)   # its period; -1: none yet
        self._step = 0
        self.lost = np.zeros(n, dtype=np.int64)
        self.held = np.zeros(n, dtype=np.int64)
        self.fallback = np.zeros(n, dtype=np.int64)
        self.delivered_mps2: np.ndarray | None = None

    def lost_now(self) -> np.ndarray:
        """(N,) bool: which UAVs' set-points of this period are lost (one draw each)."""
        u = self._rng.random(self.n_agents)
        if self._ge is None:
            return u < self.loss
        p_gb, p_bg = self._ge
        if self._bad is None:
            self._bad = u < self.loss                      # the stationary distribution
        else:
            self._bad = np.where(self._bad, u >= p_bg, u < p_gb)
        return self._bad.copy()

    def step(self, accel_cmd_mps2: np.ndarray) -> None:
        """Deliver, hold or replace by zero each row of ``accel_cmd_mps2`` (N, m), then step."""
        u = np.array(accel_cmd_mps2, dtype=float, copy=True)
        lost = self.lost_now()
        ok = ~lost
        self._last[ok] = u[ok]
        self._last_step[ok] = self._step
        young = lost & (self._last_step >= 0) & (self._step - self._last_step <= self.hold_steps)
        old = lost & ~young
        u[young] = self._last[young]
        u[old] = 0.0
        self.lost += lost
        self.held += young
        self.fallback += old
        self._step += 1
        self.delivered_mps2 = u
        self._plant.step(u)

    def counters(self) -> dict[str, list[int]]:
        return {**self._plant.counters(), "setpoint_lost": self.lost.tolist(),
                "setpoint_held": self.held.tolist(), "setpoint_fallback": self.fallback.tolist()}
