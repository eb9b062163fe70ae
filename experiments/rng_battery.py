"""A statistical battery for jaxqnav's hash32 streams, drawn as the trainer draws them.

Words (default 1.16e9 from 8,192 seed keys): for seed ``s`` the agent key is
``hash32_key(fold_in(jax.random.key(0), s))``; episode ``e`` has key ``E =
fold_in(agent, e)``; its step ``t`` draws 21 words from ``fold_in(E, 2t)``
(TeleportGrid-10x10: 20 obstacle cells and the re-draw coin) and 2 from
``fold_in(E, 2t + 1)`` (the exploration coin and the action), in that
order. Each agent's words in (episode, step, word) order form its stream.

Tests (p-values; under a good generator each is uniform on [0, 1]):

* frequency: chi-square of the top byte and of the low byte (256 bins) over
  all words; the count of ones of each of the 32 bits (the smallest p of 32
  binomial z-tests, Sidak-corrected);
* serial correlation: z = sum(x_i x_{i+k}) / (sqrt(N) / 12) with x = u - 1/2,
  u = word / 2**32, for lags k = 1, 2 and 23 (the same word of the next
  step) along each agent's stream, and between the streams of neighbouring
  seeds (word i of seed s against word i of seed s + 1);
* gap test (Knuth, TAOCP 3.3.2): lengths of the runs between words with
  u < 1/8 along each stream, against the geometric law (bins 0..39 and
  a tail);
* birthday spacings (Marsaglia): 512 birthdays in a year of 2**24 days (the
  top 24 bits, and separately the low 24 bits) per block of 512 consecutive
  words of a stream, and the histogram of the number of repeated spacings
  (0..7 and a tail) against the same histogram from as many blocks of JAX's
  threefry2x32 generator (a chi-square test of homogeneity). Its usual
  reference, Poisson(m^3 / 4n) = Poisson(2), is only an approximation:
  ``--poisson-control 400000`` shows NumPy's PCG64 failing it at 400,000
  blocks, so the battery compares with a trusted generator instead.

Run: ``python experiments/rng_battery.py`` (about 10 minutes on 2 cores);
``--quick`` for a toy size. Writes nothing; prints a table and exits 0 when
no p-value is below ``--alpha`` (default 1e-4) or above ``1 - alpha``.
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np

ENV_WORDS, POLICY_WORDS = 21, 2
GAP_P, GAP_BINS = 1.0 / 8.0, 40
BIRTHDAYS, DAY_BITS, BIRTHDAY_BINS = 512, 24, 8


def _parse(argv):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=int, default=8192)
    p.add_argument("--episodes", type=int, default=64)
    p.add_argument("--steps", type=int, default=96, help="steps per episode")
    p.add_argument("--block", type=int, default=128, help="seeds generated and tested at a time")
    p.add_argument("--alpha", type=float, default=1e-4)
    p.add_argument("--quick", action="store_true", help="toy size (48 seeds x 4 episodes x 24 steps)")
    p.add_argument("--broken", action="store_true",
                   help="replace the finaliser by x ^ k1 (a bare Weyl sequence): the battery must fail it")
    p.add_argument("--poisson-control", type=int, default=0, metavar="BLOCKS",
                   help="only test BLOCKS birthday-spacings blocks of NumPy's PCG64 against Poisson(2)")
    args = p.parse_args(argv)
    if args.quick:
        args.seeds, args.episodes, args.steps, args.block = 48, 4, 24, 48
    if args.seeds % args.block:
        p.error("--seeds must be a multiple of --block")
    return args


def _programs(episodes, steps, broken=False):
    import jax
    import jax.numpy as jnp
    from jaxqnav import rng

    per_step = ENV_WORDS + POLICY_WORDS
    length = episodes * steps * per_step

    def stream(k0, k1):
        """One agent's words, uint32 [episodes * steps * 23]."""
        e = jnp.arange(episodes, dtype=jnp.uint32)
        t = jnp.arange(steps, dtype=jnp.uint32)
        ek0, ek1 = rng.fold_words(k0, k1, e)                       # [E]
        env0, env1 = rng.fold_words(ek0[:, None], ek1[:, None], 2 * t[None, :])       # [E, T]
        pol0, pol1 = rng.fold_words(ek0[:, None], ek1[:, None], 2 * t[None, :] + 1)
        words = _weyl_words if broken else rng.stream_words
        env = jnp.stack(words(env0, env1, ENV_WORDS), axis=-1)
        pol = jnp.stack(words(pol0, pol1, POLICY_WORDS), axis=-1)
        return jnp.concatenate([env, pol], axis=-1).reshape(-1)

    def words_of(seeds):
        keys = jax.vmap(lambda s: jax.random.fold_in(jax.random.key(0), s))(seeds)
        k0, k1 = rng.key_words(keys)
        return jax.vmap(stream)(k0, k1)                             # [B, L]

    def centred(w):
        return (w >> 8).astype(jnp.float32) * jnp.float32(2.0 ** -24) - 0.5

    def stats(seeds):
        """Sums and histograms of seeds[:-1]; the last seed is only the
        neighbour of the one before it."""
        w_all = words_of(seeds)                                     # [B + 1, L]
        w = w_all[:-1]
        out = {"top": jnp.bincount((w >> 24).astype(jnp.int32).ravel(), length=256),
               "low": jnp.bincount((w & 255).astype(jnp.int32).ravel(), length=256),
               "bits": jnp.stack([jnp.sum(((w >> b) & 1).astype(jnp.int32), axis=1) for b in range(32)], -1)}
        x = centred(w)
        for lag in (1, 2, per_step):
            out[f"lag{lag}"] = jnp.sum(x[:, :-lag] * x[:, lag:], axis=1)   # [B] float32, each ~ +-sqrt(L)/12
        # neighbouring seeds: row s against row s + 1 (the block's last row against the next block's first)
        out["seeds"] = jnp.sum(x * centred(w_all[1:]), axis=1)
        # gap test along each stream
        u = w < jnp.uint32(int(GAP_P * 2**32))
        idx = jnp.arange(w.shape[1], dtype=jnp.int32)
        last = jax.lax.cummax(jnp.where(u, idx[None, :], -1), axis=1)
        prev = jnp.concatenate([jnp.full((w.shape[0], 1), -1, jnp.int32), last[:, :-1]], axis=1)
        gap = idx[None, :] - prev - 1
        counted = u & (prev >= 0)
        out["gaps"] = jnp.bincount(jnp.where(counted, jnp.minimum(gap, GAP_BINS), GAP_BINS + 1).ravel(),
                                   length=GAP_BINS + 2)[:GAP_BINS + 1]
        # birthday spacings on blocks of 512 words, and as many blocks of threefry
        n_blocks = w.shape[1] // BIRTHDAYS
        blocks = w[:, :n_blocks * BIRTHDAYS].reshape(-1, BIRTHDAYS)
        reference = jax.random.bits(jax.random.fold_in(jax.random.key(20240601), seeds[0]), blocks.shape, jnp.uint32)
        for source, words in (("", blocks), ("_threefry", reference)):
            for name, days in (("bday_top", words >> (32 - DAY_BITS)), ("bday_low", words & ((1 << DAY_BITS) - 1))):
                b = jnp.sort(days, axis=1)
                spacing = jnp.sort(jnp.concatenate([b[:, :1], jnp.diff(b, axis=1)], axis=1), axis=1)
                repeats = jnp.sum(jnp.diff(spacing, axis=1) == 0, axis=1)
                out[name + source] = jnp.bincount(jnp.minimum(repeats, BIRTHDAY_BINS), length=BIRTHDAY_BINS + 1)
        return out

    return jax.jit(stats), length


