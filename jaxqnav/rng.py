"""A cheap counter-based PRNG for the inner loops, registered as a JAX PRNG.

Why: on a CPU the default ``threefry2x32`` generator costs about 20 rounds of
add/rotate/xor per 64 random bits, and a tabular Q-learning step needs ~22
random words (20 obstacle cells, an exploration coin, an action choice).
Profiles of the trainer showed threefry as the dominant cost.  ``hash32``
replaces it with one 32-bit integer finaliser per output word.

Design (all arithmetic on ``uint32``, wrapping):

* ``mix32`` is the "lowbias32" integer finaliser found by C. Wellons' hash
  prospector (two multiplies, three xor-shifts; a bijection on 32-bit words).
* A key is two words ``(k0, k1)``.  ``random_bits(key, n)`` returns
  ``keyed_mix32(k0 + i * W, k1)`` for ``i = 0..n-1``: a Weyl sequence pushed
  through a three-round finaliser (as in SplitMix), with the second key word
  XORed in after the first multiply round. One output word costs three
  multiplies, and every bit of the 64-bit key reaches every bit of every
  word (flipping any key bit flips each output bit with probability 1/2,
  measured in the tests), so no two keys give streams that differ by a
  constant or coincide through a fixed relation of their words. (An earlier
  version returned ``mix32(k0 + i * W) ^ k1``: keys sharing ``k0`` gave
  streams that differed by the constant ``k1 ^ k1'``, so a stream held 32
  bits of entropy; ``tests/test_rng.py`` shows that construction failing.)
* ``fold_in(key, d)`` returns ``(a, b)`` with ``t = mix32(k1 ^ (d * M + C1))``,
  ``a = mix32(k0 + t)``, ``b = mix32(t ^ a ^ C2)``: three finalisers, every
  child word depends on both parent words and on ``d``; distinct ``d`` give
  distinct ``t`` and hence distinct child keys.
* ``split(key, shape)`` is ``fold_in`` over ``0..n-1``.

Keys are made from a standard JAX key with :func:`hash32_key`, which folds
the 64 bits of a threefry key into a ``hash32`` key, so the key of every agent stays a function of
``jax.random.fold_in(root, seed)``: the documented way to name a run.

Statistical quality: good enough for simulation at the sizes used here (the
test-suite checks uniformity with chi-square tests and correlations across
lanes, steps and seeds); it is *not* a cryptographic generator and makes no
claim beyond 32-bit words.  Use ``impl="threefry2x32"`` keys (JAX's default)
wherever speed does not matter: every function here accepts any JAX key.
"""

from __future__ import annotations

import numpy as np
import jax
import jax.numpy as jnp
from jax.extend import random as jex_random

__all__ = [
    "HASH32",
    "mix32",
    "keyed_mix32",
    "stream_word",
    "hash32_key",
    "key_words",
    "words_key",
    "fold_words",
    "stream_words",
    "uniform_index",
    "uniform_unit",
    "index_thresholds",
    "bits_in_range",
]

_U32 = jnp.uint32
# Weyl increments and multipliers (odd, hence bijective modulo 2**32).
_WEYL = 0x9E3779B9  # 2**32 / golden ratio
_FOLD_MUL = 0x85EBCA77
_FOLD_SALT = 0x27D4EB2F
_CHILD_SALT = 0x165667B1
_ROOT = (0x5851F42D, 0x4C957F2D)


def mix32(x: jax.Array) -> jax.Array:
    """The lowbias32 finaliser: a bijection on uint32 words with low avalanche bias.

    Args:
      x: uint32 array, any shape (may be traced).

    Returns:
      uint32 array of the same shape.
    """
    x = x ^ (x >> 16)
    x = x * _U32(0x21F0AAAD)
    x = x ^ (x >> 15)
    x = x * _U32(0x735A2D97)
    x = x ^ (x >> 15)
    return x


