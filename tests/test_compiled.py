"""The project's bytecode is written once before a fan-out
(cosim.loop.compiled.compile_bytecode)."""
from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

from cosim.loop.compiled import compile_bytecode

ROOT = Path(__file__).resolve().parents[1]
DIALECT = ROOT / "cosim" / "transport" / "dialect" / "cosim.py"


def _pyc(src: Path) -> Path:
    return Path(importlib.util.cache_from_source(str(src)))


def test_every_module_of_the_project_gets_current_bytecode():
    pyc = _pyc(DIALECT)
    if pyc.exists():
        pyc.unlink()
    assert compile_bytecode()
    for pkg in ("cosim", "controllers"):
        for src in (ROOT / pkg).rglob("*.py"):
            if "__pycache__" in src.parts:
                continue
            cache = _pyc(src)
            assert cache.exists(), f"no bytecode for {src.relative_to(ROOT)}"
            # the header of a timestamp-based .pyc holds the source's mtime (bytes 8-12)
            mtime = int.from_bytes(cache.read_bytes()[8:12], "little")
            assert mtime == int(src.stat().st_mtime) & 0xFFFFFFFF, src


def test_a_process_that_may_not_write_bytecode_loads_it():
    """With PYTHONDONTWRITEBYTECODE=1 a child reads the .pyc written before: the dialect
    module is loaded from its bytecode, not compiled again (``python -v`` says which)."""
    assert compile_bytecode()
    env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1")
    err = subprocess.run([sys.executable, "-v", "-c", "import cosim.transport.dialect.cosim"],
                         cwd=ROOT, env=env, capture_output=True, text=True, check=True).stderr
    assert f"code object from '{_pyc(DIALECT)}'" in err
