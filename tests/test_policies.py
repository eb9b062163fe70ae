"""jaxqnav.policies and jaxqnav.selection: greedy policies of a sweep's tables, exported and
run elsewhere."""

import json
import os
import subprocess
import sys

import jax
import numpy as np
import pytest
import xarray as xr

import jaxqnav as jq
from jaxqnav.policies import export_policies, load_policies
from jaxqnav.selection import parse_selection, select


def _tiny_sweep(keep_q=True):
    env, params = jq.make("TeleportGrid-10x10")
    return jq.sweep(env, params, grid={"alpha": [0.1, 0.5], "epsilon": [0.1]}, num_seeds=3, num_episodes=30,
                    hp=jq.HParams(gamma=0.95, max_steps=30), keep_q=keep_q, progress=False)


@pytest.fixture(scope="module")
def swept():
    return _tiny_sweep()


def test_greedy_policy_by_hand():
    q = np.array([[[1.0, 3.0, 3.0, 0.0], [0.0, 0.0, 0.0, 0.0], [-1.0, -2.0, -0.5, -3.0]]], np.float32)
    ds = xr.Dataset({"q_mean": (("seed", "state", "action"), q), "q": (("seed", "state", "action"), q)},
                    coords={"action": ["up", "down", "left", "right"]})
    pol = jq.greedy_policy(ds)
    assert pol["policy"].values.tolist() == [[1, 0, 2]]
    np.testing.assert_array_equal(pol["probabilities"].values[0],
                                  [[0, 0.5, 0.5, 0], [0.25, 0.25, 0.25, 0.25], [0, 0, 1, 0]])
    assert list(pol["action"].values) == ["up", "down", "left", "right"]


def test_greedy_policy_reads_the_chosen_table(swept):
    for table, name in (("mean", "q_mean"), ("final", "q")):
        pol = jq.greedy_policy(swept, table)
        q = swept[name].values
        assert pol["policy"].dims == swept[name].dims[:-1]
        np.testing.assert_array_equal(np.take_along_axis(q, pol["policy"].values[..., None], -1)[..., 0],
                                      q.max(axis=-1))


@pytest.mark.parametrize("fmt", ["npz", "json"])
def test_export_round_trips(swept, tmp_path, fmt):
    path = export_policies(swept, str(tmp_path / f"p.{fmt}"), selection={"alpha": "0.5"})
    got = load_policies(path)
    cell = swept.sel(alpha=0.5)
    np.testing.assert_array_equal(got["q_mean"], cell["q_mean"].values)
    np.testing.assert_array_equal(got["q"], cell["q"].values)
    np.testing.assert_array_equal(got["policy_mean"], jq.greedy_policy(cell)["policy"].values)
    meta = got["meta"]
    assert meta["dims"]["q_mean"] == list(cell["q_mean"].dims) and "alpha" not in meta["dims"]["q_mean"]
    assert meta["coords"]["action"] == ["up", "down", "left", "right"] and meta["selection"] == {"alpha": "0.5"}
    env, params = jq.make_from({k: meta[k] for k in ("env", "env_spec", "env_params")})
    assert env.name == "TeleportGrid-10x10-v0"


def test_an_exported_policy_in_gymnasium_succeeds_as_the_test_phase_says(tmp_path):
    """The sweep's test phase gives each agent's exact probability of reaching the goal within T
    with its averaged table's greedy policy (ties uniform); the exported policy, sampled through
    to_gymnasium for many episodes, succeeds as often (within sampling noise). On slippery
    FrozenLake the probabilities are far from 0 and 1, so a wrong table, state order or tie rule
    shows."""
    gym = pytest.importorskip("jaxqnav.gym")
    env, params = jq.envs.frozen_lake(slippery=True)
    ds = jq.sweep(env, params, grid={"alpha": [0.1, 0.5]}, num_seeds=4, num_episodes=300,
                  hp=jq.HParams(gamma=0.95, epsilon=0.1, max_steps=100), keep_q=True, progress=False)
    assert ds["greedy_success_mean"].attrs["method"].startswith("exact")
    path = export_policies(ds, str(tmp_path / "p.json"), selection={"alpha": "0.5"})
    got = load_policies(path)
    probs = got["policy_probabilities_mean"].reshape(-1, env.num_states, env.num_actions)
    expected = ds["greedy_success_mean"].sel(alpha=0.5).values.reshape(-1)
    assert 0.2 < expected.min() and expected.max() < 0.8  # far from 0 and 1
    g = gym.to_gymnasium(env, params, max_steps=100)
    rng = np.random.default_rng(0)
    episodes = 300
    wins = np.zeros(len(probs))
    for i, p in enumerate(probs):
        obs, _ = g.reset(seed=1000 + i)
        for _ in range(episodes):
            while True:
                obs, _, term, trunc, info = g.step(int(rng.choice(env.num_actions, p=p[obs])))
                if term or trunc:
                    wins[i] += info["success"]
                    obs, _ = g.reset()
                    break
    rate = wins / episodes
    se = np.sqrt(expected * (1 - expected) / episodes)
    assert np.all(np.abs(rate - expected) < 4 * se), (rate, expected)


