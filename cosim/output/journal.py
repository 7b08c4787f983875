"""The run's journal: what a run has recorded so far, on disk as it goes.

While a run is in its loop, its run directory holds ``run.partial.json`` (the summary's
keys known at the start: the scenario as it runs, the options, the layers, the initial
state, the provenance) and two Arrow IPC streams, ``telemetry.partial.arrows`` and
``swarm.partial.arrows``, with the columns of telemetry.parquet and swarm.parquet. The
samples are appended as record batches at least every ``flush_s`` of wall time (the
first sample at once, then the first sample recorded that long after the last flush;
:data:`FLUSH_S`; sooner once :data:`BATCH_ROWS` rows wait), each written whole and handed
to the operating system, so a run killed by SIGKILL, the OOM killer or a pre-emption
leaves every sample up to its last flush. A batch cut short at the end of a stream is
left out when it is read (:func:`read_journal`); a stream never stops being readable.

A run that ends (whatever its outcome, also interrupted or failed) makes its Parquet
files from these streams (the run's buffer holds the last samples only:
:meth:`cosim.output.telemetry.TelemetryBuffer.write`), writes summary.json and removes
the journal; ``cosim recover DIR`` turns the journal of one that did not into those
files (:mod:`cosim.run.recover`).
"""
from __future__ import annotations

import json
import math
import time
from pathlib import Path

__all__ = ["BATCH_ROWS", "FLUSH_S", "START", "STREAMS", "Journal", "journal_files", "read_journal"]

#: the longest wall time between two flushes of the journal, s
FLUSH_S = 5.0
#: the start record: the summary's keys known before the loop
START = "run.partial.json"
STREAMS = ("telemetry.partial.arrows", "swarm.partial.arrows")
#: a batch is written once this many telemetry rows (samples x agents) wait, whatever
#: the wall time since the last one
BATCH_ROWS = 1 << 17


class Journal:
    """Appends a TelemetryBuffer's new samples to the streams (see the module docstring)."""

    def __init__(self, run_dir: Path, start: dict, flush_s: float = FLUSH_S):
        import pyarrow as pa   # imported here, before the loop whose wall time counts,
        pa.RecordBatch.from_pydict({"t_s": [0.0]})   # and its first batch (imports pandas)

        from cosim.output.summary import write_json_atomic

        self.dir = Path(run_dir)
        self.flush_s = float(flush_s)
        self.written = [0, 0]    # samples written to each stream
        self.done = 0            # samples written to both
        self.batches = 0         # record batches written (to each stream)
        self._open: list = [None, None]     # (file, writer) of each stream
        self._last = -math.inf   # the first sample is written at once
        write_json_atomic(self.dir / START, start)

    def added(self, tel) -> None:
        """A sample was added to ``tel``: flush if the last flush is ``flush_s`` old, or
        if :data:`BATCH_ROWS` telemetry rows wait (so the buffer, which drops what the
        journal has written, holds a bounded number of samples however fast the run)."""
        if (len(tel) - self.done >= max(1, BATCH_ROWS // tel.n)
                or time.monotonic() - self._last >= self.flush_s):
            self.flush(tel)

    def flush(self, tel) -> None:
        """Write the samples of ``tel`` not written yet, one batch per stream (a sample's
        columns are those of the first: TelemetryBuffer keeps no other). Each stream
        counts its own: an interruption between the two writes repeats no sample."""
        import pyarrow as pa

        n = len(tel)
        self._last = time.monotonic()
        self.done = min(self.written)   # also after an interruption between the two below
        if n <= self.done:
            return
        both = tel.columns(self.done, n) if self.written[0] == self.written[1] else None
        # each stream from its own count (written[k]), so none repeats a sample
        for k in range(2):
            if self.written[k] >= n:
                continue
            cols = both[k] if both is not None else tel.columns(self.written[k], n)[k]
            batch = pa.RecordBatch.from_pydict(cols)
            if self._open[k] is None:
                f = open(self.dir / STREAMS[k], "wb")
                self._open[k] = (f, pa.ipc.new_stream(f, batch.schema))
            f, w = self._open[k]
            w.write_batch(batch)
            f.flush()
            self.written[k] = n
            self.done = min(self.written)
        self.batches += 1

    def read(self, n_samples: int, n_agents: int) -> tuple:
        """(the telemetry stream's record batches, an iterator: its first ``n_samples``
        samples, read a batch at a time; the swarm stream's first ``n_samples`` rows as a
        table) of a journal that is closed (:meth:`close` with ``remove=False``)."""
        import pyarrow as pa

        sw = _read_stream(self.dir / STREAMS[1])
        return (_batches(self.dir / STREAMS[0], n_samples * n_agents),
                pa.Table.from_batches(sw).slice(0, n_samples))

    def close(self, remove: bool = True) -> None:
        """Close the streams; ``remove``: the run's own files are written, delete them."""
        for k, opened in enumerate(self._open):
            if opened is not None:
                opened[1].close()
                opened[0].close()
                self._open[k] = None
        if remove:
            for p in journal_files(self.dir):
                p.unlink(missing_ok=True)


def journal_files(run_dir: Path) -> list[Path]:
    """The journal's files in ``run_dir``."""
    d = Path(run_dir)
    return [p for p in (d / START, *(d / s for s in STREAMS)) if p.exists()]


def _batches(path: Path, rows: int):
    """The record batches of one stream, one at a time, up to ``rows`` rows in all."""
    import pyarrow as pa

    with pa.OSFile(str(path)) as f, pa.ipc.open_stream(f) as reader:
        for batch in reader:
            if rows <= 0:
                return
            if batch.num_rows > rows:
                batch = batch.slice(0, rows)
            rows -= batch.num_rows
            yield batch


def _read_stream(path: Path) -> list:
    """The record batches of one stream written whole (a batch cut short, by a
    kill in the middle of its write, ends it)."""
    import pyarrow as pa

    batches = []
    try:
        with pa.OSFile(str(path)) as f, pa.ipc.open_stream(f) as reader:
            while True:
                try:
                    batches.append(reader.read_next_batch())
                except StopIteration:
                    break
    except (pa.ArrowInvalid, OSError, EOFError):
        pass
    return batches


def read_journal(run_dir: Path) -> tuple[dict, object, object]:
    """(start record, telemetry table, swarm table) of a run's journal: every sample
    written whole, in both streams (the shorter decides; None: no sample). Raises
    OSError without a start record, ValueError for one that is not JSON."""
    import pyarrow as pa

    d = Path(run_dir)
    start = json.loads((d / START).read_text())
    out = []
    for name in STREAMS:
        batches = _read_stream(d / name) if (d / name).is_file() else []
        out.append(pa.Table.from_batches(batches) if batches else None)
    tel, sw = out
    n = int(start["n_agents"])
    samples = min(0 if tel is None else tel.num_rows // n, 0 if sw is None else sw.num_rows)
    if samples == 0:
        return start, None, None
    return start, tel.slice(0, samples * n), sw.slice(0, samples)