def _weyl_words(k0, k1, n):
    """A deliberately bad stream (no finaliser): (k0 + i * W) ^ k1."""
    import jax.numpy as jnp

    return tuple((k0 + jnp.uint32((0x9E3779B9 * i) & 0xFFFFFFFF)) ^ k1 for i in range(n))


def _chi2(observed, expected):
    from scipy import stats

    observed, expected = np.asarray(observed, np.float64), np.asarray(expected, np.float64)
    stat = float(((observed - expected) ** 2 / expected).sum())
    return stat, float(stats.chi2.sf(stat, len(observed) - 1))


def _merge_sparse(table, minimum=10):
    """Merge the right-most columns of a 2 x K table until every column sum is >= minimum."""
    table = np.asarray(table, np.float64)
    while table.shape[1] > 2 and table[:, -1].sum() < minimum:
        table = np.concatenate([table[:, :-2], table[:, -2:].sum(axis=1, keepdims=True)], axis=1)
    return table


def _normal(z):
    from scipy import stats

    return float(2 * stats.norm.sf(abs(z)))


def poisson_control(blocks: int, seed: int = 1) -> tuple[float, float, float]:
    """Birthday spacings of NumPy's PCG64 against the Poisson(2) law:
    ``(chi-square, p-value, mean number of repeated spacings)``."""
    from scipy import stats

    gen = np.random.default_rng(seed)
    counts, repeats_total = np.zeros(BIRTHDAY_BINS + 1), 0
    for start in range(0, blocks, 20_000):
        b = np.sort(gen.integers(0, 2 ** DAY_BITS, size=(min(20_000, blocks - start), BIRTHDAYS)), axis=1)
        spacing = np.sort(np.concatenate([b[:, :1], np.diff(b, axis=1)], axis=1), axis=1)
        repeats = (np.diff(spacing, axis=1) == 0).sum(axis=1)
        counts += np.bincount(np.minimum(repeats, BIRTHDAY_BINS), minlength=BIRTHDAY_BINS + 1)
        repeats_total += int(repeats.sum())
    lam = BIRTHDAYS ** 3 / (4.0 * 2 ** DAY_BITS)
    probs = np.append(stats.poisson.pmf(np.arange(BIRTHDAY_BINS), lam), stats.poisson.sf(BIRTHDAY_BINS - 1, lam))
    chi2, p = _chi2(counts, blocks * probs)
    return chi2, p, repeats_total / blocks


