"""Seeded network impairment of the links of a UDP run: loss, delay, duplication, reordering,
corruption (``[net.impair]``, ``cosim run --impair``).

Pure: no sockets, no clock. :class:`LinkImpairment` takes one datagram and the
time it is sent and returns what the network delivers: a list of
``(release_s, bytes)``, empty when the datagram is lost, two entries when it is
duplicated. The caller (:class:`cosim.transport.outbox.Outbox`) sends each copy
at its release time. Per datagram, in this order (as Linux netem):

1. **loss**: Bernoulli with probability ``loss``; and, if ``ge_p_gb`` is set, a
   Gilbert-Elliott channel: before each datagram the state moves good -> bad with
   probability ``ge_p_gb`` and bad -> good with ``ge_p_bg``; the datagram is then
   lost with probability ``ge_loss_good`` / ``ge_loss_bad`` of its state. A datagram
   is lost if either model drops it. The long-run Gilbert-Elliott loss rate is

   .. math:: \\pi_b\\,\\ell_b + (1 - \\pi_b)\\,\\ell_g, \\qquad
       \\pi_b = \\frac{p_{gb}}{p_{gb} + p_{bg}},

   and with ``ge_loss_bad = 1``, ``ge_loss_good = 0`` a loss burst lasts
   :math:`1/p_{bg}` datagrams on average (geometric).
2. **duplication**: with probability ``dup`` a second copy is delivered.
3. per copy, **corruption**: with probability ``corrupt`` one bit, chosen uniformly
   over the datagram, is flipped (the receiver's CRC-16 detects every single-bit
   error, and the signature fails too: the frame is dropped and counted there);
4. per copy, **delay**: ``delay_ms`` plus a jitter uniform in ``[-jitter_ms,
   +jitter_ms]`` (clipped at 0), and **reordering**: with probability ``reorder``
   the copy is held ``reorder_ms`` longer, so datagrams sent after it overtake it.

Every datagram consumes the same number of draws (:data:`_DRAWS`) whatever the
settings, from a random stream of its own link: :func:`link_rng` derives it from
the run's seed and the link's name with :class:`numpy.random.SeedSequence`
(the name's BLAKE2b hash as spawn key, never Python's ``hash()``, which is salted
per process). The same seed and the same sequence of datagrams on a link give the
same drops on any machine. (Which datagrams a lock-stepped process sends does
depend on time: its re-sends are timed. The run's result does not.)

Link classes: what a process sends is impaired by its class's settings, the
section's keys overridden by ``[net.impair.<class>]``: ``states`` (a plant's
states, to the router), ``setpoints`` (a controller's set-points to its plant and
their copies to the router), ``relay`` (what the router sends: the batches of
states to the controllers, its ticks and end-of-run messages to the plants).
A link is named ``SENDER>RECEIVER`` (``plant3>router``, ``controller3>plant3``,
``router>controller3``) after the process names of :mod:`cosim.net.supervisor`.

Counters per link (:class:`ImpairCounters`): ``sent`` (datagrams offered),
``dropped`` (lost by the loss models), ``duplicated`` (datagrams delivered
twice), and per delivered copy ``corrupted``, ``reordered`` (held back
``reorder_ms``) and ``delayed`` (released later than sent).
"""
from __future__ import annotations

import hashlib
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields

import numpy as np

from cosim.errors import ScenarioError

__all__ = [
    "IMPAIR_KEYS",
    "LINK_CLASSES",
    "ImpairCounters",
    "ImpairParams",
    "Impairment",
    "LinkImpairment",
    "format_impair_spec",
    "impair_default",
    "link_rng",
    "merge_impair",
    "parse_impair_spec",
    "summarise_links",
]

#: The link classes, by the role of the sending process (see the module docstring).
LINK_CLASSES = ("states", "setpoints", "relay")
_ROLE_CLASS = {"plant": "states", "controller": "setpoints", "router": "relay"}

#: Draws per datagram: GE transition, GE loss, Bernoulli loss, dup, then per copy (2):
#: corrupt, bit position, jitter, reorder.
_DRAWS = 12
#: Tags this use of the run's seed apart from its other uses (initial state, turbulence).
_STREAM_TAG = 0x1A7A1E


