"""The run's recording as the run goes: to ``DIR/recording.rrd`` and, with ``--live``, to
a rerun viewer.

One rerun stream (:func:`cosim.output.recording.open_stream`: the run's id and name)
with a sink per destination: a file sink on ``DIR/recording.rrd`` and, for ``--live``, a
gRPC sink to a viewer. The samples are logged batch by batch
(:class:`cosim.output.recording.RunRecording`) at the first sample, then at least every
``flush_s`` of wall time (the journal's :data:`cosim.output.journal.FLUSH_S`, 5 s; with a
live viewer every :data:`LIVE_FLUSH_S`), each batch flushed to the sinks, so a run killed
by SIGKILL leaves a recording readable up to its last flush (an .rrd without its footer,
perhaps ending in a message cut short: the viewer opens it, ``rerun rrd merge
--continue-on-error recording.rrd -o whole.rrd`` makes one that any reader takes; ``cosim
recover DIR`` writes the whole recording). At the
end of the run :meth:`LiveRecording.finish` logs what needs the whole run and the
blueprint (a live viewer has had one from the first batch on, sent to it alone:
:func:`cosim.output.recording.provisional_blueprint`): the file is then the recording
:func:`cosim.output.recording.write_recording` writes from the run's files (``cosim record
DIR``), and the viewer has the same entities, blueprint and recording id. A run whose
layers change on the way (a detecting law) gets its file written again at the end; its
live view keeps the layers of the start.

``--live`` (:func:`parse_live`): ``spawn`` starts the native viewer (``rerun``, detached:
it stays open after the run) listening on ``data_port``; ``web`` starts ``rerun
--serve-web`` (detached, bound to ``bind``, default 127.0.0.1) and prints the page's
address; anything else is the gRPC address of a running viewer or server
(``rerun+http://HOST:PORT/proxy``).
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from cosim.errors import ScenarioError
from cosim.output.journal import BATCH_ROWS

__all__ = ["LIVE_FLUSH_S", "LiveRecording", "LiveTarget", "find_viewer", "parse_live",
           "resolve_live", "web_url"]

#: with a live viewer, the longest wall time between two batches, s
LIVE_FLUSH_S = 0.5
RECORDING = "recording.rrd"


@dataclass(frozen=True)
class LiveTarget:
    """Where ``--live`` streams: ``kind`` "spawn", "web" or "address" (``url``), with the
    web viewer's ``bind`` address and ports (``port`` the page, ``data_port`` gRPC)."""

    kind: str
    url: str | None = None
    bind: str = "127.0.0.1"
    port: int = 9090
    data_port: int = 9876


def parse_live(value: str | None, bind: str | None = None, port: int | None = None,
               data_port: int | None = None) -> LiveTarget | None:
    """``--live VALUE`` (None: no live viewer); a ScenarioError naming the option for a
    value that is none of spawn, web, a ``rerun://``/``rerun+http(s)://`` address."""
    if value is None:
        if bind is not None or port is not None or data_port is not None:
            raise ScenarioError("--live-bind / --live-port / --live-data-port: only with "
                                "--live web or --live spawn")
        return None
    for name, p in (("--live-port", port), ("--live-data-port", data_port)):
        if p is not None and not 1 <= p <= 65535:
            raise ScenarioError(f"{name} {p}: not a port (1-65535)")
    kw = {k: v for k, v in (("bind", bind), ("port", port), ("data_port", data_port))
          if v is not None}
    if value in ("spawn", "web"):
        return LiveTarget(value, **kw)
    if value.startswith(("rerun://", "rerun+http://", "rerun+https://")):
        if kw:
            raise ScenarioError("--live-bind / --live-port / --live-data-port: only with "
                                "--live web or --live spawn")
        return LiveTarget("address", url=value)
    raise ScenarioError(f"--live {value}: expected spawn, web or a viewer's address "
                        "(rerun+http://HOST:PORT/proxy)")


def find_viewer() -> str | None:
    """Path of the ``rerun`` executable: next to this Python first, then on PATH."""
    here = Path(sys.executable).parent / ("rerun.exe" if os.name == "nt" else "rerun")
    if here.is_file() and os.access(here, os.X_OK):
        return str(here)
    return shutil.which("rerun")


