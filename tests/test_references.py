"""jaxqnav.references: the exact references of a configuration, checked
against the planners called directly, and their cache."""

import json

import numpy as np
import pytest

import jaxqnav as jq
from jaxqnav import planning
from jaxqnav.references import ReferenceCache, exact_references, figure_references


def test_references_are_the_planners_values_for_the_configuration(teleport):
    env, params = teleport
    refs = exact_references(env, params, {"epsilon": 0.3, "max_steps": 40, "gamma": 0.9,
                                          "reward_step": np.float32(-0.05)})
    p = params.replace(reward_step=np.float32(-0.05))
    limit = planning.epsilon_greedy_on_q_star(env, p, 0.9, 0.3, 40)
    assert refs.limit == pytest.approx(tuple(limit))
    assert refs.bound == pytest.approx(planning.best_epsilon_greedy_success(env, p, 0.3, 40))
    assert refs.bound >= refs.limit[0] - 1e-6  # a bound on every epsilon-greedy learner, the limit included
    # none where they do not apply; no bound with track memory
    assert exact_references(env, params, {"exploration": "boltzmann"}) is None
    assert exact_references(env, params, {"epsilon_schedule": "linear"}) is None
    assert exact_references(*jq.make("WanderGrid-10x10"), {}) is None
    assert exact_references(env, params, {"track_memory": "avoid_revisits"}).bound is None


def test_the_cache_keeps_values_per_sweep_and_version(teleport, tmp_path):
    env, params = teleport
    path = str(tmp_path / "optima.json")
    cache = ReferenceCache(env, params, path, "digest-a")
    first = cache({"epsilon": 0.2})
    cache.set_report(["a line"])
    cache.save()
    stored = json.loads(open(path).read())
    assert stored["config_digest"] == "digest-a" and stored["report"] == ["a line"]
    # read back without the env: from the file alone
    again = ReferenceCache(None, None, path, "digest-a")
    read = again({"epsilon": 0.2})
    assert read.limit == pytest.approx(first.limit) and read.bound == pytest.approx(first.bound)
    assert again.report == ["a line"]
    # another sweep's cache is not used
    other = ReferenceCache(None, None, path, "digest-b")
    assert other({"epsilon": 0.2}) is None and other.report is None
    ds = jq.sweep(env, params, grid={"epsilon": [0.1, 0.2]}, num_seeds=1, num_episodes=2, greedy_success=False)
    fig = figure_references(ds, "epsilon", {}, cache)
    assert fig["bound"][0.2] == pytest.approx(first.bound) and set(fig["success"]) == {0.1, 0.2}
    assert figure_references(ds, "epsilon", {}, None) == {"success": None, "length": None, "bound": None}
