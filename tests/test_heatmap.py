"""success_heatmap: layout, exact vs Monte Carlo, masking, intervals, bad input."""

import math

import numpy as np
import pytest
from scipy import stats

import jaxqnav as jq
from jaxqnav.envs import GridSpec, GridWorld
from jaxqnav.heatmap import bootstrap_interval, goal_cells


@pytest.fixture(scope="module")
def small():
    env = GridWorld(GridSpec(height=4, width=4, n_obstacles=3, motion="teleport"), name="Tiny")
    params = env.make_params(start=(0, 0), goal=(3, 3))
    ds = jq.success_heatmap(env, params, max_steps=(4, 10), num_seeds=6, num_episodes=60, num_trials=600)
    return env, params, ds


def test_layout_and_masking(small):
    env, params, ds = small
    assert tuple(ds["success"].dims) == ("policy", "max_steps", "row", "col")
    assert list(ds["policy"].values) == ["random", "learned", "optimal"]
    assert list(ds["max_steps"].values) == [4, 10]
    s = ds["success"].values
    assert np.isnan(s[:, :, 0, 0]).all()  # the start
    assert np.isfinite(s[:, :, 1:, :]).all() and np.isfinite(s[:, :, 0, 1:]).all()
    assert ds.attrs["exact"] == 1
    assert ds["learned_by_seed"].shape == (2, 6, 4, 4)


def test_probabilities_ordered_and_exact_matches_monte_carlo(small):
    _, _, ds = small
    s = ds["success"]
    rnd, learned, opt = (s.sel(policy=p).values for p in ("random", "learned", "optimal"))
    ok = np.isfinite(opt)
    assert np.all(opt[ok] >= learned[ok] - 1e-5) and np.all(opt[ok] >= rnd[ok] - 1e-5)
    assert np.all((opt[ok] >= 0) & (opt[ok] <= 1))
    # longer horizons never lower a success probability
    assert np.all(opt[1][ok[1]] >= opt[0][ok[0]] - 1e-6)
    # Monte Carlo successes are binomial (learned: a sum of per-seed binomials,
    # whose tails are no heavier than one binomial with the mean probability);
    # an exact two-sided tail test, so probabilities near 0 or 1 are judged right.
    for policy, n in (("random", 600), ("learned", 600 * 6)):
        exact = np.clip(ds["success"].sel(policy=policy).values[ok].astype(np.float64), 0, 1)
        successes = np.round(ds["success_mc"].sel(policy=policy).values[ok].astype(np.float64) * n)
        low = stats.binom.cdf(successes, n, exact)
        high = stats.binom.sf(successes - 1, n, exact)
        tail = np.minimum(low, high)
        assert tail.min() > 1e-6, (policy, tail.min())


def test_learned_interval_contains_the_mean(small):
    _, _, ds = small
    m = ds["success"].sel(policy="learned").values
    lo = ds["success_low"].sel(policy="learned").values
    hi = ds["success_high"].sel(policy="learned").values
    ok = np.isfinite(m)
    assert np.all(lo[ok] <= m[ok] + 1e-6) and np.all(m[ok] <= hi[ok] + 1e-6)
    np.testing.assert_allclose(ds["learned_by_seed"].mean("seed").values[ok], m[ok], rtol=1e-5)


def test_bootstrap_interval_reference():
    rng = np.random.default_rng(1)
    x = rng.normal(0.5, 0.1, size=(3, 400))
    lo, hi = bootstrap_interval(x)
    se = x.std(axis=1, ddof=1) / math.sqrt(400)
    np.testing.assert_allclose(hi - lo, 2 * 1.96 * se, rtol=0.15)
    assert np.all(lo < x.mean(axis=1)) and np.all(x.mean(axis=1) < hi)


def test_static_map_unreachable_goals_are_masked_and_reported():
    env = GridWorld(GridSpec(height=4, width=5, n_obstacles=0, connectivity=4, motion="static"), name="Walled")
    params = env.make_params(start=(0, 0), goal=(0, 1), obstacle_map="""
    ..#..
    ..#..
    ###..
    .....
    """)
    goals, reachable = goal_cells(env, params)
    assert not reachable[[tuple(g) for g in goals].index((0, 3))]
    ds = jq.success_heatmap(env, params, max_steps=(10,), num_seeds=2, num_episodes=5, num_trials=20,
                            policies=("random", "optimal"))
    s = ds["success"].sel(policy="optimal", max_steps=10).values
    assert s[0, 1] == pytest.approx(1.0) and np.isnan(s[0, 3]) and np.isnan(s[2, 0])  # wall cell and walled-off
    assert "(0, 3)" in ds.attrs["masked_unreachable_goals"]


def test_wander_grid_uses_monte_carlo_only():
    env, params = jq.make("WanderGrid-10x10", height=4, width=4, n_obstacles=2)
    ds = jq.success_heatmap(env, params, max_steps=(8,), num_seeds=2, num_episodes=10, num_trials=50)
    assert ds.attrs["exact"] == 0
    assert np.isnan(ds["success"].sel(policy="optimal").values).all()
    np.testing.assert_allclose(ds["success"].sel(policy="random").values, ds["success_mc"].sel(policy="random").values)


def test_bad_input(teleport):
    env, params = teleport
    with pytest.raises(ValueError, match="policies: unknown policy 'greedy'"):
        jq.success_heatmap(env, params, policies=("greedy",))
    with pytest.raises(ValueError, match="max_steps"):
        jq.success_heatmap(env, params, max_steps=(0,))
    with pytest.raises(ValueError, match="num_trials"):
        jq.success_heatmap(env, params, num_trials=0)
    with pytest.raises(ValueError, match="alpha"):
        jq.success_heatmap(env, params, hp=jq.HParams(alpha=2.0))