def web_url(host: str, port: int, data_port: int) -> str:
    """The address of rerun's web viewer page that loads the served recording."""
    from urllib.parse import quote

    return (f"http://{host}:{port}/?url="
            + quote(f"rerun+http://{host}:{data_port}/proxy", safe=""))


#: the longest wait for a viewer to listen (a start-up on a loaded machine), s
VIEWER_START_S = 60.0


def _host_port(url: str) -> tuple[str, int]:
    """(host, port) of a ``rerun+http://HOST:PORT/proxy`` address."""
    from urllib.parse import urlsplit

    u = urlsplit(url.replace("rerun+", "", 1).replace("rerun://", "http://", 1))
    return u.hostname or "127.0.0.1", u.port or 9876


def _listening(host: str, port: int) -> bool:
    import socket

    try:
        with socket.create_connection((host, port), timeout=2.0):
            return True
    except OSError:
        return False


def _wait_listening(url: str, proc=None) -> None:
    """Return once the viewer of ``url`` accepts connections; a ScenarioError (one line)
    when it does not (``proc``, the viewer started for the run, exited or never listens):
    a viewer that is not there would stall every flush of the recording."""
    host, port = _host_port(url)
    deadline = time.monotonic() + (VIEWER_START_S if proc is not None else 0.0)
    while True:
        if _listening(host, port):
            return
        if proc is not None and proc.poll() is not None:
            raise ScenarioError(f"--live: the viewer exited at once (code {proc.returncode}; "
                                "no display? try --live web)")
        if time.monotonic() >= deadline:
            raise ScenarioError(f"--live {url}: no viewer listens at {host}:{port}")
        time.sleep(0.2)   # the viewer's start-up: its port decides


def _start_viewer(target: LiveTarget) -> str:
    """Start the viewer of ``spawn`` / ``web`` (detached, in its own session); its gRPC
    address. ScenarioError when rerun's executable is missing or does not start."""
    viewer = find_viewer()
    if viewer is None:
        raise ScenarioError("--live: the rerun viewer is not installed (pip install "
                            "rerun-sdk==0.41.*)")
    if target.kind == "spawn":
        argv = [viewer, "--port", str(target.data_port), "--expect-data-soon"]
        host = "127.0.0.1"
    else:
        argv = [viewer, "--serve-web", "--bind", target.bind, "--web-viewer-port",
                str(target.port), "--port", str(target.data_port)]
        host = "127.0.0.1" if target.bind in ("127.0.0.1", "localhost", "::1", "0.0.0.0") \
            else target.bind
    try:
        proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                start_new_session=True)
    except OSError as exc:
        raise ScenarioError(f"--live {target.kind}: could not start {viewer}: {exc}") from None
    url = f"rerun+http://{host}:{target.data_port}/proxy"
    _wait_listening(url, proc)
    if target.kind == "web":
        print(f"cosim: live recording in rerun's web viewer at\n  "
              f"{web_url(host, target.port, target.data_port)}\n  (pid {proc.pid}, serving "
              f"on {target.bind} after the run too: kill {proc.pid} stops it)",
              file=sys.stderr, flush=True)
    return url


def resolve_live(target: LiveTarget | None) -> LiveTarget | None:
    """``target`` as the address of a viewer that listens: ``spawn`` and ``web`` start
    theirs, an address is checked. A ScenarioError (one line) when none listens; a run
    calls it before it creates anything."""
    if target is None or target.kind == "address" and target.url is not None and \
            getattr(target, "_checked", False):
        return target
    if target.kind == "address":
        _wait_listening(target.url)
        url = target.url
    else:
        url = _start_viewer(target)
    out = LiveTarget("address", url=url)
    object.__setattr__(out, "_checked", True)
    return out


