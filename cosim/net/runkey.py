"""The signing keys of a UDP run.

The swarm secret: ``--key-file``, else COSIM_MAVLINK_KEY, else a fresh one. Only this
process (the orchestrator and its router) holds it; UAV i's key is derived from it
(:func:`cosim.transport.keys.derive_uav_key`) and written, 64 hex digits, to
``uav<i>.key`` in a private temporary directory (0700, files 0600) that plant i and
controller i read (``--key-file``) and that is deleted at the end. ``--key-file DIR``
(a directory) gives the UAVs' keys themselves instead: ``DIR/uav0.key`` ..
``DIR/uav<N-1>.key``, used as they are (keys provisioned per board).
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

from cosim.errors import ScenarioError
from cosim.transport.keys import (
    DEFAULT_KEY_ENV,
    derive_uav_keys,
    generate_key_hex,
    key_from_env,
    key_from_file,
)

__all__ = ["RunKey", "uav_key_name"]


def uav_key_name(i: int) -> str:
    """The file name of UAV ``i``'s key in a key directory."""
    return f"uav{i}.key"


class RunKey:
    """``uav_keys`` (N keys, or None without signing), ``source`` (for the summary),
    ``paths`` (N key files, one per UAV, for the children's ``--key-file``; None without
    signing). Call :meth:`close` to delete the temporary key files."""

    def __init__(self, signing: bool, key_file: str | None, n: int):
        self._tmp = None
        self.uav_keys: list[bytes] | None = None
        self.source, self.paths = "off", None
        if not signing:
            return
        if key_file and Path(key_file).is_dir():
            self._from_dir(Path(key_file), n)
            return
        if key_file:
            secret, self.source = key_from_file(key_file), "file (swarm secret)"
        else:
            secret = key_from_env(DEFAULT_KEY_ENV)
            self.source = f"environment ({DEFAULT_KEY_ENV}, swarm secret)"
            if secret is None:
                secret = bytes.fromhex(generate_key_hex())
                self.source = "generated for this run"
        self.uav_keys = derive_uav_keys(secret, n)
        self._tmp = tempfile.TemporaryDirectory(prefix="cosim-keys-")
        self.paths = []
        for i, key in enumerate(self.uav_keys):
            path = Path(self._tmp.name) / uav_key_name(i)
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
            with os.fdopen(fd, "w") as f:
                f.write(key.hex() + "\n")
            self.paths.append(str(path))

    def _from_dir(self, d: Path, n: int) -> None:
        paths = [d / uav_key_name(i) for i in range(n)]
        missing = [p.name for p in paths if not p.is_file()]
        if missing:
            raise ScenarioError(f"--key-file {d}: a key directory holds uav0.key .. "
                                f"uav{n - 1}.key (64 hex digits each); missing "
                                f"{', '.join(missing[:3])}{' ...' if len(missing) > 3 else ''}")
        self.uav_keys = [key_from_file(p) for p in paths]
        if len(set(self.uav_keys)) != n:
            raise ScenarioError(f"--key-file {d}: two UAVs have the same key; each UAV needs "
                                f"its own")
        self.source, self.paths = "directory (per-UAV keys)", [str(p) for p in paths]

    def close(self) -> None:
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None