@dataclass(frozen=True)
class ImpairParams:
    """The impairment of one link (probabilities per datagram; times in ms).

    The defaults are no impairment. Ranges (checked by the scenario schema,
    :mod:`cosim.config.scenario`): probabilities in [0, 1), ``ge_p_bg`` in (0, 1] and
    ``ge_loss_bad`` in [0, 1]; times >= 0.
    """

    loss: float = 0.0
    dup: float = 0.0
    reorder: float = 0.0
    reorder_ms: float = 10.0
    delay_ms: float = 0.0
    jitter_ms: float = 0.0
    corrupt: float = 0.0
    ge_p_gb: float | None = None
    ge_p_bg: float | None = None
    ge_loss_good: float = 0.0
    ge_loss_bad: float = 1.0

    @property
    def active(self) -> bool:
        """False when every datagram is delivered once, at once, unchanged."""
        return bool(self.loss or self.dup or self.reorder or self.delay_ms or self.jitter_ms
                    or self.corrupt or self.ge_p_gb)

    @classmethod
    def of_class(cls, table: Mapping | None, link_class: str) -> ImpairParams:
        """The settings of ``link_class`` from a checked ``[net.impair]`` table: its keys,
        overridden by its ``[net.impair.<link_class>]`` subtable."""
        table = dict(table or {})
        d = {k: v for k, v in table.items() if k in IMPAIR_KEYS}
        d.update(table.get(link_class) or {})
        return cls(**d)


#: The keys of ``[net.impair]`` (and of each class's subtable).
IMPAIR_KEYS = tuple(f.name for f in fields(ImpairParams))
_DEFAULTS = {f.name: f.default for f in fields(ImpairParams)}


def impair_default(key: str):
    """The default of ``[net.impair].key`` (:class:`ImpairParams`)."""
    return _DEFAULTS[key]


@dataclass
class ImpairCounters:
    """What the impairment did on one link (see the module docstring)."""

    sent: int = 0
    dropped: int = 0
    duplicated: int = 0
    reordered: int = 0
    corrupted: int = 0
    delayed: int = 0

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


def _name_key(name: str) -> int:
    """A stable 64-bit integer of a link's name (the same in every process and run)."""
    return int.from_bytes(hashlib.blake2b(name.encode(), digest_size=8).digest(), "little")


def link_rng(seed: int, link_name: str) -> np.random.Generator:
    """The random stream of link ``link_name`` in a run of seed ``seed``."""
    ss = np.random.SeedSequence(int(seed), spawn_key=(_STREAM_TAG, _name_key(link_name)))
    return np.random.Generator(np.random.PCG64(ss))


def _flip_bit(data: bytes, bit: int) -> bytes:
    b = bytearray(data)
    b[bit >> 3] ^= 1 << (bit & 7)
    return bytes(b)


class LinkImpairment:
    """The seeded impairment of one link (see the module docstring).

    Parameters
    ----------
    params : the link's settings.
    seed : the run's seed; with ``name`` it gives the link's random stream.
    name : the link's name, e.g. ``"plant3>router"``.
    """

    def __init__(self, params: ImpairParams, seed: int, name: str):
        self.params, self.name = params, name
        self.counters = ImpairCounters()
        self._rng = link_rng(seed, name)
        self._bad = False  # Gilbert-Elliott state

    def _lost(self, u: np.ndarray) -> bool:
        p = self.params
        lost = u[2] < p.loss
        if p.ge_p_gb is not None:
            self._bad = (u[0] >= p.ge_p_bg) if self._bad else (u[0] < p.ge_p_gb)
            lost |= u[1] < (p.ge_loss_bad if self._bad else p.ge_loss_good)
        return bool(lost)

    def apply(self, now_s: float, data: bytes) -> list[tuple[float, bytes]]:
        """What the network delivers of ``data`` sent at ``now_s`` (s, any clock): a list of
        ``(release_s, bytes)``, in the order the copies were made (empty: lost)."""
        p, c = self.params, self.counters
        c.sent += 1
        u = self._rng.random(_DRAWS)
        if self._lost(u):
            c.dropped += 1
            return []
        copies = 2 if u[3] < p.dup else 1
        c.duplicated += copies - 1
        out = []
        for k in range(copies):
            corrupt, bit, jitter, reorder = u[4 + 4 * k:8 + 4 * k]
            d = data
            if corrupt < p.corrupt and data:
                d = _flip_bit(data, int(bit * len(data) * 8))
                c.corrupted += 1
            delay_ms = max(0.0, p.delay_ms + p.jitter_ms * (2.0 * jitter - 1.0))
            if reorder < p.reorder:
                delay_ms += p.reorder_ms
                c.reordered += 1
            if delay_ms > 0.0:
                c.delayed += 1
            out.append((now_s + delay_ms / 1e3, d))
        return out


