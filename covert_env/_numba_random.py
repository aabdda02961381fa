"""numpy's float32 standard exponential draws from ``PCG64`` generators, compiled: the same
numbers as ``rng.standard_exponential(out=..., dtype=np.float32)``, and the generator left
where numpy would leave it, so the numpy ``Generator`` goes on exactly after them.

numpy 2.x (``numpy/random/src``): ``PCG64`` is PCG XSL-RR 128/64 (``pcg64.h``: the state
``s <- s * M + inc`` mod 2^128 with the 128-bit default multiplier M, output
``rotr64(hi ^ lo, hi >> 58)``), and ``next_uint32`` hands out the low half of a 64-bit
output and keeps the high half for the next call (``has_uint32``/``uinteger``). The float32
ziggurat (``random_standard_exponential_f`` in ``distributions.c``, tables from
``ziggurat_constants.h``): ``ri = next_uint32 >> 1; i = ri & 0xFF; ri >>= 8;
x = ri * we[i]``, accepted when ``ri < ke[i]``; else one more ``u = (next_uint32 >> 8) / 2^24``,
and at layer 0 the tail ``r - log1pf(-u)``, elsewhere x when ``(fe[i-1] - fe[i]) u + fe[i]
< expf(-x)``, else a fresh draw (numpy's recursion is this loop). ``log1pf`` and ``expf``
are the C library's, which numpy calls too (numba calls them by those names).

The generator's state is read and written in place, at the address numpy exposes
(``bit_generator.ctypes.state_address``: a ``pcg64_state {pcg64_random_t *pcg_state; int
has_uint32; uint32_t uinteger}`` whose ``pcg_state`` holds the state and increment, each a
little-endian 128-bit integer). :func:`state_addresses` hands those addresses out only for
plain ``PCG64`` generators, and :data:`MATCHES_NUMPY` is measured at import: draws of both
paths from several seeds, odd counts and the rare branches included, and the states after
them; where anything differs (another numpy, another layout), callers keep numpy's draws.
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import os
from typing import Sequence

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

# numpy's float32 exponential ziggurat tables (``ke_float``, ``we_float``, ``fe_float`` and
# ``ziggurat_exp_r_f`` of ``numpy/random/src/distributions/ziggurat_constants.h``, numpy 2.4.6)
# in ``ziggurat_f32.json`` next to this file, as the bits of each entry: the values numpy's
# compiled code reads (the header compiled with a C compiler, compared byte for byte with
# the tables in numpy's ``_generator`` extension). The kernels hold them as constants, so
# their SHA-256 is part of this file: editing the tables means editing this line, which
# invalidates numba's cache of this file's kernels.
_TABLES_SHA256 = "fab5b19235cc002abd624d940fc92dd15e2f2697c186ec77b7efd50179e42be1"


def _tables() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.float32]:
    """KE, WE, FE (256 entries each, read-only) and R, from ``ziggurat_f32.json``."""
    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), "ziggurat_f32.json")
    with open(path, "rb") as fh:
        raw = fh.read()
    if hashlib.sha256(raw).hexdigest() != _TABLES_SHA256:
        raise RuntimeError(f"{path} is not the ziggurat tables this module was written for (SHA-256 differs)")
    data = json.loads(raw)
    out = []
    for key, dtype in (("ke_float", np.uint32), ("we_float", np.float32), ("fe_float", np.float32)):
        table = np.array([int(w, 16) for w in data[key]], dtype=np.uint32).view(dtype)
        if table.shape != (256,):
            raise RuntimeError(f"{path}: {key} has {table.shape} entries, not 256")
        table.setflags(write=False)
        out.append(table)
    return (*out, np.uint32(int(data["ziggurat_exp_r_f"], 16)).view(np.float32))


#: the layers' acceptance bounds (x < KE[i]: accepted at once), widths (``we_float``), exp(-x)
#: at the layers' edges (``fe_float``) and the tail's start r (``ziggurat_exp_r_f``)
KE, WE, FE, R = _tables()

_MULTIPLIER = (2549297995355413924 << 64) + 4865540595714422341  # PCG_DEFAULT_MULTIPLIER_128
_TWO_M24 = np.float32(1.0 / 16777216.0)
_OPTIONS = dict(cache=True, nogil=True, error_model="numpy")
# offsets in numpy's structs: pcg64_state, then pcg64_random_t
_HAS, _WORD, _STATE_LO, _STATE_HI, _INC_LO, _INC_HI = 8, 12, 0, 8, 16, 24


def _pointer(builder, address, offset, bits):
    return builder.inttoptr(builder.add(address, offset), ir.PointerType(ir.IntType(bits)))


def _loader(bits):
    @intrinsic
    def load(typingctx, address, offset):
        """The unsigned integer at ``address + offset`` (int64s)."""
        def codegen(context, builder, signature, args):
            return builder.load(_pointer(builder, args[0], args[1], bits))
        return (types.uint64 if bits == 64 else types.uint32)(types.int64, types.int64), codegen
    return load


_load64, _load32 = _loader(64), _loader(32)


@intrinsic
def _store(typingctx, address, offset, value):
    """Write ``value`` (uint64 or uint32) at ``address + offset`` (int64s)."""
    def codegen(context, builder, signature, args):
        builder.store(args[2], _pointer(builder, args[0], args[1], value.bitwidth))
        return context.get_dummy_value()
    return types.void(types.int64, types.int64, value), codegen


@intrinsic
def _pcg_next(typingctx, lo, hi, inc_lo, inc_hi):
    """One PCG64 step: (new state lo, hi, the 64-bit XSL-RR output of the new state)."""
    u64 = types.uint64
    sig = types.UniTuple(u64, 3)(u64, u64, u64, u64)

    def codegen(context, builder, signature, args):
        i64, i128 = ir.IntType(64), ir.IntType(128)
        wide = lambda a, b: builder.or_(builder.shl(builder.zext(b, i128), ir.Constant(i128, 64)),
                                        builder.zext(a, i128))
        state = builder.add(builder.mul(wide(args[0], args[1]), ir.Constant(i128, _MULTIPLIER)),
                            wide(args[2], args[3]))
        new_lo = builder.trunc(state, i64)
        new_hi = builder.trunc(builder.lshr(state, ir.Constant(i128, 64)), i64)
        rot = builder.lshr(new_hi, ir.Constant(i64, 58))
        mixed = builder.xor(new_hi, new_lo)
        left = builder.and_(builder.neg(rot), ir.Constant(i64, 63))  # (v >> rot) | (v << (-rot & 63))
        out = builder.or_(builder.lshr(mixed, rot), builder.shl(mixed, left))
        return context.make_tuple(builder, signature.return_type, [new_lo, new_hi, out])
    return sig, codegen


@njit(inline="always", **_OPTIONS)
def _next32(lo, hi, inc_lo, inc_hi, has, word):
    """numpy's ``pcg64_next32``: the kept high half, else a new output's low half
    (keeping its high half). (value, lo, hi, has, word)."""
    if has:
        return word, lo, hi, False, word
    lo, hi, v = _pcg_next(lo, hi, inc_lo, inc_hi)
    return np.uint32(v & np.uint64(0xFFFFFFFF)), lo, hi, True, np.uint32(v >> np.uint64(32))


@njit(inline="always", **_OPTIONS)
def exponential(lo, hi, inc_lo, inc_hi, has, word):
    """numpy's ``random_standard_exponential_f``: (x, lo, hi, has, word, branch), the branch
    that returned x: 0 the layer at once, 1 the tail, 2 the wedge (after any rejections)."""
    while True:
        r, lo, hi, has, word = _next32(lo, hi, inc_lo, inc_hi, has, word)
        ri = r >> np.uint32(1)
        i = ri & np.uint32(0xFF)
        ri = ri >> np.uint32(8)
        x = np.float32(ri) * WE[i]
        if ri < KE[i]:
            return x, lo, hi, has, word, 0
        r, lo, hi, has, word = _next32(lo, hi, inc_lo, inc_hi, has, word)
        u = np.float32(r >> np.uint32(8)) * _TWO_M24
        if i == 0:
            return R - np.log1p(-u), lo, hi, has, word, 1
        if (FE[i - 1] - FE[i]) * u + FE[i] < np.exp(-x):
            return x, lo, hi, has, word, 2


@njit(inline="always", **_OPTIONS)
def load_state(address):
    """The PCG64 state at numpy's ``pcg64_state`` address: (lo, hi, inc_lo, inc_hi, has, word)."""
    p = np.int64(_load64(address, 0))
    has = _load32(address, _HAS) != np.uint32(0)
    return (_load64(p, _STATE_LO), _load64(p, _STATE_HI), _load64(p, _INC_LO), _load64(p, _INC_HI),
            has, _load32(address, _WORD))


