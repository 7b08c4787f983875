"""Process hosts: K UAVs' plants, or K UAVs' controllers, in one OS process.

``cosim run --transport udp --uavs-per-process K`` (``[net].uavs_per_process``)
starts, instead of one process per plant and per controller, ``ceil(N / K)``
plant hosts and as many controller hosts (N = 13, K = 13: two processes and
the orchestrator). A host is the command of one UAV's process with lists::

    cosim plant SCENARIO --id 0,1,2 --port 14601,14602,14603 \\
        --key-file uav0.key,uav1.key,uav2.key --summary-json p0.json,p1.json,p2.json ...
    cosim controller SCENARIO --id 0,1,2 --port ... --plant-addr H:P0,H:P1,H:P2 ...

(one value per UAV, in the order of ``--id``; ``--bind``, ``--router`` and the
other options are the host's). Nothing on the wire changes: each UAV keeps
its own node (:class:`cosim.net.plant_proc.PlantServer`,
:class:`cosim.net.controller_proc.ControllerNode`) with its own socket,
address and port, its own signing key and its own messages, exactly as in a
process of its own; the host only waits for all K sockets at once (one
``select``) and hands each datagram to its UAV's node. So a real board can
still take over any single UAV (``--external controller3``: UAV 3 is simply
in no host), and a lock-stepped run stays equal to the in-process one.

A UAV's node ends alone on the router's end-of-run message to its address
(``--kill controller3@S`` with K > 1: :mod:`cosim.net.supervisor`): it
writes its report and closes its socket; the host's other UAVs go on. The
host ends when all its nodes have, or on SIGTERM / Ctrl-C / its parent gone
(all nodes write their reports).

Real time (``--clock realtime``): a plant host paces its K plants off one
clock, the wall clock, each from its own start epoch (the router's TIMESYNC to
its own address; under one router they are the same). At the end of each
period it reads every socket of the plants due, then each due plant takes its
step by the one-UAV rule (:meth:`cosim.net.plant_proc.PlantServer.realtime_step`:
set-point n applied, else the newest older one held for at most ``--hold-ms``,
else the fallback), counted in that UAV's own report as in a process of its
own. A controller host answers each batch as it comes, as in lock step.

Each node's report is its own (``--summary-json``, as before); its ``loop_cpu_s``
is the host's CPU divided among its K UAVs (``host`` holds the host's total),
so the per-UAV reports still add up to the processes' CPU.
"""
from __future__ import annotations

import argparse
import select
import time

from cosim.errors import ScenarioError

__all__ = ["id_list", "int_list", "per_uav", "run_controllers", "run_plants"]


