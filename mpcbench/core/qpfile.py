"""QPs read from files in the qpsolvers ``Problem`` ``.npz`` format, without ever running code.

The format (``qpsolvers.Problem.save``) is a NumPy ``.npz`` archive with the members ``P, q,
G, h, A, b, lb, ub`` of ``min 1/2 x'Px + q'x  s.t.  Gx <= h, Ax = b, lb <= x <= ub``; a member
that is absent in the problem is saved as a 0-d *object* array holding ``None``, which NumPy
stores as a pickle. Unpickling an untrusted file can run any code, so :func:`load_qp_file`
never unpickles anything but ``None``:

1. every member must be one of the eight names, its ``.npy`` header is read with NumPy's
   format functions, and a numeric member is read with ``allow_pickle=False``;
2. an object member's pickle is first read *without executing it* (``pickletools``): every
   global it names must be one of the three NumPy names an object array's pickle uses
   (``_reconstruct``, ``ndarray``, ``dtype``); then it is unpickled by an unpickler that
   refuses every other global, and the array must hold only ``None``.

Anything else (another member, another global, an object other than ``None``, a damaged
archive) is a :class:`~mpcbench.errors.ProblemError` naming the file and the member, and
nothing of the file is used. The QP becomes mpcbench's two-sided form: rows ``G`` with
``(-inf, h]``, rows ``A`` with ``[b, b]``, and one identity row per variable with a finite
``lb`` or ``ub``.

Hand-written because NumPy offers only all-or-nothing pickle loading and qpsolvers'
``Problem.load`` maps *every* object member to ``None`` without looking at it, so a file
with a pickled payload would pass there unnoticed.
"""

from __future__ import annotations

import io
import math
import pickle
import pickletools
import zipfile
import zlib
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from mpcbench.core.qp import QP
from mpcbench.errors import ProblemError

__all__ = ["FIELDS", "MAX_VARIABLES", "load_qp_file"]

#: the most variables a problem file may have (``bench-qp --max-variables``): its dense P is
#: 8 n^2 bytes, 200 MB at 5000
MAX_VARIABLES = 5000
#: from this many variables the bound rows (and the constraint matrix with them) are sparse
SPARSE_BOUND_ROWS = 1000

#: the members of a qpsolvers Problem file
FIELDS = ("P", "q", "G", "h", "A", "b", "lb", "ub")
#: the globals the pickle of a NumPy object array names
_NUMPY_GLOBALS = {("numpy.core.multiarray", "_reconstruct"),
                  ("numpy._core.multiarray", "_reconstruct"),
                  ("numpy", "ndarray"), ("numpy", "dtype")}
_STRINGS = {"SHORT_BINUNICODE", "BINUNICODE", "UNICODE", "BINUNICODE8", "SHORT_BINSTRING",
            "BINSTRING", "STRING"}


class _NumpyOnly(pickle.Unpickler):
    """An unpickler that resolves only the NumPy names of an object array's pickle."""

    def find_class(self, module: str, name: str):
        if (module, name) not in _NUMPY_GLOBALS:
            raise pickle.UnpicklingError(f"global {module}.{name} refused")
        return super().find_class(module, name)


def _globals_of(payload: bytes) -> list[tuple[str, str]]:
    """The globals a pickle names, read from its opcodes without executing it. ``STACK_GLOBAL``
    takes its module and name from the two values pushed last, which may come from the memo
    (a repeated ``numpy``), so strings and memo reads are followed; an operand that is not a
    string names the unknown global ``?.?`` (refused)."""
    found: list[tuple[str, str]] = []
    pushed: list[object] = []
    memo: dict[int, object] = {}
    for op, arg, _ in pickletools.genops(payload):
        if op.name in _STRINGS:
            pushed.append(str(arg))
        elif op.name == "MEMOIZE":
            memo[len(memo)] = pushed[-1] if pushed else None
        elif op.name in ("PUT", "BINPUT", "LONG_BINPUT"):
            memo[int(str(arg))] = pushed[-1] if pushed else None
        elif op.name in ("GET", "BINGET", "LONG_BINGET"):
            pushed.append(memo.get(int(str(arg))))
        elif op.name in ("GLOBAL", "INST"):
            module, _, name = str(arg).partition(" ")
            found.append((module, name))
            pushed.append(None)
        elif op.name == "STACK_GLOBAL":
            m, n = (pushed[-2], pushed[-1]) if len(pushed) >= 2 else (None, None)
            found.append((m, n) if isinstance(m, str) and isinstance(n, str) else ("?", "?"))
            pushed.append(None)
        elif op.stack_after:  # anything else that pushes: not a string operand
            pushed.append(None)
    return found


def _header(path: Path, key: str, raw: bytes) -> tuple[tuple[int, ...], np.dtype, int]:
    """A member's shape, dtype and the offset of its data, from its ``.npy`` header."""
    f = io.BytesIO(raw)
    try:
        version = np.lib.format.read_magic(f)
        header = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                  else np.lib.format.read_array_header_2_0)
        shape, _fortran, dtype = header(f)
    except ValueError as exc:
        raise ProblemError(f"{path}: member '{key}': not a NumPy array ({exc})") from None
    return tuple(shape), dtype, f.tell()


