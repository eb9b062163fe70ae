"""Action selection: exact probabilities, tie-breaking, temperature limits."""

import numpy as np
import jax
import jax.numpy as jnp
import pytest
from scipy import stats

from jaxqnav import rng
from jaxqnav.learning import exploration as ex


def _words(n, salt=0):
    k0, k1 = rng.key_words(jax.random.key(salt, impl=rng.HASH32))
    keys = rng.fold_words(k0, k1, jnp.arange(n, dtype=jnp.uint32))
    return jnp.stack(rng.stream_words(*keys, 2), axis=-1)  # [n, 2]


def _frequencies(sampler, q, n=40_000, salt=0):
    words = _words(n, salt)
    actions = np.asarray(jax.jit(jax.vmap(lambda w: sampler(w, q)))(words))
    return np.bincount(actions, minlength=q.shape[-1]) / n, actions


def _check(freq_actions, probs, n):
    counts = np.bincount(freq_actions, minlength=len(probs))
    probs = np.asarray(probs, np.float64)
    probs = probs / probs.sum()
    support = probs > 0
    assert np.all(counts[~support] == 0)
    if support.sum() > 1:
        assert stats.chisquare(counts[support], n * probs[support]).pvalue > 1e-4


@pytest.mark.parametrize("q", [[0.0, 0.0, 0.0, 0.0], [1.0, 3.0, 3.0, -2.0], [5.0, 1.0, 2.0, 3.0]])
@pytest.mark.parametrize("eps", [0.0, 0.3, 1.0])
def test_epsilon_greedy_distribution(q, eps):
    q = jnp.array(q)
    _, actions = _frequencies(lambda w, qq: ex.epsilon_greedy_action(w, qq, eps), q)
    probs = np.asarray(ex.epsilon_greedy_probabilities(q, eps))
    assert probs.sum() == pytest.approx(1.0)
    _check(actions, probs, len(actions))


def test_epsilon_zero_and_one_exact():
    q = jnp.array([0.0, 2.0, 1.0, 2.0])
    np.testing.assert_allclose(ex.epsilon_greedy_probabilities(q, 0.0), [0, 0.5, 0, 0.5])
    np.testing.assert_allclose(ex.epsilon_greedy_probabilities(q, 1.0), [0.25] * 4)


def test_ties_broken_at_random_not_first():
    q = jnp.zeros(4)
    freq, _ = _frequencies(lambda w, qq: ex.greedy_action(w[1], qq), q)
    assert freq.min() > 0.23  # all four tied actions are chosen, about equally


@pytest.mark.parametrize("tau", [0.1, 1.0, 10.0])
def test_boltzmann_distribution(tau):
    q = jnp.array([1.0, 0.5, -1.0, 0.9])
    _, actions = _frequencies(lambda w, qq: ex.boltzmann_action(w[1], qq, tau), q)
    probs = np.asarray(ex.boltzmann_probabilities(q, tau))
    expected = np.exp(np.array(q) / tau) / np.exp(np.array(q) / tau).sum()
    np.testing.assert_allclose(probs, expected, rtol=1e-5)
    _check(actions, probs, len(actions))


@pytest.mark.parametrize("tau", [1e-30, 1e-45, 0.0])
def test_boltzmann_tau_to_zero_is_greedy_without_nan(tau):
    q = jnp.array([1.0, 3.0, 3.0, 2.0])
    probs = np.asarray(ex.boltzmann_probabilities(q, tau))
    assert not np.isnan(probs).any()
    np.testing.assert_allclose(probs, [0, 0.5, 0.5, 0])
    _, actions = _frequencies(lambda w, qq: ex.boltzmann_action(w[1], qq, tau), q)
    assert set(np.unique(actions)) == {1, 2}


def test_boltzmann_huge_q_gaps_and_infinite_temperature():
    q = jnp.array([1e30, -1e30, 0.0, 1e30])
    probs = np.asarray(ex.boltzmann_probabilities(q, 1.0))
    assert not np.isnan(probs).any()
    np.testing.assert_allclose(probs, [0.5, 0, 0, 0.5])
    np.testing.assert_allclose(ex.boltzmann_probabilities(jnp.array([1.0, 2.0, 3.0]), jnp.inf), [1 / 3] * 3)


def test_eight_actions():
    q = jnp.array([0.0, 1.0, 1.0, 0.0, 1.0, 0.0, 0.0, 1.0])
    _, actions = _frequencies(lambda w, qq: ex.epsilon_greedy_action(w, qq, 0.2), q)
    _check(actions, np.asarray(ex.epsilon_greedy_probabilities(q, 0.2)), len(actions))


