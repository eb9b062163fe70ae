"""hash32 PRNG: API contract, uniformity, independence across lanes/steps/seeds."""

import numpy as np
import jax
import jax.numpy as jnp
import pytest
from scipy import stats

from jaxqnav import rng

from reference import np_fold, np_mix32, np_words


def test_mix32_is_a_bijection_on_a_sample():
    x = jnp.arange(1 << 16, dtype=jnp.uint32) * jnp.uint32(65537)
    y = np.asarray(rng.mix32(x))
    assert len(np.unique(y)) == len(y)


def test_registered_impl_matches_word_functions():
    key = jax.random.key(7, impl=rng.HASH32)
    k0, k1 = rng.key_words(key)
    assert np.array_equal(np.array(rng.stream_words(k0, k1, 6)), np.asarray(jax.random.bits(key, (6,))))
    assert np.array_equal(np.array(rng.stream_words(k0, k1, 2, start=4)), np.asarray(jax.random.bits(key, (6,)))[4:])
    child = jax.random.fold_in(key, 11)
    assert np.array_equal(np.array(rng.fold_words(k0, k1, 11)), np.asarray(jax.random.key_data(child)))
    split = jax.random.split(key, 3)
    for i in range(3):
        assert np.array_equal(np.asarray(jax.random.key_data(split[i])),
                              np.array(rng.fold_words(k0, k1, i)))


def test_standard_jax_api_works_with_hash32():
    key = jax.random.key(0, impl=rng.HASH32)
    u = jax.random.uniform(key, (1000,))
    assert float(u.min()) >= 0.0 and float(u.max()) < 1.0
    r = jax.random.randint(key, (1000,), 0, 10)
    assert set(np.unique(np.asarray(r))) <= set(range(10))
    assert jax.random.bits(key, (4,), jnp.uint16).dtype == jnp.uint16


def test_hash32_key_converts_threefry_and_keeps_hash32():
    threefry = jax.random.key(0)
    h = rng.hash32_key(threefry)
    assert jax.random.key_impl(h) == rng.HASH32
    assert rng.hash32_key(h) is h
    # threefry key(0) is all zeros; the conversion must not give a degenerate key
    assert np.all(np.asarray(jax.random.key_data(h)) != 0)
    with pytest.raises(TypeError, match="typed JAX key"):
        rng.hash32_key(jnp.zeros(2, jnp.uint32))


def test_uniform_index_exact_against_integer_arithmetic():
    words = np.random.default_rng(0).integers(0, 2**32, size=10000, dtype=np.uint64)
    for n in (1, 2, 7, 98, 65535):
        expected = (words * n) >> 32
        got = np.asarray(rng.uniform_index(jnp.asarray(words, jnp.uint32), n))
        assert np.array_equal(got, expected.astype(np.int32))