class LiveRecording:
    """The run's recording, logged as the run goes (the module docstring).

    ``run_dir``: the run directory (``file``: write ``recording.rrd`` there); ``start``:
    the journal's start record; ``dim``: 2 or 3; ``output_dt_s``: the output period, s;
    ``target``: the live viewer (:func:`parse_live`) or None; ``flush_s``: the longest wall
    time between two batches, s (with a viewer at most :data:`LIVE_FLUSH_S`).
    """

    def __init__(self, run_dir: Path, start: dict, dim: int, output_dt_s: float, *,
                 file: bool = True, target: LiveTarget | None = None,
                 flush_s: float = 5.0, duration_s: float | None = None) -> None:
        import rerun as rr

        from cosim.output.recording import RunRecording, name_stream, open_stream, start_summary

        self.path = Path(run_dir) / RECORDING if file else None
        self.flush_s = float(flush_s) if target is None else min(float(flush_s), LIVE_FLUSH_S)
        self.rec = open_stream(start)
        sinks = [] if self.path is None else [rr.FileSink(str(self.path))]
        self.bp_rec = None   # the viewer's blueprint until the run's: to the viewer only
        if target is not None:
            url = resolve_live(target).url
            sinks.append(rr.GrpcSink(url))
            self.bp_rec = open_stream(start)
            self.bp_rec.set_sinks(rr.GrpcSink(url))
        self.duration_s = duration_s
        self.live = target is not None
        self.rec.set_sinks(*sinks)
        name_stream(self.rec, start)
        self.log = RunRecording(self.rec, start_summary(start), dim, output_dt_s)
        self._last = -float("inf")
        self._warned = False

    def added(self, tel) -> None:
        """A sample was added to ``tel`` (:class:`cosim.output.telemetry.TelemetryBuffer`):
        log the new ones if the last batch is ``flush_s`` old, or if as many telemetry
        rows wait as make a batch of the journal (:data:`cosim.output.journal.BATCH_ROWS`:
        the buffer keeps what the recording has not logged)."""
        if (time.monotonic() - self._last >= self.flush_s
                or (len(tel) - self.log.done) * tel.n >= BATCH_ROWS):
            self.flush(tel)

    def keep_from(self) -> int:
        """The first sample the next batch reads (the trails' history): the buffer may
        drop those before it."""
        return self.log.history()

    def flush(self, tel) -> None:
        """Log the samples of ``tel`` not logged yet, as one batch, and flush the sinks."""
        self._last = time.monotonic()
        n, lo = len(tel), self.log.history()
        if n <= self.log.done:
            return
        first = self.log.done == 0
        data = tel.arrays(lo, n)
        self.log.add(data, lo)
        if first and self.bp_rec is not None:
            from cosim.output.recording import provisional_blueprint, running_text

            self.bp_rec.send_blueprint(provisional_blueprint(self.log, data, self.duration_s
                                                             or float(data["t_s"][-1]) or 1.0),
                                       make_active=True, make_default=False)
            self.bp_rec.log("/info", running_text(self.log), static=True)
        self._flush_sinks()

    def _flush_sinks(self, last: bool = False) -> None:
        """Flush the sinks (a viewer that has gone stalls a flush: after the first failure
        the run goes on without them until its end)."""
        if self._warned and not last:
            return
        try:
            self.rec.flush()
        except RuntimeError as exc:   # a viewer gone or unreachable: the file goes on
            if not self._warned:
                print(f"cosim: live viewer: {exc}; the recording is flushed at the end "
                      "only", file=sys.stderr)
                self._warned = True

    def finish(self, data: dict, summary: dict) -> Path | None:
        """The run ended: log what needs the whole run (``data``: every sample, as
        :meth:`cosim.output.telemetry.TelemetryBuffer.arrays` gives them; ``summary``: the
        run's summary) and close; the recording's path (None without a file)."""
        from cosim.output.recording import write_run_recording

        first = self.log.history()
        self.log.add({k: v[first:] for k, v in data.items()}, first)
        whole = self.log.finish(data, summary)
        self.close()
        if self.path is not None and not whole:
            write_run_recording(self.path.parent, data, summary)
        return self.path

    def close(self, remove: bool = False) -> None:
        """Flush and close the sinks; ``remove``: delete the file (a run that ends without
        its recording: ``cosim record DIR`` writes it from the run's files)."""
        self._flush_sinks(last=True)
        self.rec.disconnect()
        if self.bp_rec is not None:
            self.bp_rec.disconnect()
            self.bp_rec = None
        if remove and self.path is not None:
            self.path.unlink(missing_ok=True)