def keyed_mix32(x: jax.Array, k: jax.Array) -> jax.Array:
    """The "triple32" finaliser (C. Wellons' hash prospector: three multiply
    rounds) with the word ``k`` XORed in after its first multiply.

    For fixed ``k`` a bijection of ``x``; for fixed ``x`` a bijection of ``k``.
    Both inputs pass at least two full multiply/xor-shift rounds, so flipping
    any bit of ``x`` or ``k`` flips each output bit with probability 1/2
    (measured in the tests).

    Args:
      x, k: uint32 arrays (broadcastable; may be traced).
    """
    x = x ^ (x >> 17)
    x = x * _U32(0xED5AD4BB)
    x = x ^ k
    x = x ^ (x >> 11)
    x = x * _U32(0xAC4C1B51)
    x = x ^ (x >> 15)
    x = x * _U32(0x31848BAB)
    x = x ^ (x >> 14)
    return x


def fold_words(k0: jax.Array, k1: jax.Array, data) -> tuple[jax.Array, jax.Array]:
    """``fold_in`` on a key held as its two words (elementwise; see module docstring)."""
    d = _U32(data & 0xFFFFFFFF) if isinstance(data, int) else jnp.asarray(data).astype(_U32)
    t = mix32(k1 ^ (d * _U32(_FOLD_MUL) + _U32(_FOLD_SALT)))
    a = mix32(k0 + t)
    b = mix32(t ^ a ^ _U32(_CHILD_SALT))
    return a, b


def stream_words(k0: jax.Array, k1: jax.Array, n: int, start: int = 0) -> tuple[jax.Array, ...]:
    """Words ``start .. start+n-1`` of a key's stream, as ``n`` separate arrays.

    Equal to ``jax.random.bits(key, (start + n,))[start:]`` for the ``hash32``
    key with words ``(k0, k1)``. Returning separate arrays (not one ``[n]``
    array) keeps every use an elementwise expression, which XLA vectorises
    across a batch of agents.
    """
    return tuple(keyed_mix32(k0 + _U32((_WEYL * i) & 0xFFFFFFFF), k1) for i in range(start, start + n))


def stream_word(k0: jax.Array, k1: jax.Array, i) -> jax.Array:
    """Word ``i`` of a key's stream for a traced index ``i`` (inside a loop):
    equal to ``stream_words(k0, k1, n)[i]`` (uint32 arithmetic wraps alike)."""
    return keyed_mix32(k0 + _U32(_WEYL) * jnp.asarray(i).astype(_U32), k1)


def _fold_in(key: jax.Array, data) -> jax.Array:
    a, b = fold_words(key[..., 0], key[..., 1], data)
    return jnp.stack([a, b], axis=-1)


def _seed(seed: jax.Array) -> jax.Array:
    # ``seed`` is an integer scalar: fold its low and high 32 bits into a root.
    seed = jnp.asarray(seed)
    lo = seed.astype(_U32)
    hi = (seed >> 32).astype(_U32) if seed.dtype.itemsize > 4 else _U32(0)
    root = jnp.array(_ROOT, dtype=_U32)
    return _fold_in(_fold_in(root, lo), hi)


def _split(key: jax.Array, shape) -> jax.Array:
    n = int(np.prod(shape)) if len(shape) else 1
    idx = jnp.arange(n, dtype=_U32)
    keys = _fold_in(jnp.broadcast_to(key, (n, 2)), idx)
    return keys.reshape(tuple(shape) + (2,))


def _random_bits(key: jax.Array, bit_width: int, shape) -> jax.Array:
    if bit_width not in (8, 16, 32):
        raise ValueError(f"hash32 generates 8, 16 or 32-bit words, not {bit_width}")
    n = int(np.prod(shape)) if len(shape) else 1
    idx = jnp.arange(n, dtype=_U32)
    words = keyed_mix32(key[0] + idx * _U32(_WEYL), key[1])  # = stream_words, as one array
    words = words.reshape(shape)
    if bit_width == 32:
        return words
    return (words >> (32 - bit_width)).astype(jnp.uint16 if bit_width == 16 else jnp.uint8)


