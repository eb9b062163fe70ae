"""make / registered: ids, overrides, errors."""

import numpy as np
import pytest

import jaxqnav as jq
from jaxqnav.envs import diagonal_step_reward
from jaxqnav.envs.maps import STATIC_20X20, parse_ascii_map


def test_registered_ids():
    ids = jq.registered()
    assert {"TeleportGrid-10x10", "StaticGrid-20x20", "WanderGrid-10x10"} <= set(ids)
    assert all(isinstance(v, str) and v for v in ids.values())


def test_teleport_defaults_seed003():
    env, params = jq.make("TeleportGrid-10x10")
    s = env.spec
    assert (s.height, s.width, s.n_obstacles, s.connectivity, s.motion) == (10, 10, 20, 4, "teleport")
    assert tuple(np.asarray(params.start)) == (0, 0) and tuple(np.asarray(params.goal)) == (9, 9)
    assert env.num_states == 100 and env.num_actions == 4
    assert env.name == "TeleportGrid-10x10"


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
    with pytest.raises(ValueError, match="unknown env id 'Grid'.*TeleportGrid-10x10"):
        jq.make("Grid")


def test_unknown_override():
    with pytest.raises(ValueError, match="unknown override.*'speed'"):
        jq.make("TeleportGrid-10x10", speed=2)


def test_mismatched_connectivity_is_rejected():
    with pytest.raises(ValueError, match="connectivity: must be 4 or 8"):
        jq.make("StaticGrid-20x20", connectivity=6)
