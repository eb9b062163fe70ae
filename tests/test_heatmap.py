"""success_heatmap: layout, exact vs Monte Carlo, masking, intervals, bad input."""

import json
import math

import numpy as np
import pytest
from scipy import stats

import jax
import jax.numpy as jnp

import jaxqnav as jq
import jaxqnav.heatmap
from jaxqnav import planning
from jaxqnav.envs import GridSpec, GridWorld
from jaxqnav.heatmap import bootstrap_interval, goal_cells


@pytest.fixture(scope="module")
def small():
    env = GridWorld(GridSpec(height=4, width=4, n_obstacles=3, motion="teleport"), name="Tiny")
    params = env.make_params(start=(0, 0), goal=(3, 3))
    ds = jq.success_heatmap(env, params, max_steps=(4, 10), num_seeds=6, num_episodes=60, num_trials=600)
    return env, params, ds


@pytest.mark.slow
def test_layout_and_masking(small):
    env, params, ds = small
    assert tuple(ds["success"].dims) == ("policy", "max_steps", "row", "col")
    assert list(ds["policy"].values) == ["random_fixed", "random", "learned", "optimal"]
    assert ds.attrs["table"] == "mean"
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
    assert [0, 3] in json.loads(ds.attrs["masked_unreachable_goals"])


@pytest.mark.slow
def test_wander_grid_uses_monte_carlo_only():
    # without obstacles the wandering world is a plain random walk over the in-grid moves: its success
    # within T is the walker's DP (_walk_within), which the Monte Carlo estimate must match
    env, params = jq.make("WanderGrid-10x10", height=4, width=4, n_obstacles=0)
    assert env.spec.connectivity == 4 and tuple(np.asarray(params.start)) == (0, 0)
    trials = 3000
    ds = jq.success_heatmap(env, params, max_steps=(3, 8), num_seeds=2, num_episodes=10, num_trials=trials,
                            policies=("random", "optimal"))
    assert ds.attrs["exact"] == 0
    assert np.isnan(ds["success"].sel(policy="optimal").values).all()
    got = ds["success"].sel(policy="random")
    for r in range(4):
        for c in range(4):
            if (r, c) == (0, 0):
                continue
            for horizon in (3, 8):
                exact = _walk_within(set(), set(), 0, r * 4 + c, 4, 4, horizon)
                k = round(float(got.sel(max_steps=horizon, row=r, col=c)) * trials)
                tail = min(stats.binom.cdf(k, trials, exact), stats.binom.sf(k - 1, trials, exact))
                assert tail > 1e-6, ((r, c), horizon, k / trials, exact)


def test_bad_input(teleport):
    env, params = teleport
    with pytest.raises(ValueError, match=r"policies: unknown policy 'greedy'; valid: \['random_fixed', 'random', "
                                         r"'learned', 'optimal'\]"):
        jq.success_heatmap(env, params, policies=("greedy",))
    with pytest.raises(ValueError, match="table: must be one of \\['mean', 'final'\\]"):
        jq.success_heatmap(env, params, table="average")
    for bad in ([], [20, 10], [10, 10], [0, 5], [5, 2.5], "10", 0):
        with pytest.raises(ValueError, match="num_episodes: "):
            jq.success_heatmap(env, params, num_episodes=bad)
    with pytest.raises(ValueError, match="max_steps"):
        jq.success_heatmap(env, params, max_steps=(0,))
    with pytest.raises(ValueError, match="num_trials"):
        jq.success_heatmap(env, params, num_trials=0)
    with pytest.raises(ValueError, match="alpha"):
        jq.success_heatmap(env, params, hp=jq.HParams(alpha=2.0))


def _walk_within(omap_cells, blocked, start, goal, h, w, horizon):
    """Exact P(the random walker reaches ``goal`` within ``horizon`` steps) on a
    fixed layout (``blocked``: set of cells): DP over the walker's cell."""
    def moves(cell):
        r, c = divmod(cell, w)
        out = [(r + dr) * w + c + dc for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1))
               if 0 <= r + dr < h and 0 <= c + dc < w]
        return [(t if t not in blocked and t not in omap_cells else cell) for t in out]

    p = np.zeros(h * w)
    p[goal] = 1.0
    for _ in range(horizon):
        new = np.array([np.mean([p[t] for t in moves(s)]) for s in range(h * w)])
        new[goal] = 1.0
        p = new
    return p[start]