@njit(inline="always", **_OPTIONS)
def store_state(address, lo, hi, has, word):
    """Write a state back where :func:`load_state` read it (the increment never changes)."""
    p = np.int64(_load64(address, 0))
    _store(p, _STATE_LO, lo)
    _store(p, _STATE_HI, hi)
    _store(address, _HAS, np.uint32(1) if has else np.uint32(0))
    _store(address, _WORD, word)


@njit(inline="always", **_OPTIONS)
def draw_into(address, out):
    """``len(out)`` float32 draws of the generator at ``address`` into ``out`` (1-d), in order."""
    lo, hi, inc_lo, inc_hi, has, word = load_state(address)
    for k in range(out.shape[0]):
        out[k], lo, hi, has, word, _ = exponential(lo, hi, inc_lo, inc_hi, has, word)
    store_state(address, lo, hi, has, word)


@njit("void(int64[::1], float32[:, ::1])", **_OPTIONS)
def fill(addresses, out):
    """Row b of ``out`` (B, n) from the generator at ``addresses[b]``: what
    ``rng_b.standard_exponential(out=out[b], dtype=np.float32)`` draws."""
    for b in range(addresses.shape[0]):
        draw_into(addresses[b], out[b])


@njit("void(int64[::1], int64)", **_OPTIONS)
def skip(addresses, count):
    """Advance each generator past ``count`` float32 exponential draws (numpy's stream, discarded)."""
    for b in range(addresses.shape[0]):
        lo, hi, inc_lo, inc_hi, has, word = load_state(addresses[b])
        for _ in range(count):
            _, lo, hi, has, word, _ = exponential(lo, hi, inc_lo, inc_hi, has, word)
        store_state(addresses[b], lo, hi, has, word)


