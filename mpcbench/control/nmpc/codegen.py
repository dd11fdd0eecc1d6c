"""CasADi Functions compiled to C once and cached on disk: the NMPC's fast path.

:func:`compiled` takes a CasADi ``Function`` (the real-time iteration's linearisation), has
CasADi's ``CodeGenerator`` write its C code, compiles that with the system C compiler into a
shared library under the cache directory and loads it with ``casadi.external``. The library's
name carries the SHA-256 of the source, the compiler and its flags, so a later process (another
worker, another run) loads it without compiling, and a changed formulation compiles anew.
Without a compiler, or when compiling fails, the Function itself is returned: CasADi's SX
virtual machine, the same numbers more slowly. :func:`status` says which is in use (the study
runner writes it into ``provenance.json``).

Compiler: ``$CC`` if set, else ``cc``, else ``gcc`` on ``PATH``; ``MPCBENCH_NMPC_CODEGEN=0``
turns compiling off (the test suite does, apart from its own codegen test, so that it never
waits for a compiler). Flags: ``-O1 -ffp-contract=off`` (no fused multiply-adds, so the compiled
code computes what the virtual machine computes, operation for operation); ``-O1`` rather than
``-O2`` because the generated source of a Jacobian is large (140 000 lines at N = 20) and
``-O2`` takes several times longer for little more speed. Cache: ``$MPCBENCH_CACHE_DIR``, else
``$XDG_CACHE_HOME/mpcbench``, else ``~/.cache/mpcbench``; the library is written under a
temporary name and renamed, so workers compiling the same Function at once all succeed.

Hand-written because CasADi's own ``jit`` option compiles again in every process (it keeps no
cache across processes) and needs its compiler plugins configured; what is written here is only
the cache and the compiler call.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Any

__all__ = ["FLAGS", "cache_dir", "compiled", "compiler", "status"]

#: flags of the C compiler (see the module doc)
FLAGS = ("-O1", "-ffp-contract=off", "-shared", "-fPIC")
#: seconds a compilation may take before the SX virtual machine is used instead
COMPILE_TIMEOUT = 1800.0


def enabled() -> bool:
    """Whether compiling is allowed (``MPCBENCH_NMPC_CODEGEN`` is not ``0``)."""
    return os.environ.get("MPCBENCH_NMPC_CODEGEN", "1").strip() not in ("0", "false", "no")


def compiler() -> str | None:
    """The C compiler's path, or None."""
    cc = os.environ.get("CC")
    for name in ((cc,) if cc else ()) + ("cc", "gcc"):
        path = shutil.which(name)
        if path:
            return path
    return None


def cache_dir() -> Path:
    """Where compiled libraries are kept (see the module doc)."""
    if os.environ.get("MPCBENCH_CACHE_DIR"):
        return Path(os.environ["MPCBENCH_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "mpcbench"


def status() -> dict[str, Any]:
    """What the NMPC's real-time iteration evaluates its linearisation with, for provenance."""
    cc = compiler()
    on = enabled()
    return {"engine": "generated C" if cc and on else "CasADi SX virtual machine",
            "compiler": cc, "flags": " ".join(FLAGS), "enabled": on,
            "cache_dir": str(cache_dir() / "casadi")}


def compiled(fn, *, force: bool = False):
    """``(function, engine)``: ``fn`` compiled to C and loaded (engine ``"c"``), or ``fn`` itself
    (engine ``"sx-vm: <why>"``) without a compiler, with compiling turned off, or when compiling
    fails. ``force`` compiles even when ``MPCBENCH_NMPC_CODEGEN=0``."""
    import casadi as ca

    if not (force or enabled()):
        return fn, "sx-vm: MPCBENCH_NMPC_CODEGEN=0"
    cc = compiler()
    if cc is None:
        return fn, "sx-vm: no C compiler on PATH"
    name = fn.name()
    gen = ca.CodeGenerator(f"{name}.c", {"with_header": False})
    gen.add(fn)
    source = gen.dump()
    version = str(getattr(ca, "__version__", ""))
    key = hashlib.sha256("\0".join([source, version, cc, *FLAGS]).encode()).hexdigest()
    folder = cache_dir() / "casadi"
    lib = folder / f"{name}-{key[:16]}.so"
    if not lib.exists():
        try:
            folder.mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryDirectory(dir=folder) as tmp:
                src = Path(tmp) / f"{name}.c"
                src.write_text(source)
                out = Path(tmp) / lib.name
                subprocess.run([cc, *FLAGS, "-o", str(out), str(src), "-lm"], check=True,
                               capture_output=True, timeout=COMPILE_TIMEOUT)
                os.replace(out, lib)
        except (OSError, subprocess.SubprocessError) as exc:
            why = getattr(exc, "stderr", b"") or b""
            first = why.decode(errors="replace").strip().splitlines()[:1]
            detail = f": {first[0]}" if first else ""
            return fn, f"sx-vm: compiling failed ({type(exc).__name__}{detail})"
    return ca.external(name, str(lib)), "c"
