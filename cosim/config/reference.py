"""docs/scenario.md, the reference of every scenario key, written from the schema.

``cosim keys`` prints it, ``cosim keys --write docs/scenario.md`` writes it and
``cosim keys --check docs/scenario.md`` exits 1 when the file is not what the schema
gives (tests/test_scenario_reference.py runs that check). Each key's type, default,
allowed values and range come from its :class:`~cosim.config.scenario.Key`; its meaning from
:data:`MEANING` below, which must name every key of the schema.
"""
from __future__ import annotations

from cosim.config.schema import (IMPAIR_SCHEMA, NUM, OPTIONAL_SECTIONS, REQ, SCHEMA, Key,
                                 RegistryNames)

__all__ = ["MEANING", "reference_text"]

#: what each section is for
SECTIONS = {
    "scenario": "the run: its name, dimension, duration and seed",
    "swarm": "the agents, the malicious ones, the sensing model",
    "initial": "the initial state (positions as written, speeds and headings drawn from "
               "the seed)",
    "malicious": "the malicious agent's gains k = (k_v, k_a, k_r) of (a3); `[malicious.<id>]` "
                 "tables give the same keys for one of several malicious agents, each "
                 "falling back to `[malicious]`",
    "layer2": "Layer 2, the malicious agent's neighbours: (b3) and the desired cage",
    "estimator": "Layer 2's estimator of k: the filters (filter1-2) and (estimate)",
    "layer3": "Layer 3, every other normal agent: (u3) and its adaptive gains",
    "wmsr": "the W-MSR baseline (`--controller wmsr`, controllers/wmsr.py)",
    "detect": "the residual detector of `--controller paper-detect` (controllers/detect.py)",
    "sim": "rates, the law, the plant, control delay and set-point loss",
    "outcome": "the thresholds of the outcome rules (cosim/measure/metrics.py)",
    "flight": "the aircraft plants (`pointmass`, `jsbsim`)",
    "net": "`--transport udp`: where the processes are and how they are clocked "
           "(docs/udp.md); the command line overrides each key",
    "net.impair": "the seeded network impairment of a UDP run (cosim/net/impair.py); each "
                  "link class's table `[net.impair.states]`, `[net.impair.setpoints]`, "
                  "`[net.impair.relay]` overrides the keys it sets",
}

