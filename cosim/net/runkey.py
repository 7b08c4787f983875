"""The signing key of a UDP run: ``--key-file``, else COSIM_MAVLINK_KEY, else a fresh one."""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

from cosim.transport.keys import DEFAULT_KEY_ENV, generate_key_hex, key_from_env, key_from_file

__all__ = ["RunKey"]


class RunKey:
    """``key`` (bytes or None), ``source`` (for the summary), ``path`` (for the children's
    ``--key-file``; a generated key lives in a private temporary file until :meth:`close`)."""

    def __init__(self, signing: bool, key_file: str | None):
        self._tmp = None
        self.key, self.source, self.path = None, "off", None
        if not signing:
            return
        if key_file:
            self.key, self.source, self.path = key_from_file(key_file), "file", key_file
            return
        key = key_from_env(DEFAULT_KEY_ENV)
        if key is not None:
            self.key, self.source = key, f"environment ({DEFAULT_KEY_ENV})"
            return
        self._tmp = tempfile.TemporaryDirectory(prefix="cosim-key-")
        path = Path(self._tmp.name) / "mavlink.key"
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "w") as f:
            f.write(generate_key_hex() + "\n")
        self.key, self.source, self.path = key_from_file(path), "generated for this run", str(path)

    def close(self) -> None:
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None