def main(argv=None) -> int:
    args = _parse(argv)
    if args.poisson_control:
        chi2, p, mean = poisson_control(args.poisson_control)
        print(f"PCG64 birthday spacings vs Poisson(2), {args.poisson_control:,} blocks of 512 in 2^24: "
              f"chi-square {chi2:.2f} (8 dof), p = {p:.3g}, mean repeated spacings {mean:.4f}")
        return 0
    import jaxqnav as jq

    jq.use_cpu_cores()
    import jax
    import jax.numpy as jnp
    from scipy import stats

    stats_fn, length = _programs(args.episodes, args.steps, args.broken)
    total = {}
    started = time.perf_counter()
    for start in range(0, args.seeds, args.block):
        part = jax.tree.map(np.asarray, stats_fn(jnp.arange(start, start + args.block + 1, dtype=jnp.int32)))
        for k, v in part.items():
            v = v.astype(np.float64)
            total[k] = total.get(k, 0) + (v.sum(axis=0) if k.startswith(("lag", "seeds", "bits")) else v)
    seconds = time.perf_counter() - started
    n_words = args.seeds * length
    rows = []
    rows.append(("frequency, top byte", n_words, *_chi2(total["top"], np.full(256, n_words / 256))))
    rows.append(("frequency, low byte", n_words, *_chi2(total["low"], np.full(256, n_words / 256))))
    z_bits = (total["bits"] - n_words / 2) / math.sqrt(n_words / 4)
    p_bits = min(_normal(z) for z in z_bits)
    rows.append(("bit frequency (worst of 32 bits)", n_words, float(np.max(np.abs(z_bits))),
                 1 - (1 - p_bits) ** 32))
    for lag in (1, 2, ENV_WORDS + POLICY_WORDS):
        n = args.seeds * (length - lag)
        z = total[f"lag{lag}"] / (math.sqrt(n) / 12.0)
        rows.append((f"serial correlation, lag {lag}" + (" (next step)" if lag > 2 else ""), n, z, _normal(z)))
    n = args.seeds * length
    z = total["seeds"] / (math.sqrt(n) / 12.0)
    rows.append(("correlation of neighbouring seeds' streams", n, z, _normal(z)))
    gaps = total["gaps"]
    k = np.arange(GAP_BINS)
    expected = gaps.sum() * np.append(GAP_P * (1 - GAP_P) ** k, (1 - GAP_P) ** GAP_BINS)
    rows.append(("gap test, u < 1/8 (gaps 0..39, 40+)", int(gaps.sum()), *_chi2(gaps, expected)))
    for name, label in (("bday_top", "top 24 bits"), ("bday_low", "low 24 bits")):
        table = _merge_sparse(np.stack([total[name], total[name + "_threefry"]]))
        chi2, p, _, _ = stats.chi2_contingency(table, correction=False)
        rows.append((f"birthday spacings, {label}, vs threefry", int(total[name].sum()), float(chi2), float(p)))

    print(f"{'broken (bare Weyl) stream' if args.broken else 'hash32'} battery: {n_words:,} words ({n_words / 1e9:.2f}e9) from {args.seeds:,} seed keys x "
          f"{args.episodes} episodes x {args.steps} steps x {ENV_WORDS + POLICY_WORDS} words, as the trainer "
          f"derives them; {seconds:.0f} s")
    print(f"{'test':<52} {'N':>15} {'statistic':>12} {'p-value':>9}")
    bad = 0
    for name, n, stat, p in rows:
        flag = "" if args.alpha <= p <= 1 - args.alpha else "  <- outside [alpha, 1 - alpha]"
        bad += bool(flag)
        print(f"{name:<52} {n:>15,} {stat:>12.3f} {p:>9.4f}{flag}")
    print(f"{len(rows) - bad} of {len(rows)} p-values in [{args.alpha:g}, {1 - args.alpha:g}]")
    return 0 if bad == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