def id_list(text: str) -> int | list[int]:
    """``"3"`` -> 3, ``"0,1,2"`` -> [0, 1, 2]: the UAV id(s) of a process (argparse type of
    ``--id``; one id stays a number, as a one-UAV process has always read it)."""
    try:
        ids = [int(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected I or I,J,... (UAV indices), got {text!r}") \
            from None
    if len(set(ids)) != len(ids):
        raise argparse.ArgumentTypeError(f"a UAV twice in {text!r}")
    return ids[0] if len(ids) == 1 else ids


def int_list(text: str) -> int | list[int]:
    """``"14601"`` -> 14601, ``"14601,14602"`` -> a list (argparse type of ``--port``)."""
    try:
        ports = [int(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected N or N,M,... got {text!r}") from None
    return ports[0] if len(ports) == 1 else ports


#: the options that carry one value per UAV of a host (comma-separated, in ``--id`` order)
PER_UAV = ("port", "key_file", "summary_json", "plant_addr")


def per_uav(args) -> list[argparse.Namespace]:
    """One namespace per UAV of ``args.id``, each as a one-UAV process's command line
    would give it (the per-UAV options split; a count that is not one per UAV is a
    :class:`ScenarioError` naming the option)."""
    ids = args.id if isinstance(args.id, list) else [args.id]
    split: dict[str, list] = {}
    for name in PER_UAV:
        value = getattr(args, name, None)
        if value is None:
            continue
        if isinstance(value, list):
            items = value
        else:   # one UAV: the value as it is (a path may hold a comma)
            items = [value] if len(ids) == 1 else str(value).split(",")
        if len(items) != len(ids):
            raise ScenarioError(f"--{name.replace('_', '-')}: expected one value per UAV of "
                                f"--id ({len(ids)}), got {len(items)}")
        split[name] = items
    out = []
    for k, i in enumerate(ids):
        a = argparse.Namespace(**vars(args))
        a.id = i
        for name, items in split.items():
            setattr(a, name, items[k])
        out.append(a)
    return out


class NodeGroup:
    """The K nodes of one host, seen by :func:`cosim.net.common.run_node` as one node.

    ``begin`` / ``on_rx`` / ``idle`` / ``close_node``: the role's calls on one node.
    """

    report_path = None   # each node writes its own report (close())

    def __init__(self, make, node_args, begin, on_rx, idle, close_node):
        self.begin, self.on_rx, self.idle, self.close_node = begin, on_rx, idle, close_node
        self.nodes = []
        try:
            for a in node_args:
                self.nodes.append(make(a))
        except BaseException:
            for node in self.nodes:
                close_node(node)
            raise
        self.ids = [node.i for node in self.nodes]
        self.retired: dict[int, dict] = {}   # UAV -> its report when its node ended
        self.cpu0 = time.process_time()

    # run_node sets the outcome of the group: each node still running takes it
    @property
    def exit(self):
        return None

    @exit.setter
    def exit(self, value) -> None:
        for node in self._live():
            node.exit = value

    @property
    def error(self):
        return None

    @error.setter
    def error(self, value) -> None:
        for node in self._live():
            node.error = value

    def _live(self):
        return [node for node in self.nodes if node.i not in self.retired]

    def report(self) -> dict:
        return {}

    def serve(self) -> None:
        """Every node's messages as they come, one ``select`` over the K sockets; each
        node's idle timers at every turn (they act only when their time has come)."""
        self.cpu0 = time.process_time()
        for node in self.nodes:
            self.begin(node)
        live = {node.link.fileno(): node for node in self.nodes}
        turn_s = min(node.resend_s for node in self.nodes)
        watch = self.nodes[0].watch
        while live and not watch.orphaned():
            wait = turn_s
            due = [t for t in (n.link.next_due() for n in live.values()) if t is not None]
            if due:
                wait = max(0.0, min(wait, min(due) - time.monotonic()))
            ready, _, _ = select.select(list(live), [], [], wait)
            now = time.monotonic()
            for fd in ready:
                node = live[fd]
                for rx in node.link.recv_all():
                    if self.on_rx(node, rx, now):
                        del live[fd]
                        self._retire(node)
                        break
            for node in live.values():
                if due:
                    node.link.flush()
                self.idle(node, now)
        for node in live.values():
            node.exit = "orphaned"

    def serve_realtime(self) -> None:
        """Plants in real time (see the module docstring): one ``select`` over the K
        sockets until the next period ends (or the next hello is due before the start),
        then the sockets of the plants due read to the last datagram and those plants
        stepped, in UAV order."""
        self.cpu0 = time.process_time()
        live = {node.link.fileno(): node for node in self.nodes}
        epoch: dict[int, float] = {}   # UAV -> its start epoch, once received
        self._next_hello = time.monotonic()
        watch = self.nodes[0].watch
        while live and not watch.orphaned():
            wait = self._realtime_wait(live, epoch)
            ready, _, _ = select.select(list(live), [], [], wait)
            for node in live.values():
                node.link.flush()   # datagrams an impairment delays (--impair), when due
            for fd in ready:
                if self._realtime_read(live[fd], epoch):
                    self._retire(live.pop(fd))
            now = time.time()
            for fd, node in list(live.items()):
                if node.rt_begun and now >= node.realtime_deadline():
                    if self._realtime_read(node, epoch):   # all that came by the deadline
                        self._retire(live.pop(fd))
                    else:
                        node.realtime_step()
        for node in live.values():
            node.exit = "orphaned"

    HELLO_S = 0.1   # real time: a hello every 0.1 s until the start epoch (as one UAV's)

    def _realtime_wait(self, live: dict, epoch: dict[int, float]) -> float:
        """Nodes whose epoch has come begin (state 0); hellos from those still without
        one when due; then how long the host may wait (s): to the next end of a period,
        epoch, hello or delayed datagram."""
        now = time.time()
        for node in live.values():
            if not node.rt_begun and node.i in epoch and now >= epoch[node.i]:
                node.realtime_begin(epoch[node.i])
        times = [n.realtime_deadline() - now if n.rt_begun else epoch[n.i] - now
                 for n in live.values() if n.rt_begun or n.i in epoch]
        unsynced = [n for n in live.values() if not n.rt_begun and n.i not in epoch]
        if unsynced:
            if time.monotonic() >= self._next_hello:
                for node in unsynced:
                    node.realtime_hello()
                self._next_hello = time.monotonic() + self.HELLO_S
            times.append(self._next_hello - time.monotonic())
        held = [t for t in (n.link.next_due() for n in live.values()) if t is not None]
        if held:
            times.append(min(held) - time.monotonic())
        return max(0.0, min(times, default=self.HELLO_S))

    @staticmethod
    def _realtime_read(node, epoch: dict[int, float]) -> bool:
        """Every message queued for ``node``: before its epoch, the one that gives it;
        after, each one of its period (True: the end of the run for it)."""
        for rx in node.link.recv_all():
            if node.rt_begun:
                if node.realtime_rx(rx):
                    return True
            elif node.i not in epoch:
                t0 = node.realtime_epoch(rx)
                if t0 is not None:
                    epoch[node.i] = t0
        return False

    def _cpu_share(self, rep: dict) -> dict:
        cpu = time.process_time() - self.cpu0
        return {**rep, "loop_cpu_s": round(cpu / len(self.nodes), 4),
                "host": {"uavs": self.ids, "loop_cpu_s": round(cpu, 4)}}

    def _retire(self, node) -> None:
        """A node that ended (the end of the run to its address): report, socket closed."""
        from .common import write_report

        self.retired[node.i] = rep = node.report()
        write_report(node.report_path, self._cpu_share(rep))
        self.close_node(node)

    def close(self) -> None:
        """Every node's report (the retired ones' with the host's final CPU share), then
        the nodes still open are closed."""
        from .common import write_report

        for node in self.nodes:
            rep = self.retired.get(node.i)
            if rep is None:
                rep = node.report()
            write_report(node.report_path, self._cpu_share(rep))
        for node in self._live():
            self.close_node(node)


def _label(role: str, ids: list[int]) -> str:
    return f"cosim {role} {','.join(map(str, ids))}"


def run_plants(args) -> int:
    """``cosim plant``: one UAV's process, or a host of several (``--id I,J,...``)."""
    from .common import run_node
    from .plant_proc import PlantServer, run_plant

    nodes = per_uav(args)
    if len(nodes) == 1:
        return run_plant(nodes[0])

    def close_node(srv):
        srv.link.close()
        srv.plant.close()

    def serve(group: NodeGroup) -> None:
        clocks = {node.clock for node in group.nodes}
        if clocks == {"lockstep"}:
            group.serve()
        elif clocks == {"realtime"}:
            group.serve_realtime()
        else:
            raise ScenarioError(f"a plant host runs one clock, got {sorted(clocks)}")

    return run_node(_label("plant", [a.id for a in nodes]),
                    lambda: NodeGroup(PlantServer, nodes, lambda s: s.lockstep_begin(),
                                      lambda s, rx, now: s.lockstep_rx(rx, now),
                                      lambda s, now: s.lockstep_idle(now), close_node),
                    serve, lambda group: group.close())


def run_controllers(args) -> int:
    """``cosim controller``: one UAV's process, or a host of several (``--id I,J,...``)."""
    from .common import run_node
    from .controller_proc import ControllerNode, run_controller

    nodes = per_uav(args)
    if len(nodes) == 1:
        return run_controller(nodes[0])
    return run_node(_label("controller", [a.id for a in nodes]),
                    lambda: NodeGroup(ControllerNode, nodes, lambda c: c.begin(),
                                      lambda c, rx, now: c.on_rx(rx, now),
                                      lambda c, now: c.idle(now), lambda c: c.link.close()),
                    lambda group: group.serve(), lambda group: group.close())