@pytest.mark.parametrize("overlap", [False, True])
def test_random_fixed_matches_the_average_over_every_layout(overlap):
    """Algorithm 2 as written on a 2x3 grid with 2 obstacles: the exact value is
    the walker's DP on each fixed layout, averaged over all layouts (the 6
    pairs of distinct cells among the 4 other than start and goal, or the 16
    ordered independent draws); Monte Carlo must agree (exact binomial tails)."""
    h, w = 2, 3
    env = GridWorld(GridSpec(height=h, width=w, n_obstacles=2, motion="teleport", obstacle_overlap=overlap),
                    name="Tiny")
    params = env.make_params(start=(0, 0), goal=(1, 2))
    goals, _ = goal_cells(env, params)
    horizons = (1, 3, 6, 12)
    trials = 4000
    frac = jq.heatmap.fixed_obstacle_walk(env, params, goals, jax.random.key(5), trials, horizons)
    for gi, (r, c) in enumerate(goals):
        goal = r * w + c
        others = [cell for cell in range(h * w) if cell not in (0, goal)]
        import itertools

        layouts = (itertools.product(others, repeat=2) if overlap else itertools.combinations(others, 2))
        layouts = [set(x) for x in layouts]
        for ti, horizon in enumerate(horizons):
            exact = np.mean([_walk_within(set(), lay, 0, goal, h, w, horizon) for lay in layouts])
            k = round(frac[ti, gi] * trials)
            tail = min(stats.binom.cdf(k, trials, exact), stats.binom.sf(k - 1, trials, exact))
            assert tail > 1e-6, ((r, c), horizon, frac[ti, gi], exact)


def _fixed_layout_average(h, w, start, goal, k, horizons):
    """``{T: exact P(reach goal within T)}`` of the walker among ``k`` fixed
    obstacles, averaged over every layout of ``k`` distinct cells other than
    the start and the goal: _walk_within's DP for all layouts at once."""
    import itertools

    others = [cell for cell in range(h * w) if cell not in (start, goal)]
    layouts = np.array(list(itertools.combinations(others, k)))
    blocked = np.zeros((len(layouts), h * w), bool)
    blocked[np.arange(len(layouts))[:, None], layouts] = True
    neighbours = [[(r + dr) * w + c + dc for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1))
                   if 0 <= r + dr < h and 0 <= c + dc < w] for r, c in (divmod(s, w) for s in range(h * w))]
    p = np.zeros((len(layouts), h * w))
    p[:, goal] = 1.0
    out = {}
    for t in range(1, max(horizons) + 1):
        p = np.stack([np.mean([np.where(blocked[:, n], p[:, s], p[:, n]) for n in neighbours[s]], axis=0)
                      for s in range(h * w)], axis=1)
        p[:, goal] = 1.0
        if t in horizons:
            out[t] = float(p[:, start].mean())
    return out


def test_random_fixed_in_the_heatmap_with_wilson_interval(small):
    _, _, ds = small
    fixed = ds.sel(policy="random_fixed")
    ok = np.isfinite(fixed["success"].values)
    assert np.all(fixed["success_low"].values[ok] <= fixed["success"].values[ok] + 1e-6)
    assert np.all(fixed["success"].values[ok] <= fixed["success_high"].values[ok] + 1e-6)
    # against the exact average of the walker's DP over every layout of the 3 obstacles (distinct cells
    # other than the start and the goal), within exact binomial tails of the fixture's 600 trials
    env, params, _ = small
    assert env.spec.connectivity == 4 and not env.spec.obstacle_overlap and env.spec.n_obstacles == 3
    trials = 600
    for r in range(4):
        for c in range(4):
            if (r, c) == (0, 0):
                continue
            exact = _fixed_layout_average(4, 4, 0, r * 4 + c, 3, (4, 10))
            for horizon in (4, 10):
                k = round(float(fixed["success"].sel(max_steps=horizon, row=r, col=c)) * trials)
                tail = min(stats.binom.cdf(k, trials, exact[horizon]), stats.binom.sf(k - 1, trials, exact[horizon]))
                assert tail > 1e-6, ((r, c), horizon, k / trials, exact[horizon])
                # its 95 % Wilson score interval, written out
                z, p = 1.959963984540054, k / trials
                centre = (p + z * z / (2 * trials)) / (1 + z * z / trials)
                half = z / (1 + z * z / trials) * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials ** 2))
                np.testing.assert_allclose([float(fixed["success_low"].sel(max_steps=horizon, row=r, col=c)),
                                            float(fixed["success_high"].sel(max_steps=horizon, row=r, col=c))],
                                           [max(0.0, centre - half), min(1.0, centre + half)], atol=1e-6)
    # a walker among re-drawn obstacles is never walled in for long; a fixed layout can wall it in
    redraw = ds["success"].sel(policy="random", max_steps=10).values
    assert np.nanmean(fixed["success"].sel(max_steps=10).values) < np.nanmean(redraw)