HASH32 = jex_random.define_prng_impl(
    key_shape=(2,),
    seed=_seed,
    split=_split,
    random_bits=_random_bits,
    fold_in=_fold_in,
    name="hash32",
    tag="h32",
)
"""The ``hash32`` PRNG implementation: pass as ``impl=`` to ``jax.random.key``."""


def hash32_key(key: jax.Array) -> jax.Array:
    """A ``hash32`` key holding the same 64 bits as ``key``.

    Args:
      key: a typed JAX key (any implementation with at least 2 uint32 words of
        key data, e.g. the default threefry) or a ``hash32`` key (returned
        unchanged). May be batched and traced.

    Returns:
      A typed ``hash32`` key array of the same batch shape.
    """
    if not jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        raise TypeError(
            f"expected a typed JAX key (jax.random.key(...)), got dtype {key.dtype}"
        )
    if jax.random.key_impl(key) == HASH32:
        return key
    data = jax.random.key_data(key)[..., -2:].astype(_U32)
    # One fold so that structured key data (threefry's key(0) is all zeros)
    # does not give a structured hash32 key.
    return jax.random.wrap_key_data(_fold_in(data, 0), impl=HASH32)


def key_words(key: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The two words of a key as a ``hash32`` key (any other key is folded first)."""
    data = jax.random.key_data(hash32_key(key))
    return data[..., 0], data[..., 1]


def words_key(k0: jax.Array, k1: jax.Array) -> jax.Array:
    """The typed ``hash32`` key with words ``(k0, k1)``."""
    return jax.random.wrap_key_data(jnp.stack([k0, k1], axis=-1), impl=HASH32)


def uniform_index(words: jax.Array, n) -> jax.Array:
    """Map uniform uint32 words to indices in ``[0, n)`` by multiply-shift.

    ``floor(u * n / 2**32)`` computed exactly in 32-bit arithmetic (Lemire's
    method without rejection). Each index has probability within ``n / 2**32``
    (relative) of ``1/n``. ``n`` may be traced but must be below ``2**16``.

    Args:
      words: uint32 array.
      n: number of outcomes, scalar or broadcastable int (1 <= n < 65536).

    Returns:
      int32 array shaped like ``words``.
    """
    n = jnp.asarray(n).astype(_U32)
    high = (words >> 16) * n
    low = ((words & _U32(0xFFFF)) * n) >> 16
    return ((high + low) >> 16).astype(jnp.int32)


def uniform_unit(words: jax.Array) -> jax.Array:
    """Map uint32 words to float32 in ``[0, 1)`` on a grid of ``2**-24``."""
    return (words >> 8).astype(jnp.float32) * jnp.float32(2.0**-24)


def index_thresholds(j, n: int) -> jax.Array:
    """``ceil(j * 2**32 / n)`` modulo ``2**32``: the first word that maps to index ``j``.

    With ``uniform_index``, ``uniform_index(u, n) == j`` exactly when
    ``bits_in_range(u, index_thresholds(j, n), index_thresholds(j + 1, n))``.
    Testing a word against a target this way costs two integer operations
    instead of a multiply-shift per word.

    Args:
      j: int array in ``[0, n]`` (may be traced).
      n: static number of outcomes (``1 <= n < 2**16``).
    """
    q, r = divmod(1 << 32, n)
    j = jnp.asarray(j).astype(_U32)
    return j * _U32(q) + (j * _U32(r) + _U32(n - 1)) // _U32(n)


def bits_in_range(words: jax.Array, lower: jax.Array, upper: jax.Array) -> jax.Array:
    """``lower <= words < upper`` on the uint32 circle (``upper`` may wrap to 0)."""
    return (words - lower) < (upper - lower)
