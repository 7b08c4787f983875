"""The table of control laws by name: what ``--controller``, ``[sim].controller`` and the
per-UAV controller process choose from.

A law is one :class:`LawSpec` here plus its module (:mod:`controllers.law` says what
its builder returns). :class:`controllers.swarm.SwarmController` takes everything
law-specific from the spec: the per-agent acceleration of the normal agents, and
whether Layer 2's estimator of the malicious gains (with the bound H_bar and the
energy function H) runs. Every law shares the sensing graph, the layers, the cage
(the desired configuration the run's metrics measure against) and the malicious
agent's (a3). The table is a :class:`controllers.table.Registry` (:data:`LAWS`);
outside this package a law is added with ``LAWS.register`` (:func:`register_law`,
README, "Extending").
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

from .config import FlockingConfig
from .conventional import conventional_law
from .law import LawBuilder
from .neighbours import use_sparse
from .paper import PaperLaw
from .paper_detect import DetectingPaperLaw
from .paper_fused import fused_paper_step
from .predict import PredictivePaperLaw
from .table import Registry, ScenarioError
from .wmsr import wmsr_law

__all__ = ["LAWS", "LawSpec", "check_law_runs", "get_law", "law_names", "preset", "register_law",
           "unregister_law"]


def _unchanged(cfg: FlockingConfig) -> FlockingConfig:
    return cfg


@dataclass(frozen=True)
class LawSpec:
    """One control law.

    Attributes
    ----------
    name : its name on the command line and in ``[sim].controller``.
    summary : one line for help texts.
    build : ``build(setup) -> law``, the normal agents' law (:mod:`controllers.law`),
        built once from the initial state.
    configure : the scenario's configuration -> this law's (e.g. the printed
        equations' switches); default unchanged.
    estimator : Layer 2 runs the estimator of the malicious gains (filter1)-(estimate):
        the controller computes H_bar (barH) when the scenario leaves it to "auto",
        hands the law the feed-forward :math:`C_{i_f}\\hat k`, and reports H and k_hat.
    cage : Layer 2 flies the desired cage (b3) around the malicious agent (figures say
        when a run's law does not).
    inproc_only : None, or why the law cannot run one row per controller process
        (``--transport udp`` is then refused with this reason, as is ``cosim controller``).
    dense_only : the law needs the all-pairs neighbour geometry (refused for swarms
        large enough to use the candidate pairs, :func:`controllers.neighbours.use_sparse`).
    fused : None, or ``fused(controller) -> step or None``: the whole swarm's sample in one
        compiled call, the same to the bit as the general evaluation, where it covers the
        controller's case (None where it does not); :mod:`controllers.paper_fused`.
    """

    name: str
    summary: str
    build: LawBuilder
    configure: Callable[[FlockingConfig], FlockingConfig] = _unchanged
    estimator: bool = False
    cage: bool = False
    inproc_only: str | None = None
    dense_only: bool = False
    fused: Callable | None = None


#: every law by name, in the order they were registered
LAWS: Registry[LawSpec] = Registry("controller")
register_law = LAWS.register
unregister_law = LAWS.unregister
law_names = LAWS.names
get_law = LAWS.get


def check_law_runs(name: str, n_agents: int, transport: str, in_process: bool) -> None:
    """ScenarioError (one line) if the law ``name`` cannot fly ``n_agents`` over
    ``transport`` (its spec's ``inproc_only`` and ``dense_only``; ``in_process``: the
    transport evaluates the whole swarm in this process)."""
    spec = get_law(name)
    if spec.inproc_only and not in_process:
        raise ScenarioError(f"--controller {name}: in process only (--transport inproc), not "
                            f"--transport {transport} ({spec.inproc_only})")
    if spec.dense_only and use_sparse(n_agents):
        raise ScenarioError(f"--controller {name}: all-pairs neighbours only, "
                            f"[swarm].n_agents = {n_agents} uses the candidate pairs")


def preset(cfg: FlockingConfig, name: str) -> FlockingConfig:
    """The configuration for the law ``name``: its ``configure``, and ``law = name``."""
    return replace(get_law(name).configure(cfg), law=name)


def _literal(cfg: FlockingConfig) -> FlockingConfig:
    return replace(cfg, layer2_include_malicious=False, switch="sign", guard_rho_m=None,
                   R_add_m=None, alpha_max_mps2=None,
                   estimator=replace(cfg.estimator, sign="printed"))


for _spec in (
    LawSpec("paper", "the paper's laws, (b3) with the estimator and (u3); the scenario's "
            "settings (proof-consistent by default)", PaperLaw, estimator=True,
            cage=True, fused=fused_paper_step),
    LawSpec("paper-literal", "the paper's laws exactly as printed: (estimate) with its "
            "printed sign, (b3) over V_l, sgn in (u3) with unbounded gains, no guard",
            PaperLaw, _literal, estimator=True, cage=True, fused=fused_paper_step),
    LawSpec("conventional", "every normal agent on the conventional law (a2)",
            conventional_law),
    LawSpec("wmsr", "every normal agent on (a2) with its velocity consensus W-MSR-trimmed "
            "(the F largest and F smallest per component; F = [wmsr].F), potential kept",
            wmsr_law),
    LawSpec("paper-predict", "the paper's laws on each agent's prediction of the state when "
            "its set-point applies, [sim].delay_steps ahead", PredictivePaperLaw, estimator=True,
            cage=True),
    LawSpec("paper-detect", "no identity given: every agent on (a2) until the residual "
            "detector ([detect]) flags one, then its neighbours on (b3) with the estimator and "
            "the rest on (u3), built at that sample", DetectingPaperLaw, dense_only=True),
):
    register_law(_spec)