def test_samplers_jit_and_plain_agree():
    q = jnp.array([0.3, 0.1, 0.3, -1.0])
    w = _words(50, 9)
    plain = [int(ex.epsilon_greedy_action(wi, q, 0.5)) for wi in w]
    jitted = np.asarray(jax.jit(jax.vmap(lambda wi: ex.epsilon_greedy_action(wi, q, 0.5)))(w))
    assert plain == jitted.tolist()


# --------------------------------------------- against the NumPy samplers
def _random_rows(n, num_actions, seed):
    """Q rows with ties (values on a coarse grid) and without."""
    gen = np.random.default_rng(seed)
    rows = gen.normal(size=(n, num_actions)).astype(np.float32)
    rows[: n // 2] = np.round(rows[: n // 2])  # many exact ties
    return rows


@pytest.mark.parametrize("num_actions", [3, 4, 8])
def test_epsilon_greedy_equals_the_numpy_sampler(num_actions):
    """The action for given words equals tests/reference.py's epsilon-greedy
    (explore when unit(word 0) < epsilon, then the index(word 1)-th candidate)."""
    from reference import np_epsilon_greedy

    n = 4000
    rows = _random_rows(n, num_actions, num_actions)
    words = np.asarray(_words(n, salt=num_actions))
    eps = np.random.default_rng(0).choice([0.0, 0.1, 0.5, 1.0], n).astype(np.float32)
    ours = np.asarray(jax.jit(jax.vmap(ex.epsilon_greedy_action))(jnp.asarray(words), jnp.asarray(rows),
                                                                     jnp.asarray(eps)))
    ref = np.array([np_epsilon_greedy(w, r, e) for w, r, e in zip(words, rows, eps)])
    assert np.array_equal(ours, ref)


@pytest.mark.parametrize("tau", [0.05, 1.0, 20.0])
def test_boltzmann_equals_the_numpy_sampler(tau):
    """The action for a given word equals tests/reference.py's inversion
    sampler, except where u falls within 1e-6 of the total from an action's
    boundary (exp rounding in float32 can move a boundary that little)."""
    from reference import np_boltzmann

    n = 4000
    rows = _random_rows(n, 4, 7)
    words = np.asarray(_words(n, salt=3))[:, 1]
    ours = np.asarray(jax.jit(jax.vmap(lambda w, q: ex.boltzmann_action(w, q, tau)))(jnp.asarray(words),
                                                                                   jnp.asarray(rows)))
    ref = [np_boltzmann(w, r, tau) for w, r in zip(words, rows)]
    clear = np.array([margin > 1e-6 for _, margin in ref])
    assert clear.mean() > 0.99
    assert np.array_equal(ours[clear], np.array([a for a, _ in ref])[clear])
@pytest.mark.parametrize("eps", [0.0, 0.3, 1.0])
def test_epsilon_greedy_with_allowed_mask(eps):
    """Both choices among the allowed actions only: by hand, eps / |allowed| on
    each allowed action plus (1 - eps) on the best allowed (action 3 holds the
    row maximum but is not allowed)."""
    q = jnp.array([1.0, 2.0, 0.5, 9.0])
    allowed = jnp.array([True, True, False, False])
    _, actions = _frequencies(lambda w, qq: ex.epsilon_greedy_action(w, qq, eps, allowed), q)
    _check(actions, [eps / 2, eps / 2 + (1 - eps), 0.0, 0.0], len(actions))
    ties = jnp.array([3.0, 1.0, 3.0, 3.0])  # allowed ties: 0 and 2 (3 is masked)
    _, actions = _frequencies(lambda w, qq: ex.epsilon_greedy_action(w, qq, eps, jnp.array([1, 1, 1, 0], bool)), ties)
    _check(actions, [eps / 3 + (1 - eps) / 2, eps / 3, eps / 3 + (1 - eps) / 2, 0.0], len(actions))


def test_boltzmann_with_allowed_mask():
    q = jnp.array([1.0, 0.5, -1.0, 5.0])
    allowed = jnp.array([True, True, True, False])
    _, actions = _frequencies(lambda w, qq: ex.boltzmann_action(w[1], qq, 0.7, allowed), q)
    weights = np.exp(np.array([1.0, 0.5, -1.0]) / 0.7)
    _check(actions, list(weights / weights.sum()) + [0.0], len(actions))
