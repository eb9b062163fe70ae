"""Every experiment script runs at toy size (--quick)."""

import importlib.util
import os

import numpy as np


EXPERIMENTS = os.path.join(os.path.dirname(__file__), "..", "experiments")


def _load(name):
    spec = importlib.util.spec_from_file_location(name, os.path.join(EXPERIMENTS, f"{name}.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_benchmark_throughput_quick(capsys):
    import pytest

    pytest.importorskip("numba", reason="the throughput benchmark's peer needs numba (pip install '.[bench]')")
    bench = _load("benchmark_throughput")
    assert bench.main(["--quick"]) == 0
    out = capsys.readouterr().out
    assert "command:" in out and "machine:" in out and "cores" in out
    assert "full: jaxqnav/peer" in out and "marginal: jaxqnav/peer" in out
    # distinct is compared once jaxqnav's Grid has obstacle_overlap, and said to be unchecked until then
    assert out.count(": agree") == 3 or (out.count(": agree") == 2 and "distinct: NOT COMPARED" in out)
    for part in ("jq.sweep vs the numba peer", "larger worlds", "PointRobot-Goal-30", "limit M/s", "bound/Q"):
        assert part in out
    # the same-work check can fail: a full-mode peer with 40 obstacles instead of 20 is caught
    assert bench.main(["--quick", "--parts", "curves", "--broken-peer"]) == 1
    out = capsys.readouterr().out
    assert "DISAGREE" in out.split("full: jaxqnav/peer", 1)[1].splitlines()[0]
    assert bench.main(["--parts", "curves,nope"]) == 2
    assert "--parts: unknown part 'nope'" in capsys.readouterr().err


def test_benchmark_sweep_scale_quick(capsys):
    assert _load("benchmark_sweep_scale").main(["--quick"]) == 0
    out = capsys.readouterr().out
    assert "peak RSS of the process tree" in out and "resumed result bit-identical: True" in out


def test_seed002_quick(tmp_path, capsys):
    import xarray as xr

    assert _load("seed002_shortest_path").main(["--quick", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "exact shortest path: 29.5563" in out and "without corner cutting 31.8995" in out
    assert "paper: b = gamma" in out and "paper: b = epsilon" in out and "variant" in out
    ds = xr.load_dataset(tmp_path / "seed002.nc")
    assert ds["greedy_path_optimal"].dims == ("setting", "seed", "episode")
    for name in ("curves", "path"):
        assert (tmp_path / f"seed002_{name}.png").exists()


def test_seed000_quick(tmp_path, capsys):
    import xarray as xr

    assert _load("seed000_point_robot").main(["--quick", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "paper protocol" in out and "variant" in out and "that reach the target without a collision" in out
    for layout in ("registered", "old registered (corridor)", "random", "random, blocked"):
        assert f"circles, {layout} layout" in out
    ds = xr.load_dataset(tmp_path / "seed000.nc")
    assert ds["success"].dims == ("obstacles", "protocol", "layout", "seed", "episode")
    assert ds["first_clean_cycle"].dims == ("obstacles", "protocol", "layout", "seed")
    assert list(ds["protocol"].values) == ["paper", "variant"]
    for name in ("paths", "late", "curves"):
        assert (tmp_path / f"seed000_{name}.png").exists()


def test_seed000_causes_quick(capsys):
    assert _load("seed000_point_robot").main(["--quick", "--causes-only"]) == 0
    out = capsys.readouterr().out
    assert "candidate causes of standing still" in out
    for label in ("previous default", "reward_step -0.1", "temperature floor 0.2", "chosen: alpha 0.1"):
        assert label in out


def test_seed001_quick(tmp_path, capsys):
    import xarray as xr

    assert _load("seed001_lidar_exploration").main(["--quick", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "paper protocol (r2_sign -1)" in out and "variant (r2_sign +1)" in out
    for label in ("softmax, alpha 0.3", "epsilon decaying, alpha 0.5", "epsilon 0.1, alpha 0.3",
                  "softmax, gamma 0.7", "extended (", "why softmax circles", "Q(free) ="):
        assert label in out
    ds = xr.load_dataset(tmp_path / "seed001.nc")
    assert ds["strategy_length"].dims == ("strategy", "alpha", "r2_sign", "seed", "episode")
    for name in ("seed001.nc", "seed001_exploration.png", "seed001_alpha_gamma.png", "seed001_final.png",
                 "seed001_qtable.png"):
        assert (tmp_path / name).exists()


def test_seed003_quick(tmp_path, capsys):
    import xarray as xr

    assert _load("seed003_dynamic_obstacles").main(["--quick", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    for t in (100, 200, 500, 1000):
        assert f"heatmap T={t}: random_fixed" in out
    assert "alpha: 0.01:" in out and "(limit " in out and "bound " in out and "test " in out
    assert "averaged" in out and "optimal P*_100 = " in out and "the paper's regime" in out
    assert "obstacle_overlap=True" in out and "tested on the last table" in out
    assert "optimum" not in out
    hm = xr.load_dataset(tmp_path / "seed003_heatmap.nc")
    assert list(hm["policy"].values) == ["random_fixed", "random", "learned", "optimal"]
    assert list(hm["max_steps"].values) == [100, 200, 500, 1000]
    assert list(hm["num_episodes"].values) == [2, 10] and hm.attrs["table"] == "mean"
    assert xr.load_dataset(tmp_path / "seed003_heatmap_final.nc").attrs["table"] == "final"
    assert "obstacle_overlap': True" in xr.load_dataset(tmp_path / "seed003_heatmap_overlap.nc").attrs["env_spec"]
    sw = xr.load_dataset(tmp_path / "seed003_sweep.nc")
    assert sw["success"].dims == ("alpha", "gamma", "epsilon", "seed", "episode")
    assert sw["greedy_success_mean"].dims == ("alpha", "gamma", "epsilon", "seed")
    assert {"epsilon_greedy_on_q_star_epsilon", "best_epsilon_greedy_epsilon"} <= set(sw.data_vars)
    assert np.all(sw["best_epsilon_greedy_epsilon"].values >= sw["epsilon_greedy_on_q_star_epsilon"].values - 1e-6)
    qt = xr.load_dataset(tmp_path / "seed003_qtables.nc")
    assert {"exact_q", "exact_q_mean", "mc_q", "mc_q_mean"} <= set(qt.data_vars)
    for name in ("heatmaps", "heatmaps_budget2", "budget", "sensitivity", "param_heatmaps", "param_heatmaps_test",
                 "learning_curves", "qtables", "rollout"):
        assert (tmp_path / f"seed003_{name}.png").exists()
    assert not any(p.name.startswith(".tmp-") for p in tmp_path.iterdir())


def test_seed004_quick(tmp_path, capsys):
    import xarray as xr

    assert _load("seed004_street_graph").main(["--quick", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "fixed goal 49: shortest path 11 streets" in out and "VI re-init" in out
    for test in ("Test 1", "Test 4", "Test 5", "Test 6"):
        assert f"  {test} (" in out
    assert "== paper reward +1/-1/0 ==" in out and "== -1 per street for both (variant) ==" in out
    ds = xr.load_dataset(tmp_path / "seed004.nc")
    assert ds["steps"].dims == ("method", "reward", "heading_error", "task", "seed", "iteration")
    assert (ds["steps"] >= ds["shortest_streets"]).all()
    for name in ("fixed", "moving", "map"):
        assert (tmp_path / f"seed004_{name}.png").exists()


def test_make_docs_figures_quick(tmp_path, capsys):
    assert _load("make_docs_figures").main(["--quick", "--out", str(tmp_path)]) == 0
    for name in ("heatmap.png", "learning_curves.png", "grid_path.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_random_worlds_quick(tmp_path, capsys):
    assert _load("random_worlds").main(["--quick", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "field alpha 0.5" in out and "maze  alpha 0.5" in out and "optimal" in out
    assert (tmp_path / "random_worlds.nc").exists() and (tmp_path / "random_worlds.png").exists()
def test_rng_battery_quick(capsys):
    """The battery passes hash32's streams and fails a bare Weyl sequence (it can fail)."""
    battery = _load("rng_battery")
    assert battery.main(["--quick"]) == 0
    out = capsys.readouterr().out
    assert "10 of 10 p-values in" in out and "as the trainer derives them" in out
    assert battery.main(["--quick", "--broken"]) == 1
    assert "<- outside" in capsys.readouterr().out