class Impairment:
    """The impairment of every link one process sends on, one :class:`LinkImpairment` per
    destination, made on first use.

    Parameters
    ----------
    table : the run's checked ``[net.impair]`` table (None: no impairment).
    seed : the run's seed.
    sender : the process's name (``plant3``, ``controller3``, ``router``); its role
        (the name without the digits) gives the link class.
    peers : address -> (name, uav) of the processes it sends to; an address not in it
        is named ``HOST:PORT`` (uav None).
    uav : the sender's UAV (plants, controllers), else None: a link's UAV is the
        sender's, or for the router's links the receiver's.
    """

    def __init__(self, table: Mapping | None, seed: int, sender: str,
                 peers: Mapping[tuple[str, int], tuple[str, int | None]],
                 uav: int | None = None):
        role = sender.rstrip("0123456789")
        self.link_class = _ROLE_CLASS[role]
        self.params = ImpairParams.of_class(table, self.link_class)
        self.seed, self.sender, self.uav = int(seed), sender, uav
        self._peers = dict(peers)
        self.links: dict[tuple[str, int], LinkImpairment | None] = {}
        self._uav_of: dict[str, int | None] = {}

    @property
    def active(self) -> bool:
        return self.params.active

    def model_for(self, dest: tuple[str, int]) -> LinkImpairment | None:
        """The link to ``dest`` (None when this class is not impaired)."""
        try:
            return self.links[dest]
        except KeyError:
            pass
        model = None
        if self.params.active:
            peer, peer_uav = self._peers.get(tuple(dest), (f"{dest[0]}:{dest[1]}", None))
            name = f"{self.sender}>{peer}"
            model = LinkImpairment(self.params, self.seed, name)
            self._uav_of[name] = self.uav if self.uav is not None else peer_uav
        self.links[dest] = model
        return model

    def report(self) -> dict:
        """``{link name: {"class", "uav", counters...}}`` of the links used so far."""
        return {m.name: {"class": self.link_class, "uav": self._uav_of[m.name],
                         **m.counters.as_dict()}
                for m in self.links.values() if m is not None}


def summarise_links(links: Mapping[str, Mapping], n: int) -> dict:
    """Totals of a run's link reports (:meth:`Impairment.report`, merged): ``by_class``
    {class: counters} and ``by_uav`` (N entries of {class: counters})."""
    zero = ImpairCounters().as_dict()
    by_class = {c: dict(zero) for c in LINK_CLASSES}
    by_uav = [{c: dict(zero) for c in LINK_CLASSES} for _ in range(n)]
    for rep in links.values():
        cls, uav = rep["class"], rep.get("uav")
        for k in zero:
            by_class[cls][k] += int(rep.get(k, 0))
            if uav is not None and 0 <= uav < n:
                by_uav[uav][cls][k] += int(rep.get(k, 0))
    return {"by_class": by_class, "by_uav": by_uav}


def parse_impair_spec(text: str, what: str = "--impair") -> dict:
    """``"loss=0.2,dup=0.05,states.delay_ms=20"`` -> ``{"loss": 0.2, "dup": 0.05,
    "states": {"delay_ms": 20.0}}`` (names and numbers only: the ranges are the
    schema's, :func:`cosim.config.scenario.check_impair_table`)."""
    out: dict = {}
    for item in (x.strip() for x in text.split(",")):
        if not item:
            continue
        name, eq, value = item.partition("=")
        cls, dot, key = name.strip().rpartition(".")
        if not eq or (dot and cls not in LINK_CLASSES) or key not in IMPAIR_KEYS:
            raise ScenarioError(
                f"{what} {item}: expected KEY=NUMBER or CLASS.KEY=NUMBER with KEY one of "
                f"{', '.join(IMPAIR_KEYS)} and CLASS one of {', '.join(LINK_CLASSES)}")
        try:
            number = float(value)
        except ValueError:
            raise ScenarioError(f"{what} {item}: [net.impair].{key}: expected a number, "
                                f"got {value.strip()!r}") from None
        (out.setdefault(cls, {}) if dot else out)[key] = number
    return out


def merge_impair(base: Mapping | None, over: Mapping) -> dict:
    """``[net.impair]`` ``base`` with the keys of ``over`` replacing its own, key by key
    (also inside each class's subtable): what ``--impair`` does to the scenario's."""
    out = {k: (dict(v) if isinstance(v, Mapping) else v) for k, v in (base or {}).items()}
    for k, v in over.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), dict):
            out[k].update(v)
        else:
            out[k] = dict(v) if isinstance(v, Mapping) else v
    return out


def format_impair_spec(table: Mapping) -> str:
    """The inverse of :func:`parse_impair_spec` for the keys that differ from the default
    (``repr`` of each number: it reads back to the same float)."""
    items = [f"{k}={float(v)!r}" for k, v in table.items()
             if k in IMPAIR_KEYS and v is not None and v != _DEFAULTS[k]]
    for cls in LINK_CLASSES:
        items += [f"{cls}.{k}={float(v)!r}" for k, v in (table.get(cls) or {}).items()
                  if v is not None]
    return ",".join(items)