def _tiny_teleport():
    env = GridWorld(GridSpec(height=5, width=5, n_obstacles=4, motion="teleport"), name="Tiny5")
    return env, env.make_params(start=(0, 0), goal=(4, 4))


def test_learned_uses_the_test_phase_table_of_each_agent():
    """learned_by_seed[T, s, goal] is the exact greedy success of the averaged
    (table="mean") or last table of ``jq.train`` for that goal, T and seed."""
    env, params = _tiny_teleport()
    hp = jq.HParams(alpha=0.5, epsilon=0.2)
    key = jax.random.key(3)
    kwargs = dict(max_steps=(30,), num_seeds=2, num_episodes=12, num_trials=10, policies=("learned",),
                  monte_carlo=False)
    mean = jq.success_heatmap(env, params, hp, key, table="mean", **kwargs)
    final = jq.success_heatmap(env, params, hp, key, table="final", **kwargs)
    goals, _ = goal_cells(env, params)

    def exact_both(goal, seed):
        p = params.replace(goal=goal)
        out = jq.train(env, p, hp.replace(max_steps=30), jq.seed_key(jax.random.fold_in(key, 0), seed), 12)
        model = planning.cell_model(env, p)
        return tuple(planning.success_probability_policy(model, planning.greedy_policy_matrix(q), 30)[0]
                     for q in (out.q_mean, out.q))

    grid = jax.jit(jax.vmap(jax.vmap(exact_both, in_axes=(None, 0)), in_axes=(0, None)))
    by_mean, by_final = (np.asarray(x) for x in grid(jnp.asarray(goals), jnp.arange(2)))  # [G, seed]
    for ds, expected in ((mean, by_mean), (final, by_final)):
        got = ds["learned_by_seed"].sel(max_steps=30).values[:, goals[:, 0], goals[:, 1]].T
        np.testing.assert_allclose(got, expected, atol=1e-5)
    assert np.abs(by_mean - by_final).max() > 0.05  # the two tables differ: the test can tell them apart


def test_budget_axis_equals_separate_budgets():
    """num_episodes=[3, 8]: one training run, the table recorded after 3 and 8
    episodes; each budget equals a heatmap trained for that many episodes."""
    env, params = _tiny_teleport()
    kwargs = dict(max_steps=(25,), num_seeds=2, num_trials=10, policies=("learned", "optimal"), monte_carlo=False)
    both = jq.success_heatmap(env, params, num_episodes=[3, 8], **kwargs)
    assert both["success"].dims == ("policy", "num_episodes", "max_steps", "row", "col")
    assert list(both["num_episodes"].values) == [3, 8]
    assert both["learned_by_seed"].dims == ("num_episodes", "max_steps", "seed", "row", "col")
    for e in (3, 8):
        alone = jq.success_heatmap(env, params, num_episodes=e, **kwargs)
        a = both["learned_by_seed"].sel(num_episodes=e).values
        b = alone["learned_by_seed"].values
        ok = np.isfinite(b)
        assert np.mean(np.isclose(a[ok], b[ok], atol=1e-5)) >= 0.99
        np.testing.assert_allclose(both["success"].sel(policy="optimal", num_episodes=e).values,
                                   alone["success"].sel(policy="optimal").values)