def test_selection_refuses_what_the_sweep_does_not_have(swept):
    assert parse_selection("alpha=0.1, epsilon=0.1") == {"alpha": "0.1", "epsilon": "0.1"}
    assert float(select(swept, {"alpha": 0.1})["alpha"]) == pytest.approx(0.1)
    with pytest.raises(ValueError, match=r"--select: 'beta' is not a dimension of the sweep \(its dimensions: "
                                         r"alpha, epsilon\)"):
        select(swept, {"beta": "0.1"})
    with pytest.raises(ValueError, match=r"--select: alpha=0.2 is not among its values \(0.1, 0.5\)"):
        select(swept, {"alpha": "0.2"})
    with pytest.raises(ValueError, match="'seed' is not a dimension"):
        select(swept, {"seed": "0"})
    for text in ("alpha", "alpha=", "=0.1", "alpha=0.1,alpha=0.5"):
        with pytest.raises(ValueError, match="--select"):
            parse_selection(text)


def test_no_tables_no_policies(tmp_path):
    ds = _tiny_sweep(keep_q=False)
    with pytest.raises(ValueError, match=r"kept no Q-tables .* keep_q=True \(jaxqnav sweep --keep-q\)"):
        jq.greedy_policy(ds)
    with pytest.raises(ValueError, match="kept no Q-tables"):
        export_policies(ds, str(tmp_path / "p.npz"))
    assert not os.listdir(tmp_path)
    with pytest.raises(ValueError, match="--format: 'csv' is not one of"):
        export_policies(_tiny_sweep(), str(tmp_path / "p.csv"))
    with pytest.raises(ValueError, match="table: 'best' is not one of"):
        jq.greedy_policy(_tiny_sweep(), "best")


@pytest.mark.slow
def test_cli_keep_q_export_and_its_refusals(tmp_path):
    out = tmp_path / "run"

    def cli(*args):
        return subprocess.run([sys.executable, "-m", "jaxqnav.cli", *args], capture_output=True, text=True,
                              timeout=600)

    r = cli("sweep", "--preset", "smoke", "--keep-q", "--out", str(out), "-q")
    assert r.returncode == 0, r.stderr
    ds = jq.load(str(out / "sweep.nc"))
    assert ds["q_mean"].dims[-2:] == ("state", "action")
    r = cli("export", str(out), "--select", "alpha=0.1", "--format", "json")
    assert r.returncode == 0, r.stderr
    data = json.loads((out / "policies.json").read_text())
    np.testing.assert_array_equal(np.asarray(data["arrays"]["q_mean"]), ds["q_mean"].sel(alpha=0.1).values)
    for args, message in ((("--select", "beta=1"), "'beta' is not a dimension"),
                          (("--select", "alpha=0.2"), "alpha=0.2 is not among its values"),
                          (("--select", "alpha"), "expected NAME=VALUE")):
        r = cli("export", str(out), *args, "--out", str(tmp_path / "x.npz"))
        assert r.returncode == 2 and message in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
        assert not (tmp_path / "x.npz").exists()
    plain = tmp_path / "plain"
    assert cli("sweep", "--preset", "smoke", "--out", str(plain), "-q").returncode == 0
    r = cli("export", str(plain))
    assert r.returncode == 2 and "--keep-q" in r.stderr
    r = cli("sweep", "--preset", "smoke", "--keep-q", "--out", str(tmp_path / "small"), "--memory-budget", "2K")
    assert r.returncode == 2 and "less than one agent needs" in r.stderr and not (tmp_path / "small").exists()