#: "section.key" -> what it means
MEANING = {
    "scenario.name": "names the run directory and the outputs (a plain name: no '/')",
    "scenario.description": "one line for the reader",
    "scenario.dim": "2 (planar) or 3",
    "scenario.duration_s": "simulated time, s (at least one control period)",
    "scenario.seed": "seed of the initial speeds and headings (and of loss, impairment)",
    "swarm.n_agents": "number of UAVs N",
    "swarm.malicious": "the malicious agent's id, or a list of distinct ids",
    "swarm.layer2": "Layer 2 as given (default: the malicious agent's neighbours at t = 0)",
    "swarm.sensing_radius_m": "sensing radius R, m",
    "swarm.edge_add_radius_m": "an edge forms only below this distance and is kept up to "
                               "R (hysteresis; in (0, R]; unset: R)",
    "swarm.potential_E": "E, the bounded potential's value at R",
    "swarm.climb_damping_per_s": "3-D only: each normal agent's u_z -= k v_z, 1/s "
                                 "(controllers/vertical.py); unset: off",
    "initial.positions_m": "N rows of dim numbers, m (ENU)",
    "initial.malicious_position": "`given`, or `balance`: the malicious agent moved to the "
                                  "balance point of its neighbours' repulsion",
    "initial.speed_range_mps": "[low, high] of the initial speeds, m/s",
    "initial.heading_range_rad": "[low, high] of the initial headings, rad",
    "initial.altitude_m": "aircraft plants: the altitude of z = 0, m",
    "initial.origin_lat_deg": "geodetic latitude of the local frame's origin (WGS-84), deg: "
                              "the JSBSim plant's reference point and the MAVLink viewer "
                              "output's; 45.5 is where JSBSim's gravity is g0",
    "initial.origin_lon_deg": "geodetic longitude of the origin (WGS-84), deg",
    "initial.origin_alt_m": "height of the origin above the WGS-84 ellipsoid, m: an aircraft "
                            "flies at this + its altitude",
    "initial.layer2_perturb": "an irregular cage for studies: each malicious agent's initial "
                              "neighbours moved by this fraction of their distance to it, in "
                              "a random direction seeded by the run's seed",
    "initial.layer2_rotate": "... and turned about it at random",
    "malicious.k_v": "velocity gain (Assumption 1 bounds |k| only)",
    "malicious.k_a": "attraction gain",
    "malicious.k_r": "repulsion gain",
    "malicious.schedule": "steps of the gains `[{t_s = 20.0, k_v = .., k_a = .., k_r = ..}, "
                          "...]`, t_s increasing; an entry with `agent = ID` moves the role "
                          "to that agent",
    "layer2.kappa_v": "velocity gain of (b3)",
    "layer2.kappa_x": "position gain of (b3)",
    "layer2.cage_radius_m": "the desired cage's radius delta_bar, m (in (0, R))",
    "layer2.H_bar": "the bound H_bar of (barH): `auto` (computed) or a number > 0",
    "layer2.imath": "the constant i of (b3)",
    "layer2.sum_over": "`V_g` (the proof's sum, with the malicious agent) or `V_l` (as "
                       "printed)",
    "layer2.shape": "the desired cage: `regular` (Lemma 1, the paper's) or `start` (the "
                    "members' offsets at t = 0, the malicious agent at rest there)",
    "estimator.filter_gain_a": "a of the filters (filter1-2)",
    "estimator.gamma_diag": "Gamma_k as its diagonal (give this or gamma_matrix)",
    "estimator.gamma_matrix": "Gamma_k as 3 rows of 3 (positive definite)",
    "estimator.k_hat0": "the initial estimate k_hat(0)",
    "estimator.k_bound": "k_bar, the bound of the projection",
    "estimator.sign": "`proof` (the sign the proof needs) or `printed`",
    "estimator.leakage_per_s": "sigma-modification: - sigma Gamma (k_hat - k_hat0), 1/s; "
                               "0: none",
    "layer3.gamma_kp": "adaptation gain of (u3)",
    "layer3.alpha0": "initial adaptive gain alpha(0)",
    "layer3.switch": "`sat` (boundary layer), `sign` (as printed) or `sat-sampled` (the "
                     "boundary layer widened to 2 dt x the agent's summed gains: stable "
                     "when sampled)",
    "layer3.switch_width_mps": "the boundary layer's width, m/s",
    "layer3.alpha_max_mps2": "projection of the adaptive gains onto alpha <= this "
                             "(>= alpha0); unset: unbounded",
    "layer3.guard": "`none`, or `barrier`: Layer 3 repelled from the malicious agent's disc",
    "layer3.guard_width_m": "the barrier's width beyond R, m",
    "layer3.guard_weight": "the barrier's weight w",
    "layer3.degree_normalised_ref": "(u3)'s pair terms weighted by 2 ref / (|N_k(0)| + "
                                    "|N_p(0)|); unset: unweighted",
    "wmsr.F": "the F largest and F smallest neighbour velocities trimmed per component",
    "detect.threshold_mps2": "a UAV is flagged when its residual stays above this, m/s^2",
    "detect.hold_s": "... for this long, s",
    "detect.command_limit_mps2": "the command limit the prediction applies, m/s^2; unset: "
                                 "`[flight].accel_limit_mps2` on an aircraft plant, none on "
                                 "the ideal plant",
    "sim.control_rate_hz": "control rate (the plant integrates one period per step), Hz",
    "sim.output_rate_hz": "telemetry rate; must divide control_rate_hz, Hz",
    "sim.controller": "the law (`cosim run --controller`)",
    "sim.plant": "the plant (`cosim run --plant`)",
    "sim.delay_steps": "control delay in control periods (in process only)",
    "sim.setpoint_loss": "probability that a UAV's set-point of a period is lost (in process "
                         "only)",
    "sim.setpoint_loss_burst_periods": "mean length of Gilbert-Elliott loss bursts, periods; "
                                       "unset: Bernoulli",
    "sim.setpoint_hold_ms": "the last set-point is held while at most this old, then zero "
                            "acceleration, ms",
    "outcome.containment_tol_m": "`contained` needs a containment error below this, m",
    "outcome.velocity_spread_tol_mps": "... and a velocity spread below this, m/s",
    "outcome.collision_distance_m": "`collision` below this separation, m",
    "outcome.divergence_speed_mps": "`diverged` above this speed, m/s",
    "outcome.runaway_speed_ratio": "`runaway` when the normal agents' group speed at the end "
                                   "is above this many times their mean initial speed, or "
                                   "below its inverse",
    "outcome.altitude_tol_m": "aircraft: `altitude_lost` when a UAV leaves its initial "
                              "altitude by more, m; unset: not checked",
    "flight.aircraft": "the model directory under aircraft/",
    "flight.params": "point-mass / FBL parameter TOML, relative to the scenario file; "
                     "default aircraft/<aircraft>/params.toml",
    "flight.accel_limit_mps2": "the flight computer's limit on |commanded acceleration|, "
                               "m/s^2; unset: none",
    "flight.physics_rate_hz": "the plant's integration rate, Hz",
    "flight.wind_ne_mps": "wind [north, east], m/s",
    "flight.turbulence": "Dryden turbulence (JSBSim)",
    "net.host": "the orchestrator's router: the address it binds and the others send to",
    "net.base_port": "router on B, plant i on B+1+i, controller i on B+1+N+i (B..B+2N "
                     "within 1024..65535)",
    "net.plant_hosts": "where plant i binds and is reached: one host or a list of N; "
                       "default: host",
    "net.controller_hosts": "the same for the controllers",
    "net.clock": "`lockstep` (deterministic) or `realtime`",
    "net.hold_ms": "realtime: a plant holds a late set-point this long, ms",
    "net.telemetry_out": "\"HOST:PORT\" of a MAVLink viewer",
    "net.uavs_per_process": "one process hosts K UAVs' plants, another their "
                            "controllers, each UAV with its own port, key and messages "
                            "(docs/udp.md, process hosts); 1: a process per plant and per "
                            "controller",
    "net.impair": "the `[net.impair]` table below",
    "net.impair.loss": "Bernoulli loss probability per datagram",
    "net.impair.dup": "probability of a second copy",
    "net.impair.reorder": "probability of holding a datagram reorder_ms longer",
    "net.impair.reorder_ms": "the reordering delay, ms",
    "net.impair.delay_ms": "fixed delay, ms",
    "net.impair.jitter_ms": "uniform +- jitter, ms",
    "net.impair.corrupt": "probability of one bit flipped",
    "net.impair.ge_p_gb": "Gilbert-Elliott: good -> bad per datagram (with ge_p_bg)",
    "net.impair.ge_p_bg": "Gilbert-Elliott: bad -> good per datagram (with ge_p_gb)",
    "net.impair.ge_loss_good": "loss probability in the good state",
    "net.impair.ge_loss_bad": "loss probability in the bad state",
}


