"""numpy's float32 standard exponential draws from ``PCG64`` generators, compiled: the same
numbers as ``rng.standard_exponential(out=..., dtype=np.float32)``, and the generator left
where numpy would leave it, so the numpy ``Generator`` goes on exactly after them.

numpy 2.x (``numpy/random/src``): ``PCG64`` is PCG XSL-RR 128/64 (``pcg64.h``: the state
``s <- s * M + inc`` mod 2^128 with the 128-bit default multiplier M, output
``rotr64(hi ^ lo, hi >> 58)``), and ``next_uint32`` hands out the low half of a 64-bit
output and keeps the high half for the next call (``has_uint32``/``uinteger``). The float32
ziggurat (``random_standard_exponential_f`` in ``distributions.c``, tables from
``ziggurat_constants.h`` below): ``ri = next_uint32 >> 1; i = ri & 0xFF; ri >>= 8;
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
from typing import Sequence

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

# numpy's float32 exponential ziggurat tables (``ke_float``, ``we_float``, ``fe_float`` and
# ``ziggurat_exp_r_f`` of ``numpy/random/src/distributions/ziggurat_constants.h``, numpy 2.4.6)
# as the bits of each uint32 / float32 entry: the values numpy's compiled code reads (the
# header compiled with a C compiler, compared byte for byte with the tables in numpy's
# ``_generator`` extension). In this file, so that editing them invalidates numba's cache.


def _table(words: str, dtype: type) -> np.ndarray:
    """256 entries from their hexadecimal bits, read-only."""
    out = np.array([int(w, 16) for w in words.split()], dtype=np.uint32).view(dtype)
    if out.shape != (256,):
        raise ValueError(f"a ziggurat table has 256 entries, got {out.shape}")
    out.setflags(write=False)
    return out


#: x < KE[i]: the draw is accepted at once (``ke_float``)
KE = _table("""
00714851 00000000 004df56f 0061bbd6 006a6edd 006f44a0 00725474 00746ff9 0075f96f
007724d3 00781027 0078cdee 00796a2c 0079ed08 007a5c37 007abbd7 007b0ef4 007b57dc
007b9853 007bd1bb 007c052e 007c338c 007c5d8e 007c83c8 007ca6b8 007cc6c6 007ce449
007cff8c 007d18cd 007d3043 007d461d 007d5a84 007d6d9b 007d7f82 007d9053 007da028
007daf15 007dbd2d 007dca82 007dd722 007de31c 007dee7c 007df94d 007e0399 007e0d69
007e16c6 007e1fb6 007e2842 007e306f 007e3843 007e3fc4 007e46f6 007e4ddf 007e5481
007e5ae2 007e6104 007e66ec 007e6c9b 007e7215 007e775d 007e7c76 007e8160 007e8620
007e8ab6 007e8f24 007e936d 007e9793 007e9b95 007e9f77 007ea33a 007ea6de 007eaa66
007eadd1 007eb123 007eb45a 007eb779 007eba80 007ebd71 007ec04b 007ec310 007ec5c1
007ec85e 007ecae9 007ecd61 007ecfc7 007ed21c 007ed460 007ed694 007ed8b9 007edace
007edcd5 007edece 007ee0b8 007ee296 007ee466 007ee62a 007ee7e2 007ee98d 007eeb2d
007eecc1 007eee4a 007eefc9 007ef13d 007ef2a7 007ef406 007ef55c 007ef6a8 007ef7eb
007ef924 007efa55 007efb7d 007efc9c 007efdb2 007efec1 007effc7 007f00c5 007f01bb
007f02aa 007f0391 007f0470 007f0548 007f0618 007f06e2 007f07a4 007f0860 007f0914
007f09c2 007f0a69 007f0b09 007f0ba3 007f0c36 007f0cc2 007f0d48 007f0dc8 007f0e41
007f0eb4 007f0f21 007f0f88 007f0fe8 007f1042 007f1096 007f10e4 007f112b 007f116d
007f11a8 007f11dd 007f120c 007f1235 007f1258 007f1274 007f128a 007f129a 007f12a4
007f12a7 007f12a4 007f129b 007f128b 007f1274 007f1257 007f1233 007f1209 007f11d8
007f119f 007f1160 007f111a 007f10cc 007f1077 007f101b 007f0fb7 007f0f4b 007f0ed7
007f0e5c 007f0dd8 007f0d4c 007f0cb7 007f0c19 007f0b73 007f0ac3 007f0a0a 007f0947
007f087b 007f07a4 007f06c2 007f05d6 007f04df 007f03dc 007f02cd 007f01b2 007f008b
007eff56 007efe13 007efcc3 007efb64 007ef9f6 007ef878 007ef6ea 007ef54b 007ef39a
007ef1d6 007eefff 007eee14 007eec13 007ee9fd 007ee7cf 007ee589 007ee329 007ee0ae
007ede16 007edb61 007ed88c 007ed595 007ed27b 007ecf3b 007ecbd3 007ec841 007ec481
007ec091 007ebc6d 007eb811 007eb37a 007eaea4 007ea988 007ea422 007e9e6b 007e985d
007e91ef 007e8b1a 007e83d4 007e7c11 007e73c5 007e6ae1 007e6155 007e570f 007e4bf7
007e3ff3 007e32e6 007e24ac 007e1518 007e03f7 007df10a 007ddc03 007dc480 007daa09
007d8c00 007d699a 007d41c9 007d131e 007cdb97 007c9851 007c44f8 007bdabc 007b4e33
007a8a98 00796587 007777d9 00736d37
""", np.uint32)

#: the width of layer i per unit of the 23-bit draw (``we_float``)
WE = _table("""
358b2765 3202c4ec 3256b592 328c99ad 32a91737 32c28488 32d9c68f 32ef66c6 3301df82
330b86d9 3314c015 331d9c48 332628ae 332e6fc5 33367a08 333e4e6f 3345f2cb 334d6c03
3354be46 335bed2f 3362fbdf 3369ed12 3370c334 33778066 337e2693 33825bb7 33859a42
3388cf9c 338bfc67 338f2137 33923e93 339554f7 339864d5 339b6e97 339e729f 33a17146
33a46ae3 33a75fc3 33aa5031 33ad3c72 33b024c6 33b3096b 33b5ea9b 33b8c88c 33bba371
33be7b7c 33c150db 33c423b9 33c6f443 33c9c29e 33cc8ef2 33cf5964 33d22216 33d4e92b
33d7aec2 33da72fc 33dd35f6 33dff7cd 33e2b89d 33e57881 33e83794 33eaf5f0 33edb3ab
33f070e0 33f32da4 33f5ea0f 33f8a637 33fb6231 33fe1e13 34006cf9 3401caf0 340328f9
3404871e 3405e568 340743e1 3408a292 340a0183 340b60bf 340cc04d 340e2037 340f8085
3410e13f 3412426e 3413a41a 3415064c 3416690b 3417cc61 34193054 341a94ed 341bfa35
341d6032 341ec6ee 34202e70 342196bf 3422ffe5 342469e8 3425d4d1 342740a8 3428ad74
342a1b3e 342b8a0e 342cf9eb 342e6adf 342fdcf0 34315027 3432c48d 34343a29 3435b104
34372926 3438a299 343a1d63 343b998f 343d1724 343e962b 344016ae 344198b6 34431c4b
3444a176 34462842 3447b0b8 34493ae0 344ac6c6 344c5472 344de3ef 344f7547 34510884
34529db2 345434da 3455ce07 34576945 3459069f 345aa620 345c47d4 345debc7 345f9205
34613a9a 3462e594 346492ff 346642e8 3467f55c 3469aa6a 346b621f 346d1c8b 346ed9ba
347099be 34725ca4 3474227d 3475eb59 3477b748 3479865b 347b58a5 347d2e36 347f0720
348071bc 348161a7 3482535d 348346e6 34843c4e 348533a0 34862ce5 3487282b 3488257b
348924e3 348a266f 348b2a2c 348c3027 348d386d 348e430d 348f5015 34905f95 3491719b
34928637 34939d7b 3494b777 3495d43e 3496f3e0 34981673 34993c08 349a64b6 349b9090
349cbfad 349df224 349f280c 34a0617f 34a19e96 34a2df6c 34a4241d 34a56cc5 34a6b984
34a80a78 34a95fc4 34aab988 34ac17ea 34ad7b10 34aee320 34b05045 34b1c2a9 34b33a7b
34b4b7ea 34b63b29 34b7c46e 34b953ee 34bae9e7 34bc8696 34be2a3c 34bfd51f 34c18789
34c341c8 34c5042e 34c6cf14 34c8a2d7 34ca7fda 34cc6688 34ce5752 34d052b2 34d2592a
34d46b46 34d6899c 34d8b4ce 34daed8b 34dd348f 34df8aa7 34e1f0b2 34e467a2 34e6f07f
34e98c6b 34ec3ca4 34ef0285 34f1df93 34f4d579 34f7e613 34fb1375 34fe5ff2 3500e716
3502b08c 35048e0e 3506818c 35088d40 350ab3c3 350cf81e 350f5de5 3511e95e 35149fad
3517871c 351aa771 351e0a76 3521bcbb 3525cebe 352a56c2 352f73d7 3535533b 353c3a87
35449cff 354f4ee0 355e1cf3 35764ec9
""", np.float32)

#: exp(-x) at layer i's edge (``fe_float``)
FE = _table("""
3f800000 3f702a2f 3f668533 3f5f2804 3f590878 3f53b5d5 3f4ef4b9 3f4aa18e 3f46a51c
3f42ef44 3f3f7451 3f3c2b75 3f390ddb 3f36161a 3f333fd3 3f30876e 3f2de9eb 3f2b64c4
3f28f5d1 3f269b36 3f245358 3f221ccd 3f1ff659 3f1ddee2 3f1bd56d 3f19d91a 3f17e91f
3f1604c6 3f142b69 3f125c71 3f109756 3f0edb99 3f0d28c6 3f0b7e73 3f09dc3e 3f0841ca
3f06aec4 3f0522dc 3f039dca 3f021f47 3f00a716 3efe69f0 3efb916c 3ef8c437 3ef601ea
3ef34a2a 3ef09c9c 3eedf8ec 3eeb5ecc 3ee8cdef 3ee6460f 3ee3c6e7 3ee15037 3edee1c1
3edc7b4b 3eda1c9d 3ed7c582 3ed575c7 3ed32d3b 3ed0ebb1 3eceb0fb 3ecc7cf0 3eca4f65
3ec82834 3ec60738 3ec3ec4c 3ec1d74e 3ebfc81b 3ebdbe95 3ebbba9c 3eb9bc12 3eb7c2da
3eb5ced9 3eb3dff4 3eb1f612 3eb01119 3eae30f1 3eac5583 3eaa7eb9 3ea8ac7c 3ea6deb8
3ea51559 3ea35049 3ea18f77 3e9fd2d0 3e9e1a42 3e9c65ba 3e9ab529 3e99087e 3e975fa9
3e95ba9a 3e941943 3e927b94 3e90e180 3e8f4af8 3e8db7ef 3e8c2858 3e8a9c27 3e89134e
3e878dc3 3e860b78 3e848c62 3e831078 3e8197ac 3e8021f5 3e7d5e92 3e7a7f3b 3e77a5d0
3e74d240 3e720477 3e6f3c62 3e6c79f1 3e69bd11 3e6705b2 3e6453c2 3e61a733 3e5efff3
3e5c5df4 3e59c126 3e57297a 3e5496e2 3e520950 3e4f80b7 3e4cfd07 3e4a7e35 3e480433
3e458ef5 3e431e6e 3e40b292 3e3e4b56 3e3be8ae 3e398a8e 3e3730eb 3e34dbbb 3e328af3
3e303e88 3e2df670 3e2bb2a2 3e297313 3e2737bb 3e25008f 3e22cd86 3e209e98 3e1e73bc
3e1c4ce9 3e1a2a17 3e180b3d 3e15f054 3e13d954 3e11c634 3e0fb6ed 3e0dab79 3e0ba3cf
3e099fe9 3e079fc0 3e05a34c 3e03aa87 3e01b56c 3dff87e5 3dfbac2b 3df7d79d 3df40a30
3df043d8 3dec8489 3de8cc38 3de51adb 3de17068 3dddccd3 3dda3013 3dd69a1e 3dd30aea
3dcf826e 3dcc00a2 3dc8857c 3dc510f4 3dc1a301 3dbe3b9c 3dbadabc 3db7805a 3db42c6f
3db0def3 3dad97df 3daa572e 3da71cd8 3da3e8d7 3da0bb25 3d9d93bd 3d9a7299 3d9757b4
3d944309 3d913493 3d8e2c4d 3d8b2a34 3d882e44 3d853879 3d8248cf 3d7ebe86 3d78f7a5
3d733cf5 3d6d8e72 3d67ec18 3d6255e3 3d5ccbd1 3d574dde 3d51dc0a 3d4c7654 3d471cbb
3d41cf41 3d3c8de6 3d3758ac 3d322f96 3d2d12a9 3d2801e8 3d22fd59 3d1e0502 3d1918ec
3d14391e 3d0f65a3 3d0a9e85 3d05e3d0 3d013593 3cf927b6 3ceffd74 3ce6ec83 3cddf50b
3cd51737 3ccc5338 3cc3a943 3cbb198f 3cb2a45c 3caa49ed 3ca20a8e 3c99e691 3c91de4f
3c89f22b 3c822290 3c74dfef 3c65b5c9 3c56c7d3 3c481753 3c39a5b7 3c2b7498 3c1d85c6
3c0fdb4f 3c027791 3beaba90 3bd11f4f 3bb824fa 3b9fd4be 3b8839eb 3b62c59c 3b36c448
3b0ca35d 3ac95dab 3a7d9058 39ee18e2
""", np.float32)

#: the tail's start, ``ziggurat_exp_r_f``
R = np.uint32(0x40f64ec9).view(np.float32)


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
