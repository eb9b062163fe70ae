"""make / registered: ids, overrides, errors."""

import re

import numpy as np
import pytest

import jaxqnav as jq
from jaxqnav.envs import diagonal_step_reward
from jaxqnav.envs.maps import STATIC_20X20, parse_ascii_map


def test_registered_ids():
    ids = jq.registered()
    assert {"TeleportGrid-10x10-v0", "StaticGrid-20x20-v0", "WanderGrid-10x10-v0"} <= set(ids)
    assert all(isinstance(v, str) and v for v in ids.values())


def test_every_id_has_a_version_and_its_unversioned_alias():
    ids = jq.registered()
    assert all(re.fullmatch(r".+-v\d+", i) for i in ids), sorted(ids)
    assert jq.envs.registry.aliases()["TeleportGrid-10x10"] == "TeleportGrid-10x10-v0"
    assert jq.envs.registry.resolve("Grid") == "Grid-v0"
    a, pa = jq.make("StaticGrid-20x20")
    b, pb = jq.make("StaticGrid-20x20-v0")
    assert a == b and np.array_equal(np.asarray(pa.obstacle_map), np.asarray(pb.obstacle_map))
    with pytest.raises(ValueError, match="unknown env id 'StaticGrid-20x20-v9'"):
        jq.make("StaticGrid-20x20-v9")


def test_register_needs_a_version_and_the_newest_is_the_alias():
    from jaxqnav.envs import GridWorld, registry

    spec = dict(height=4, width=4, n_obstacles=0, connectivity=4, motion="static")
    corners = lambda s: {"start": (0, 0), "goal": (3, 3)}  # noqa: E731
    with pytest.raises(ValueError, match="env_id: 'Tiny' has no version; register it as 'Tiny-v0'"):
        registry.register("Tiny", GridWorld, spec, corners, "a 4x4 room")
    with pytest.raises(ValueError, match="has no class attribute 'spec_class'"):
        registry.register("Tiny-v0", object, spec, corners, "a 4x4 room")
    try:
        registry.register("Tiny-v0", GridWorld, spec, corners, "a 4x4 room")
        registry.register("Tiny-v1", GridWorld, {**spec, "connectivity": 8}, corners, "a 4x4 room, 8 moves")
        env, _ = jq.make("Tiny")
        assert env.name == "Tiny-v1" and env.num_actions == 8
        assert jq.make("Tiny-v0")[0].num_actions == 4
    finally:
        registry._REGISTRY.pop("Tiny-v0", None)
        registry._REGISTRY.pop("Tiny-v1", None)


def test_teleport_defaults_seed003():
    env, params = jq.make("TeleportGrid-10x10")
    s = env.spec
    assert (s.height, s.width, s.n_obstacles, s.connectivity, s.motion) == (10, 10, 20, 4, "teleport")
    assert tuple(np.asarray(params.start)) == (0, 0) and tuple(np.asarray(params.goal)) == (9, 9)
    assert env.num_states == 100 and env.num_actions == 4
    assert env.name == "TeleportGrid-10x10-v0"


def test_static_defaults_seed002():
    env, params = jq.make("StaticGrid-20x20")
    assert env.spec.connectivity == 8 and env.num_actions == 8
    assert tuple(np.asarray(params.start)) == (0, 1) and tuple(np.asarray(params.goal)) == (18, 19)
    assert np.array_equal(np.asarray(params.obstacle_map), parse_ascii_map(STATIC_20X20))
    assert np.isnan(float(params.reward_diagonal_step))  # not set: derived where it is used
    assert float(diagonal_step_reward(params)) == pytest.approx(np.sqrt(2) * float(params.reward_step))


def test_derived_diagonal_reward_follows_reward_step_unless_set():
    _, params = jq.make("StaticGrid-20x20", reward_step=-0.05)
    assert float(diagonal_step_reward(params)) == pytest.approx(-0.05 * np.sqrt(2))
    # a swept reward_step (params.replace, as a sweep does) moves it too
    assert float(diagonal_step_reward(params.replace(reward_step=np.float32(-1.0)))) == pytest.approx(-np.sqrt(2))
    _, params = jq.make("StaticGrid-20x20", reward_step=-0.05, reward_diagonal_step=-0.3)
    assert float(diagonal_step_reward(params)) == pytest.approx(-0.3)
    assert float(diagonal_step_reward(params.replace(reward_step=np.float32(-1.0)))) == pytest.approx(-0.3)