def _type_text(k: Key) -> str:
    def one(t) -> str:
        if t is NUM:
            return "number"
        return {str: "string", int: "integer", list: "list", float: "number", dict: "table",
                bool: "bool"}[t]

    types = k.types if isinstance(k.types, tuple) and k.types is not NUM else (k.types,)
    text = " or ".join(one(t) for t in types)
    if k.shape is not None:
        text += " [" + " x ".join(str(s) for s in k.shape) + "]"
    elif k.item is not None and list in types:
        text += f" of {one(k.item)}"
    return text


def _default_text(k: Key) -> str:
    if k.default is REQ:
        return "required"
    if k.default is None:
        return "unset"
    if isinstance(k.default, str):
        return f'`"{k.default}"`'
    return f"`{k.default!r}`"


def _range_text(k: Key) -> str:
    if isinstance(k.allowed, RegistryNames):
        return "a registered name"
    if k.allowed is not None:
        return ", ".join(f"`{a}`" for a in k.allowed)
    return k.range_text().replace("<", "&lt;")


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def _rows(section: str, schema: dict[str, Key]) -> list[str]:
    out = ["| key | type | default | allowed / range | meaning |", "|---|---|---|---|---|"]
    for name, k in schema.items():
        out.append(f"| `{name}` | {_type_text(k)} | {_default_text(k)} | {_range_text(k)} "
                   f"| {_cell(MEANING[f'{section}.{name}'])} |")
    return out


def missing_meanings() -> list[str]:
    """Keys of the schema with no line in :data:`MEANING` (the test wants none)."""
    names = [f"{s}.{k}" for s, keys in SCHEMA.items() for k in keys]
    names += [f"net.impair.{k}" for k in IMPAIR_SCHEMA]
    return [n for n in names if n not in MEANING]


def _sentence(text: str) -> str:
    return text[0].upper() + text[1:] + "."


def reference_text() -> str:
    """The whole of docs/scenario.md."""
    missing = missing_meanings()
    if missing:
        raise KeyError(f"scenario keys without a meaning in MEANING: {', '.join(missing)}")
    lines = ["# Scenario keys", "",
             "<!-- written by `cosim keys --write docs/scenario.md` from the schema; do not "
             "edit by hand -->", "",
             "A scenario is a TOML file of the sections below. Every key is checked on load "
             "(and every `--set`): an unknown section or key, a wrong type or a value out "
             "of range is refused with one line naming `[section].key`, exit 2. Checks "
             "between keys (ids within the swarm, `edge_add_radius_m <= R`, `cage_radius_m "
             "< R`, `alpha_max_mps2 >= alpha0`, `output_rate_hz` dividing "
             "`control_rate_hz`, the port block of `[net]`) follow the key checks.", "",
             "Optional sections: " + ", ".join(f"`[{s}]`" for s in SCHEMA
                                               if s in OPTIONAL_SECTIONS) + ". "
             "A list's shape `n` is `[swarm].n_agents`, `dim` is `[scenario].dim`.", ""]
    for section, schema in SCHEMA.items():
        lines += [f"## [{section}]", "", _sentence(SECTIONS[section]), ""] + _rows(section, schema)
        lines.append("")
    lines += ["## [net.impair]", "", _sentence(SECTIONS["net.impair"]), ""]
    lines += _rows("net.impair", IMPAIR_SCHEMA) + [""]
    return "\n".join(lines)
