"""The constants of the swarm's control laws, one frozen dataclass."""
from __future__ import annotations

from dataclasses import dataclass, field

from .detect import DetectConfig
from .estimator import EstimatorConfig
from .malicious import MaliciousAgent, MaliciousGains

__all__ = ["FlockingConfig"]


@dataclass(frozen=True)
class FlockingConfig:
    """Every constant of the swarm's control laws (SI units).

    ``law`` names the law of the normal agents, a key of
    :data:`controllers.registry.LAWS`; :func:`controllers.registry.preset` sets it
    together with that law's settings. The three ``*_literal``-style switches
    select the paper's printed equations where they differ from its proof (see
    docs/paper_notes.md).
    """

    R_m: float
    E: float
    malicious: int
    gains: MaliciousGains
    law: str = "paper"
    # steps of the malicious agent's gains: ((t0_s, MaliciousGains), ...), t0_s increasing
    # (controllers.malicious.scheduled_gains); empty: ``gains`` for the whole run
    gains_schedule: tuple = ()
    # moves of the malicious role: ((t0_s, agent), ...), t0_s increasing; from t0_s on that
    # agent runs (a3) with the gains in force and the one before it is normal again
    role_schedule: tuple = ()
    # the other malicious agents, (MaliciousAgent, ...): each gets its own Layer 2, cage and
    # estimator (controllers.swarm); empty: one malicious agent, ``malicious``
    others: tuple = ()
    R_add_m: float | None = None        # edge-creation radius; None: R (literal)
    # Layer 2, (b3)
    kappa_v: float = 6.0
    kappa_x: float = 2.0
    cage_radius_m: float = 12.0
    # the desired configuration (controllers.cage.SHAPES): "regular" is Lemma 1's
    cage_shape: str = "regular"
    H_bar: float | None = None          # None: computed from (barH) at t = 0
    imath: float = 1.0
    layer2_include_malicious: bool = True   # False: (b3) as printed (V_l)
    estimator: EstimatorConfig = field(default=None)  # type: ignore[assignment]
    k_bound: tuple[float, float, float] = (1.0, 1.0, 1.0)
    # Layer 3, (u3)
    gamma_kp: float = 1.0
    alpha0: float = 0.0
    switch: str = "sat"
    switch_width_mps: float = 0.05
    alpha_max_mps2: float | None = None  # projection of the gains alpha; None: unbounded (literal)
    guard_rho_m: float | None = None    # None: no guard (literal)
    guard_weight: float = 1.0
    # the pair weight 2 s_ref / (|N_k(0)| + |N_p(0)|) on (u3)'s pair terms
    # (controllers.adaptive); None: unweighted (literal)
    degree_normalised_ref: float | None = None
    # 3-D: every normal agent's u_z -= climb_damping_per_s * v_z (controllers.vertical),
    # a zero climb-rate reference for the flock, 1/s; None: off (literal)
    climb_damping_per_s: float | None = None
    # the W-MSR baseline (controllers.wmsr): values trimmed on each side
    wmsr_F: int = 1
    # the known control delay (controllers.predict): commands reach the plant delay_steps
    # control periods of control_period_s (s) after the state they were computed from
    delay_steps: int = 0
    control_period_s: float | None = None
    # the residual detector of --controller paper-detect (controllers.detect): [detect]
    detect: DetectConfig = field(default_factory=DetectConfig)

    def malicious_agents(self) -> tuple[MaliciousAgent, ...]:
        """Every malicious agent, ``malicious`` first, then ``others`` in their order."""
        first = MaliciousAgent(int(self.malicious), self.gains, self.gains_schedule,
                               self.role_schedule)
        return (first, *self.others)

    def malicious_ids(self) -> tuple[int, ...]:
        """The malicious agents' ids, ``malicious`` first."""
        return tuple(a.id for a in self.malicious_agents())
