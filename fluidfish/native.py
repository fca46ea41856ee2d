"""C functions called from compiled code by their address: MuJoCo's step functions and numpy's
own inner loops, for numba kernels that run a whole control step (or episode) without Python.

Why by address: a numba kernel that releases the GIL cannot call back into Python, so
`mujoco.mj_step2(model, data)` and `np.tanh(x)` are out of reach inside it. The same C
functions are reached through their addresses, passed to the kernel as plain integers (so the
kernels stay cacheable: an address is an argument, never a constant baked into cached code):

- MuJoCo: `mujoco_functions()` gives the addresses of `mj_step1`, `mj_step2`,
  `mj_fwdAcceleration`, `mj_solveM` and `mj_step` (the benchmark's raw engine) in the library
  the `mujoco` package loaded; a model's and a data's own addresses are `model._address`,
  `data._address`.
- numpy: `ufunc_loop(np.tanh, "d")` gives the address of the inner loop numpy itself runs for
  float64 (the SIMD loop it dispatched at import on this CPU). It is not the C library's tanh:
  the two differ in the last bit for about a quarter of inputs (measured), and the network must
  give numpy's outputs bit for bit, so the kernel calls numpy's loop. Read from the ufunc
  object's `functions` table (`PyUFuncObject`, numpy's public C struct, unchanged since
  numpy 1.x), checked against the ufunc's name and type table at lookup.

`call2(f, a, b)`, `call4(f, a, b, c, d)` (void f(void*, ...)) and `call_solve(f, m, d, x, y, n)`
(void f(void*, void*, double*, double*, int)) are the numba intrinsics that make the call.
"""

from __future__ import annotations

import ctypes
import functools
from pathlib import Path

import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

__all__ = [
    "call2",
    "call4",
    "call_solve",
    "mujoco_functions",
    "ufunc_loop",
    "fresh_cache",
    "MUJOCO_FUNCTIONS",
]

_I8P = ir.IntType(8).as_pointer()

#: The MuJoCo functions `mujoco_functions()` returns, in order.
MUJOCO_FUNCTIONS = ("mj_step1", "mj_step2", "mj_fwdAcceleration", "mj_solveM", "mj_step")


def _caller(arity: int, ret_int: bool = False):
    def typer(typingctx, f, *args):
        if len(args) != arity:
            return None
        sig = types.void(types.intp, *([types.intp] * arity))

        def codegen(context, builder, signature, llargs):
            fnty = ir.FunctionType(ir.VoidType(), [_I8P] * arity)
            fp = builder.inttoptr(llargs[0], fnty.as_pointer())
            builder.call(fp, [builder.inttoptr(a, _I8P) for a in llargs[1:]])
            return context.get_dummy_value()

        return sig, codegen

    return typer


@intrinsic
def call2(typingctx, f, a, b):
    """void f(void* a, void* b), all given as integers (addresses)."""
    return _caller(2)(typingctx, f, a, b)


@intrinsic
def call4(typingctx, f, a, b, c, d):
    """void f(void* a, void* b, void* c, void* d), all given as integers (addresses)."""
    return _caller(4)(typingctx, f, a, b, c, d)


@intrinsic
def call_solve(typingctx, f, m, d, x, y, n):
    """void f(const mjModel* m, mjData* d, mjtNum* x, const mjtNum* y, int n): mj_solveM."""
    sig = types.void(types.intp, types.intp, types.intp, types.intp, types.intp, types.intp)

    def codegen(context, builder, signature, llargs):
        i32 = ir.IntType(32)
        fnty = ir.FunctionType(ir.VoidType(), [_I8P] * 4 + [i32])
        fp = builder.inttoptr(llargs[0], fnty.as_pointer())
        ptrs = [builder.inttoptr(a, _I8P) for a in llargs[1:5]]
        builder.call(fp, ptrs + [builder.trunc(llargs[5], i32)])
        return context.get_dummy_value()

    return sig, codegen


@functools.cache
def mujoco_functions() -> np.ndarray:
    """Addresses of MUJOCO_FUNCTIONS (int64), in the library the `mujoco` package loaded."""
    import mujoco

    where = Path(mujoco.__file__).parent
    libs = sorted(where.glob("libmujoco.so*")) + sorted(where.glob("libmujoco*.dylib"))
    if not libs:
        raise RuntimeError(f"no libmujoco shared library next to {mujoco.__file__}")
    lib = ctypes.CDLL(str(libs[0]))  # already loaded by the package: the same handle
    return np.array(
        [ctypes.cast(getattr(lib, name), ctypes.c_void_p).value for name in MUJOCO_FUNCTIONS],
        dtype=np.int64,
    )


class _UFunc(ctypes.Structure):
    """The head of numpy's PyUFuncObject (numpy/ufuncobject.h)."""

    _fields_ = [
        ("ob_refcnt", ctypes.c_ssize_t),
        ("ob_type", ctypes.c_void_p),
        ("nin", ctypes.c_int),
        ("nout", ctypes.c_int),
        ("nargs", ctypes.c_int),
        ("identity", ctypes.c_int),
        ("functions", ctypes.POINTER(ctypes.c_void_p)),
        ("data", ctypes.POINTER(ctypes.c_void_p)),
        ("ntypes", ctypes.c_int),
        ("reserved1", ctypes.c_int),
        ("name", ctypes.c_char_p),
        ("types", ctypes.POINTER(ctypes.c_char)),
    ]


@functools.cache
def ufunc_loop(ufunc: np.ufunc, char: str = "d") -> tuple[int, int]:
    """(address, data) of `ufunc`'s inner loop for the type `char` in and out (one input, one
    output): `loop(char** args, intp* n, intp* steps, void* data)` as numpy calls it."""
    head = _UFunc.from_address(id(ufunc))
    if head.name != ufunc.__name__.encode() or (head.nin, head.nout) != (1, 1):
        raise RuntimeError(f"numpy's ufunc layout is not the expected one (at {ufunc.__name__})")
    code = np.dtype(char).num
    table = [ord(head.types[i]) for i in range(head.ntypes * head.nargs)]
    for i in range(head.ntypes):
        if table[2 * i] == code and table[2 * i + 1] == code:
            return head.functions[i], head.data[i] or 0
    raise RuntimeError(f"numpy's {ufunc.__name__} has no {char}->{char} loop")


def fresh_cache(module_file: str, *depends_on: str) -> None:
    """Drop numba's cached kernels of `module_file` when a file its kernels call into changed.

    numba's cache (`cache=True`, in `__pycache__` next to the module) is checked against the
    module's own source only: a kernel that inlines kernels of other files (this file's
    intrinsics, another package's kernels) would go on running the old code after those files
    changed. Called at the module's import, before any of its kernels runs: a digest of the
    files `depends_on` (and this one) is kept beside the cache; when it differs, the module's
    cache files go and numba compiles afresh (seconds, once)."""
    import hashlib

    module = Path(module_file)
    digest = hashlib.sha256()
    for f in (__file__, *depends_on):
        digest.update(Path(f).read_bytes())
    cache = module.parent / "__pycache__"
    stamp = cache / f"{module.stem}.depends"
    try:
        if stamp.read_text() == digest.hexdigest():
            return
    except OSError:
        pass
    try:
        cache.mkdir(exist_ok=True)
        for old in cache.glob(f"{module.stem}.*.nb[ic]"):
            old.unlink()
        stamp.write_text(digest.hexdigest())
    except OSError:
        pass  # a read-only install: numba then caches elsewhere or not at all