def test_overrides_spec_and_params():
    env, params = jq.make("TeleportGrid-10x10", n_obstacles=30, goal=(4, 7), reward_step=-0.05)
    assert env.spec.n_obstacles == 30
    assert tuple(np.asarray(params.goal)) == (4, 7)
    assert float(params.reward_step) == pytest.approx(-0.05)
    env, params = jq.make("TeleportGrid-10x10", height=6, width=8)
    assert tuple(np.asarray(params.goal)) == (5, 7)  # goal follows the resized corner


def test_unknown_id_lists_valid_ones():
    with pytest.raises(ValueError, match="unknown env id 'Grids'.*TeleportGrid-10x10"):
        jq.make("Grids")
    env, params = jq.make("Grid")  # without a map: an open 10 x 10 room, corner to corner
    assert (env.spec.height, env.spec.width, env.spec.motion) == (10, 10, "static")
    assert tuple(np.asarray(params.goal)) == (9, 9) and not np.asarray(params.obstacle_map).any()


def test_unknown_override():
    with pytest.raises(ValueError, match="unknown override.*'speed'"):
        jq.make("TeleportGrid-10x10", speed=2)


def test_mismatched_connectivity_is_rejected():
    with pytest.raises(ValueError, match="connectivity: must be 4 or 8"):
        jq.make("StaticGrid-20x20", connectivity=6)


# ------------------------------------------------------------- your own grid
FLOOR = """
S..#....
.#.#.o..
.#...#.G
"""


def test_make_grid_from_text_and_file(tmp_path):
    env, params = jq.make("Grid", map=FLOOR.replace("o", "."))
    assert env.spec.motion == "static" and (env.spec.height, env.spec.width) == (3, 8)
    assert env.name == "Grid-v0" and tuple(np.asarray(params.goal)) == (2, 7)
    path = tmp_path / "floor.txt"
    path.write_text(FLOOR)
    env, params = jq.make("Grid", map=str(path), connectivity=8)
    assert env.spec.motion == "wander" and env.spec.n_obstacles == 1 and env.spec.walls
    assert env.spec.connectivity == 8
    assert np.asarray(params.obstacle_start).tolist() == [[1, 5]]
    env, params = jq.make("Grid", map=FLOOR.replace("o", "."), motion="teleport", n_obstacles=3, goal=(0, 7),
                          reward_step=-0.05)
    assert env.spec.walls and tuple(np.asarray(params.goal)) == (0, 7) and np.isclose(float(params.reward_step), -0.05)
    assert "Grid-v0" in jq.registered()


@pytest.mark.parametrize("overrides, message", [
    (dict(map="S.#\n.#G"), r"goal: row 1, col 2 is unreachable from start row 0, col 0"),
    (dict(map="S.\n.G", motion="teleport"), "n_obstacles: required for motion='teleport'"),
    (dict(map="So\n.G", motion="teleport", n_obstacles=1), r"map: 'o' at row 0, col 1 .* needs motion='wander'"),
    (dict(map="So\n.G", n_obstacles=2), "n_obstacles: the map marks 1 'o' cells"),
    (dict(map="S.\n.G", height=4), "height: the map has 2 rows, got height=4"),
    (dict(map="S.\n.G", obstacle_map=np.zeros((2, 2), bool)), "obstacle_map: give the walls either"),
    (dict(map="S.\n.G", speed=4), r"unknown override\(s\) \['speed'\] for Grid"),
    (dict(map="..\n.G"), "map: no start cell 'S'"),
])
def test_make_grid_bad_input(overrides, message):
    with pytest.raises(ValueError, match=message):
        jq.make("Grid", **overrides)


def test_make_grid_rebuilds_from_stored_fields():
    # a sweep stores the spec and params fields: jq.make("Grid", **spec, **params) rebuilds the same world
    import dataclasses

    env, params = jq.make("Grid", map=FLOOR)
    spec = dataclasses.asdict(env.spec)
    values = {f.name: np.asarray(getattr(params, f.name)) for f in dataclasses.fields(params)}
    again, params2 = jq.make("Grid", **spec, **values)
    assert again == env
    for f in dataclasses.fields(params):
        np.testing.assert_array_equal(np.asarray(getattr(params2, f.name)), values[f.name])


def test_make_grid_start_goal_override_a_map_without_them():
    env, params = jq.make("Grid", map="...\n.#.\n...", start=(0, 0), goal=(2, 2))
    assert tuple(np.asarray(params.start)) == (0, 0) and env.spec.height == 3
