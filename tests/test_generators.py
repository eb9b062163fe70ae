"""Random worlds in JAX: obstacle fields with a path, perfect mazes, one map per seed in a sweep."""

import jax
import numpy as np
import pytest

import jaxqnav as jq
from jaxqnav.envs import generators
from jaxqnav.envs.maps import reachable, reachable_cells


def test_obstacle_fields_have_a_path_and_the_density(tmp_path):
    keys = jax.random.split(jax.random.key(0), 200)
    out = jax.jit(jax.vmap(lambda k: generators.obstacle_field(k, 8, 8, 0.25)))(keys)
    maps, attempts = np.asarray(out.obstacle_map), np.asarray(out.attempts)
    assert maps.shape == (200, 8, 8) and maps.dtype == bool
    assert all(reachable(m, (0, 0), (7, 7), 4) for m in maps)  # NumPy BFS, independent of the JAX flood fill
    assert not maps[:, 0, 0].any() and not maps[:, 7, 7].any()
    assert (attempts <= 64).all() and len({m.tobytes() for m in maps}) == 200
    # density of the other cells: below 0.25 (conditioning on a path removes walls), but close
    inner = maps.reshape(200, -1)[:, 1:-1].mean()
    assert 0.17 < inner < 0.25


def test_dense_fields_fall_back_to_a_carved_path():
    keys = jax.random.split(jax.random.key(1), 20)
    out = jax.jit(jax.vmap(lambda k: generators.obstacle_field(k, 6, 7, 0.95, start=(5, 0), goal=(0, 6),
                                                              max_tries=3)))(keys)
    assert (np.asarray(out.attempts) == 4).all()
    assert all(reachable(m, (5, 0), (0, 6), 4) for m in np.asarray(out.obstacle_map))


def test_flood_fill_matches_numpy_bfs():
    maps = np.asarray(jax.random.bernoulli(jax.random.key(2), 0.4, (30, 7, 9)))
    for conn in (4, 8):
        got = np.asarray(jax.vmap(lambda m: generators.reachable_mask(m, (3, 4), conn))(maps))
        for m, g in zip(maps, got):
            np.testing.assert_array_equal(g, reachable_cells(m, (3, 4), conn))


@pytest.mark.parametrize("method", generators.MAZE_METHODS)
@pytest.mark.parametrize("size", [(9, 11), (8, 6)])
def test_mazes_are_perfect(method, size):
    h, w = size
    keys = jax.random.split(jax.random.key(3), 16)
    mazes = np.asarray(jax.jit(jax.vmap(lambda k: generators.perfect_maze(k, h, w, method)))(keys))
    rows, cols = (h + 1) // 2, (w + 1) // 2
    for m in mazes:
        cells = [(2 * i, 2 * j) for i in range(rows) for j in range(cols)]
        assert not any(m[c] for c in cells)
        # a spanning tree: every maze cell connected and exactly cells - 1 passages
        assert reachable_cells(m, (0, 0), 4).sum() == (~m).sum() == len(cells) + len(cells) - 1
        start, goal = generators.maze_corners(h, w)
        assert reachable(m, start, goal, 4)
    assert len({m.tobytes() for m in mazes}) == 16


def test_generator_bad_input():
    key = jax.random.key(0)
    for density in (1.0, -0.1, 1.5):
        with pytest.raises(ValueError, match=r"density: must be a number in \[0, 1\)"):
            generators.obstacle_field(key, 5, 5, density)
    with pytest.raises(ValueError, match="a maze needs a grid of at least 3 x 3 cells"):
        generators.perfect_maze(key, 2, 9)
    with pytest.raises(ValueError, match="method: must be one of"):
        generators.perfect_maze(key, 5, 5, "dfs")
    with pytest.raises(ValueError, match="goal: row 5, col 0 is off the 5 x 5 grid"):
        generators.obstacle_field(key, 5, 5, 0.2, goal=(5, 0))


def test_sweep_with_one_map_per_seed(tmp_path):
    keys = jax.random.split(jax.random.key(4), 3)
    maps = np.asarray(jax.vmap(lambda k: generators.obstacle_field(k, 6, 6, 0.3).obstacle_map)(keys))
    env, params = jq.make("Grid", map="S.....\n......\n......\n......\n......\n.....G")
    hp = jq.HParams(alpha=0.5, gamma=0.95, epsilon=0.1, max_steps=40)
    ds = jq.sweep(env, params, {"alpha": [0.1, 0.5]}, num_seeds=3, num_episodes=30, hp=hp,
                  per_seed_params={"obstacle_map": maps}, out=tmp_path / "run")
    np.testing.assert_array_equal(ds["obstacle_map"].values, maps)
    assert ds["obstacle_map"].dims == ("seed", "row", "col")
    for alpha, seed in ((0.5, 1),):
        alone = jq.train(env, params.replace(obstacle_map=maps[seed]), hp.replace(alpha=alpha),
                         jq.seed_key(jax.random.key(0), seed), num_episodes=30)
        np.testing.assert_array_equal(ds["length"].sel(alpha=alpha, seed=seed).values,
                                      np.asarray(alone.metrics["length"]))
    assert jq.load(tmp_path / "run")["obstacle_map"].shape == (3, 6, 6)
    # a different set of maps is a different sweep: the folder is refused
    with pytest.raises(ValueError, match="holds a different sweep .*per_seed_params"):
        jq.sweep(env, params, {"alpha": [0.1, 0.5]}, num_seeds=3, num_episodes=30, hp=hp,
                 per_seed_params={"obstacle_map": maps[::-1]}, out=tmp_path / "run")


def test_per_seed_params_bad_input():
    env, params = jq.make("Grid", map="S..\n...\n..G")
    blocked = np.zeros((2, 3, 3), bool)
    blocked[1, 1, :] = blocked[1, :, 1] = True
    blocked[1, 2, 1] = False
    blocked[1, 1, 2], blocked[1, 0, 1] = True, True
    cases = [({"speed": np.zeros(2)}, "unknown field 'speed'"),
             ({"obstacle_map": np.zeros((3, 3, 3), bool)}, r"expected shape \[2, 3, 3\]"),
             ({"obstacle_map": blocked}, "seed 1: goal: row 2, col 2 is unreachable"),
             ({"reward_step": np.zeros(2)}, "is also a grid key")]
    for per_seed, message in cases:
        with pytest.raises(ValueError, match=message):
            jq.sweep(env, params, {"reward_step": [-0.01]}, num_seeds=2, num_episodes=2, per_seed_params=per_seed)
