"""Every experiment script runs at toy size (--quick)."""

import importlib.util
import os


EXPERIMENTS = os.path.join(os.path.dirname(__file__), "..", "experiments")


def _load(name):
    spec = importlib.util.spec_from_file_location(name, os.path.join(EXPERIMENTS, f"{name}.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_benchmark_throughput_quick(capsys):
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
    assert _load("seed002_shortest_path").main(["--quick", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "exact shortest path: 29.5563" in out
    assert (tmp_path / "seed002.nc").exists() and (tmp_path / "seed002_curves.png").exists()


def test_seed000_quick(tmp_path, capsys):
    import xarray as xr

    assert _load("seed000_point_robot").main(["--quick", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "30 circles, fixed layout: collision-free path by cycle 237" in out
    assert "30 circles, random per seed layout" in out
    ds = xr.load_dataset(tmp_path / "seed000.nc")
    assert ds["first_clean_cycle"].dims == ("obstacles", "layout", "seed")
    for name in ("paths", "first_cycle", "curves"):
        assert (tmp_path / f"seed000_{name}.png").exists()


def test_seed001_quick(tmp_path, capsys):
    assert _load("seed001_lidar_exploration").main(["--quick", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "boltzmann: last epochs" in out and "alpha=0.1" in out and "gamma=0.9" in out
    for name in ("seed001.nc", "seed001_exploration.png", "seed001_alpha_gamma.png", "seed001_qtable.png"):
        assert (tmp_path / name).exists()


def test_seed003_quick(tmp_path, capsys):
    import xarray as xr

    assert _load("seed003_dynamic_obstacles").main(["--quick", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    for t in (100, 200, 500, 1000):
        assert f"heatmap T={t}: random" in out
    assert "alpha: 0.01:" in out and "(opt " in out and "averaged" in out and "optimal P*_100 = " in out
    hm = xr.load_dataset(tmp_path / "seed003_heatmap.nc")
    assert list(hm["policy"].values) == ["random", "learned", "optimal"]
    assert list(hm["max_steps"].values) == [100, 200, 500, 1000]
    sw = xr.load_dataset(tmp_path / "seed003_sweep.nc")
    assert sw["success"].dims == ("alpha", "gamma", "epsilon", "seed", "episode")
    qt = xr.load_dataset(tmp_path / "seed003_qtables.nc")
    assert {"exact_q", "exact_q_mean", "mc_q", "mc_q_mean"} <= set(qt.data_vars)
    for name in ("heatmaps", "sensitivity", "param_heatmaps", "learning_curves", "qtables", "rollout"):
        assert (tmp_path / f"seed003_{name}.png").exists()
    assert not any(p.name.startswith(".tmp-") for p in tmp_path.iterdir())


def test_seed004_quick(tmp_path, capsys):
    import xarray as xr

    assert _load("seed004_street_graph").main(["--quick", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "fixed goal 49: shortest path 11 streets" in out and "VI re-init" in out
    ds = xr.load_dataset(tmp_path / "seed004.nc")
    assert ds["steps"].dims == ("method", "task", "seed", "iteration")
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