def test_index_thresholds_match_uniform_index():
    n = 98
    j = jnp.arange(n + 1)
    thr = np.asarray(rng.index_thresholds(j, n), np.uint64)
    exact = np.array([-(-(int(i) << 32) // n) for i in range(n + 1)], np.uint64) % (1 << 32)
    assert np.array_equal(thr, exact)
    words = jnp.asarray(np.random.default_rng(1).integers(0, 2**32, size=5000, dtype=np.uint64), jnp.uint32)
    idx = np.asarray(rng.uniform_index(words, n))
    for target in (0, 1, 50, 97):
        inside = np.asarray(rng.bits_in_range(words, rng.index_thresholds(target, n),
                                              rng.index_thresholds(target + 1, n)))
        assert np.array_equal(inside, idx == target)


def _chi2_uniform(samples, n_bins):
    counts = np.bincount(samples, minlength=n_bins)
    return stats.chisquare(counts).pvalue


def test_uniformity_of_words_and_indices():
    key = jax.random.key(3, impl=rng.HASH32)
    words = np.asarray(jax.random.bits(key, (200_000,)))
    # top byte uniform
    assert _chi2_uniform((words >> 24).astype(np.int64), 256) > 1e-4
    # low byte uniform too (the finaliser must mix low bits)
    assert _chi2_uniform((words & 255).astype(np.int64), 256) > 1e-4
    idx = np.asarray(rng.uniform_index(jnp.asarray(words), 98))
    assert _chi2_uniform(idx, 98) > 1e-4


def _corr(a, b):
    return np.corrcoef(a.astype(np.float64), b.astype(np.float64))[0, 1]


def test_independence_across_lanes_steps_and_seeds():
    n = 20_000
    root = rng.key_words(jax.random.key(0))
    lanes = jnp.arange(n, dtype=jnp.uint32)
    lane_keys = rng.fold_words(*root, lanes)  # one key per lane (seed)
    step0 = np.asarray(rng.stream_words(*rng.fold_words(*lane_keys, 0), 1)[0]) >> 8
    step1 = np.asarray(rng.stream_words(*rng.fold_words(*lane_keys, 1), 1)[0]) >> 8
    word1 = np.asarray(rng.stream_words(*rng.fold_words(*lane_keys, 0), 2)[1]) >> 8
    bound = 4.5 / np.sqrt(n)
    assert abs(_corr(step0, step1)) < bound          # successive steps
    assert abs(_corr(step0, word1)) < bound          # successive words of a step
    assert abs(_corr(step0[:-1], step0[1:])) < bound  # neighbouring lanes
    assert abs(_corr(step0[::2], step0[1::2])) < bound
    # serial correlation along one stream
    stream = np.asarray(jax.random.bits(rng.words_key(*root), (n,))) >> 8
    assert abs(_corr(stream[:-1], stream[1:])) < bound


def test_no_two_lanes_share_a_stream():
    root = rng.key_words(jax.random.key(0))
    lanes = jnp.arange(100_000, dtype=jnp.uint32)
    k0, k1 = rng.fold_words(*root, lanes)
    pairs = np.asarray(k0).astype(np.uint64) << 32 | np.asarray(k1).astype(np.uint64)
    assert len(np.unique(pairs)) == len(pairs)
    # children of distinct parents with distinct first words never coincide
    e0, e1 = rng.fold_words(k0, k1, 5)
    pairs5 = np.asarray(e0).astype(np.uint64) << 32 | np.asarray(e1).astype(np.uint64)
    assert len(np.unique(pairs5)) == len(pairs5)


def test_uniform_unit_range():
    u = np.asarray(rng.uniform_unit(jnp.array([0, 0xFFFFFFFF, 1 << 31], jnp.uint32)))
    assert u[0] == 0.0 and u[1] < 1.0 and u[2] == 0.5


# ------------------------------------------------- related keys (the stream's construction)
def _np_stream(k0, k1, n):
    return np_words(k0, k1, n).astype(np.uint32)


def _stream(k0, k1, n=64):
    return np.asarray(jax.random.bits(rng.words_key(jnp.uint32(k0), jnp.uint32(k1)), (n,)))


def test_stream_equals_an_independent_numpy_transcription():
    """tests/reference.py's NumPy hash32 (which the NumPy trainer reference
    draws from) equals the library's words, fold_in and mix32."""
    for k0, k1 in ((0, 0), (1, 2), (0xDEADBEEF, 0x12345678), (0xFFFFFFFF, 0x80000000)):
        assert np.array_equal(_stream(k0, k1), _np_stream(k0, k1, 64))
        data = np.array([0, 1, 7, 2**31, 2**32 - 1], np.uint32)
        a, b = rng.fold_words(jnp.uint32(k0), jnp.uint32(k1), jnp.asarray(data))
        ra, rb = np_fold(k0, k1, data)
        assert np.array_equal(np.asarray(a), ra.astype(np.uint32)) and np.array_equal(np.asarray(b), rb.astype(np.uint32))
    x = np.random.default_rng(0).integers(0, 2**32, 1000, dtype=np.uint64)
    assert np.array_equal(np.asarray(rng.mix32(jnp.asarray(x, jnp.uint32))), np_mix32(x).astype(np.uint32))


def test_keys_sharing_a_word_do_not_give_related_streams():
    # The old construction mix32(k0 + i*W) ^ k1 fails the first assertion:
    # its two streams differ by the constant k1 ^ k1'.
    rs = np.random.default_rng(1)
    for _ in range(20):
        k0, k1, k1b, k0b = (int(v) for v in rs.integers(0, 2**32, 4))
        same_first = _stream(k0, k1) ^ _stream(k0, k1b)
        assert len(np.unique(same_first)) > 60
        same_second = _stream(k0, k1) ^ _stream(k0b, k1)
        assert len(np.unique(same_second)) > 60
        # flipping the top bit of both words is a fixed relation that a plain
        # XOR of k1 before the finaliser would cancel
        top = _stream(k0, k1) ^ _stream(k0 ^ 0x80000000, k1 ^ 0x80000000)
        assert len(np.unique(top)) > 60


def test_old_construction_fails_the_related_key_check():
    """The check above can fail: on the old construction it does."""
    def old(k0, k1, n=64):
        i = np.arange(n, dtype=np.uint64)
        x = (np.uint64(k0) + i * np.uint64(0x9E3779B9)) & np.uint64(0xFFFFFFFF)
        return np.asarray(rng.mix32(jnp.asarray(x, jnp.uint32))) ^ np.uint32(k1)

    assert len(np.unique(old(5, 7) ^ old(5, 123456))) == 1


def test_every_key_bit_changes_every_word():
    """Flip each of the 64 key bits: every word changes, and each of its bits
    flips with probability 1/2 (strict avalanche, within sampling noise)."""
    rs = np.random.default_rng(2)
    keys = rs.integers(0, 2**32, size=(256, 2), dtype=np.uint64).astype(np.uint32)
    n = 8
    base = np.stack([_np_stream(k0, k1, n) for k0, k1 in keys])
    for bit in range(64):
        flipped = keys.copy()
        flipped[:, bit // 32] ^= np.uint32(1 << (bit % 32))
        other = np.stack([_np_stream(k0, k1, n) for k0, k1 in flipped])
        diff = base ^ other
        assert np.all(diff != 0), bit
        per_output_bit = np.unpackbits(diff.view(np.uint8).reshape(-1, 4), axis=1).mean(axis=0)  # 2048 draws
        assert np.all(np.abs(per_output_bit - 0.5) < 0.06), (bit, per_output_bit)


def test_stream_word_with_a_traced_index_equals_stream_words():
    k0, k1 = jnp.uint32(0xDEADBEEF), jnp.uint32(12345)
    words = rng.stream_words(k0, k1, 40)
    traced = jax.jit(jax.vmap(lambda i: rng.stream_word(k0, k1, i)))(jnp.arange(40))
    assert np.array_equal(np.asarray(traced), np.asarray(jnp.stack(words)))