@njit("void(int64, float32[::1], int64[::1])", **_OPTIONS)
def fill_counting(address, out, branches):
    """:func:`draw_into` for one generator, counting the draws that ended in each branch
    (``branches[0]`` at once, ``[1]`` the tail, ``[2]`` the wedge): what the tests cover."""
    lo, hi, inc_lo, inc_hi, has, word = load_state(address)
    for k in range(out.shape[0]):
        out[k], lo, hi, has, word, branch = exponential(lo, hi, inc_lo, inc_hi, has, word)
        branches[branch] += 1
    store_state(address, lo, hi, has, word)


def state_addresses(rngs: Sequence[np.random.Generator]) -> np.ndarray | None:
    """The ``pcg64_state`` addresses of ``rngs`` (int64, in order) when every one is a
    ``np.random.Generator`` over a plain ``np.random.PCG64``; else None (other bit generators
    draw through numpy). Valid while the generators live."""
    out = np.empty(len(rngs), dtype=np.int64)
    for b, rng in enumerate(rngs):
        if type(rng) is not np.random.Generator or type(rng.bit_generator) is not np.random.PCG64:
            return None
        out[b] = rng.bit_generator.ctypes.state_address
    return out


def _layout_matches(rng: np.random.Generator) -> bool:
    """Whether numpy's state struct is laid out as this module reads it (via ctypes)."""
    address = rng.bit_generator.ctypes.state_address
    pcg = ctypes.c_uint64.from_address(address).value
    words = [ctypes.c_uint64.from_address(pcg + 8 * k).value for k in range(4)]
    state = rng.bit_generator.state
    return (state["bit_generator"] == "PCG64" and (words[1] << 64 | words[0]) == state["state"]["state"]
            and (words[3] << 64 | words[2]) == state["state"]["inc"]
            and ctypes.c_int.from_address(address + _HAS).value == state["has_uint32"]
            and ctypes.c_uint32.from_address(address + _WORD).value == state["uinteger"])


def matches_numpy(seeds: Sequence[int] = (0, 1, 7, 2024, 99991), counts: Sequence[int] = (1, 3, 40_001, 20_000)) -> bool:
    """Whether :func:`fill` and :func:`skip` give numpy's draws and leave numpy's state, for
    generators from ``seeds``, drawing ``counts`` values in turn (odd counts leave a kept half
    word), each batch checked, then the tail and wedge branches required to have occurred."""
    branches = np.zeros(3, dtype=np.int64)
    for seed in seeds:
        mine, ref = np.random.default_rng(seed), np.random.default_rng(seed)
        if not _layout_matches(mine):
            return False
        address = state_addresses([mine])
        for n in counts:
            got = np.empty(n, dtype=np.float32)
            fill_counting(address[0], got, branches)
            want = ref.standard_exponential(n, dtype=np.float32)
            if not np.array_equal(got.view(np.uint32), want.view(np.uint32)) \
                    or mine.bit_generator.state != ref.bit_generator.state:
                return False
        skip(address, 5)
        ref.standard_exponential(5, dtype=np.float32)
        rows = np.empty((1, 7), dtype=np.float32)
        fill(address, rows)
        if not np.array_equal(rows[0], ref.standard_exponential(7, dtype=np.float32)) \
                or mine.bit_generator.state != ref.bit_generator.state:
            return False
    return bool(branches[1] > 0 and branches[2] > 0)


#: whether the compiled draws are numpy's here, bit for bit (measured at import)
MATCHES_NUMPY: bool = matches_numpy()