def _member(path: Path, key: str, raw: bytes) -> np.ndarray | None:
    shape, dtype, offset = _header(path, key, raw)
    f = io.BytesIO(raw)
    f.seek(offset)
    if not dtype.hasobject:
        if dtype.kind == "c":
            raise ProblemError(f"{path}: member '{key}': complex entries ({dtype}); a QP's data "
                               f"are real, refused (never cast)")
        if dtype.kind not in "biuf":
            raise ProblemError(f"{path}: member '{key}': dtype {dtype}; expected real numbers")
        claimed = math.prod(shape) * dtype.itemsize
        if claimed != len(raw) - offset:  # before allocating what the header claims
            raise ProblemError(f"{path}: member '{key}': its header claims shape {shape} "
                               f"({claimed} bytes), the member holds {len(raw) - offset} bytes")
        return np.lib.format.read_array(io.BytesIO(raw), allow_pickle=False)
    payload = f.read()
    try:
        names = _globals_of(payload)
    except Exception as exc:  # noqa: BLE001 - a damaged pickle is refused, whatever breaks
        raise ProblemError(f"{path}: member '{key}': unreadable pickle ({exc})") from None
    bad = [f"{m}.{n}" for m, n in names if (m, n) not in _NUMPY_GLOBALS]
    if bad:
        raise ProblemError(f"{path}: member '{key}': a pickled object naming {bad[0]}, not None; "
                           f"refused (an absent member must be an object array holding None)")
    try:
        value = _NumpyOnly(io.BytesIO(payload)).load()
    except Exception as exc:  # noqa: BLE001
        raise ProblemError(f"{path}: member '{key}': pickle refused ({exc})") from None
    if not isinstance(value, np.ndarray) or any(v is not None for v in value.flat):
        raise ProblemError(f"{path}: member '{key}': an object array holding something other "
                           f"than None; refused")
    return None


def _read(path: Path, max_variables: int) -> dict[str, np.ndarray | None]:
    # a member larger than a dense max_variables x (4 max_variables) matrix is refused before
    # it is decompressed (a header or an archive may claim anything)
    most = 8 * 4 * max_variables * max_variables + 4096
    try:
        with zipfile.ZipFile(path) as z:
            members = {}
            for info in z.infolist():
                key = info.filename.removesuffix(".npy")
                if key not in FIELDS:
                    raise ProblemError(f"{path}: member '{info.filename}': expected only "
                                       f"{', '.join(FIELDS)} (a qpsolvers Problem file)")
                if info.file_size > most:
                    raise ProblemError(f"{path}: member '{info.filename}': {info.file_size} "
                                       f"bytes, more than a problem of --max-variables "
                                       f"{max_variables} holds")
                members[key] = z.read(info)
    except (zipfile.BadZipFile, OSError, EOFError, zlib.error) as exc:
        raise ProblemError(f"{path}: not a readable .npz archive ({type(exc).__name__}: "
                           f"{exc})") from None
    if "P" not in members or "q" not in members:
        raise ProblemError(f"{path}: expected the members P and q (a qpsolvers Problem file)")
    n = math.prod(_header(path, "q", members["q"])[0])
    if n > max_variables:  # refused before any member is read
        raise ProblemError(f"{path}: {n} variables, more than --max-variables {max_variables}")
    return {k: _member(path, k, members[k]) if k in members else None for k in FIELDS}


def load_qp_file(path: str | Path, max_variables: int | None = None) -> QP:
    """The QP of a qpsolvers ``Problem`` ``.npz`` file (see the module doc for what is refused),
    of at most ``max_variables`` variables (:data:`MAX_VARIABLES` if None)."""
    path = Path(path)
    d = _read(path, MAX_VARIABLES if max_variables is None else max_variables)
    try:
        q = np.asarray(d["q"], dtype=np.float64).reshape(-1)
        n = q.size
        rows, lo, hi = [], [], []
        if d["G"] is not None:
            G = np.atleast_2d(np.asarray(d["G"], dtype=np.float64))
            h = np.asarray(d["h"], dtype=np.float64).reshape(-1)
            rows.append(G)
            lo.append(np.full(h.size, -np.inf))
            hi.append(h)
        if d["A"] is not None:
            A = np.atleast_2d(np.asarray(d["A"], dtype=np.float64))
            b = np.asarray(d["b"], dtype=np.float64).reshape(-1)
            rows.append(A)
            lo.append(b)
            hi.append(b)
        lb = np.full(n, -np.inf) if d["lb"] is None else np.asarray(d["lb"], float).reshape(-1)
        ub = np.full(n, np.inf) if d["ub"] is None else np.asarray(d["ub"], float).reshape(-1)
        if lb.shape != (n,) or ub.shape != (n,):
            raise ProblemError(f"lb and ub must have shape ({n},), got {lb.shape} and {ub.shape}")
        boxed = np.flatnonzero(np.isfinite(lb) | np.isfinite(ub))
        big = n > SPARSE_BOUND_ROWS
        if boxed.size:  # one identity row per bounded variable: sparse for a large problem
            rows.append(sp.csr_matrix((np.ones(boxed.size), (np.arange(boxed.size), boxed)),
                                      shape=(boxed.size, n)) if big else np.eye(n)[boxed])
            lo.append(lb[boxed])
            hi.append(ub[boxed])
        if not rows:
            A_all = None
        elif big:
            A_all = sp.vstack([sp.csr_matrix(r) for r in rows], format="csc")
        else:
            A_all = np.vstack(rows)
        return QP(np.asarray(d["P"], dtype=np.float64), q, A_all,
                  np.concatenate(lo) if rows else None, np.concatenate(hi) if rows else None)
    except (ProblemError, ValueError, TypeError) as exc:
        raise ProblemError(f"{path}: {exc}") from None
