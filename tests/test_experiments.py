"""Every experiment script runs at toy size (--quick)."""

import importlib.util
import os

import math

import numpy as np
import pytest
import jax.numpy as jnp

# every test here runs a script or a notebook end to end
pytestmark = pytest.mark.slow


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
    for part in ("jq.sweep vs the numba peer", "larger worlds", "PointRobot-Goal-30", "limit M/s", "bound/Q",
                 "kernel limit M/s", "k-share"):
        assert part in out
    # the same-work check can fail: a full-mode peer with 40 obstacles instead of 20 is caught
    assert bench.main(["--quick", "--parts", "curves", "--broken-peer"]) == 1
    out = capsys.readouterr().out
    assert "DISAGREE" in out.split("full: jaxqnav/peer", 1)[1].splitlines()[0]
    assert bench.main(["--parts", "curves,nope"]) == 2
    assert "--parts: unknown part 'nope'" in capsys.readouterr().err


_PROFILE_HLO = """HloModule jit_per_device, is_scheduled=true

FileNames
1 "/x/jaxqnav/rng.py"
2 "/x/jaxqnav/envs/grid.py"

FunctionNames
1 "mix32"
2 "GridWorld._targets"

FileLocations
1 {file_name_id=1 function_name_id=1 line=10 end_line=10 column=0 end_column=0}
2 {file_name_id=2 function_name_id=2 line=20 end_line=20 column=0 end_column=0}

StackFrames
1 {file_location_id=1 parent_frame_id=1}
2 {file_location_id=2 parent_frame_id=1}

%fused_computation (param_0: u32[4]) -> u32[4] {
  %param_0 = u32[4]{0} parameter(0)
  %multiply.1 = u32[4]{0} multiply(%param_0, %param_0), metadata={op_name="a" stack_frame_id=1}
  %xor.1 = u32[4]{0} xor(%multiply.1, %param_0), metadata={op_name="a" stack_frame_id=1}
  ROOT %add.1 = u32[4]{0} add(%xor.1, %param_0), metadata={op_name="a" stack_frame_id=2}
}

%body (p: (u32[4])) -> (u32[4]) {
  %p = (u32[4]{0}) parameter(0)
  %gte = u32[4]{0} get-tuple-element(%p), index=0
  %mix_fusion = u32[4]{0} fusion(%gte), kind=kLoop, calls=%fused_computation, metadata={op_name="a" stack_frame_id=1}
  %copy.1 = u32[4]{0} copy(%mix_fusion), metadata={op_name="b" stack_frame_id=2}
  ROOT %tuple = (u32[4]{0}) tuple(%copy.1)
}

ENTRY %main (x: u32[4]) -> u32[4] {
  %x = u32[4]{0} parameter(0)
  %t = (u32[4]{0}) tuple(%x)
  %while.1 = (u32[4]{0}) while(%t), condition=%cond, body=%body
  ROOT %r = u32[4]{0} get-tuple-element(%while.1), index=0
}
"""


def test_benchmark_profile_sums_a_hand_made_trace(tmp_path):
    """The profile's arithmetic on a hand-written trace and HLO dump: kernel times summed per
    kernel, nested thunks counted once in the busy time, a fusion's time split over its ops'
    source functions (expected values by hand)."""
    import gzip
    import json

    bench = _load("benchmark_throughput")
    (tmp_path / "dump").mkdir()
    (tmp_path / "dump" / "module_0001.jit_per_device.cpu_after_optimizations.txt").write_text(_PROFILE_HLO)
    run = tmp_path / "trace" / "plugins" / "profile" / "run"
    run.mkdir(parents=True)

    def event(tid, name, ts, dur, module="jit_per_device"):
        return {"ph": "X", "tid": tid, "ts": ts, "dur": dur, "name": name, "args": {"hlo_module": module}}

    events = [event(1, "while.1", 0, 100), event(1, "mix_fusion", 10, 30), event(1, "copy.1", 50, 20),
              event(1, "mix_fusion", 75, 10), event(2, "while.1", 0, 50), event(2, "mix_fusion", 5, 40),
              event(2, "mix_fusion", 60, 1000, module="jit_other"), {"ph": "M", "name": "thread_name"}]
    with gzip.open(run / "perfetto_trace.json.gz", "wt") as f:
        json.dump({"traceEvents": events}, f)
    kernels, functions, totals = bench.profile_kernels(str(tmp_path / "trace"), str(tmp_path / "dump"))
    assert totals == {"busy": 150, "kernels": 100, "between": 50}
    assert [(k["name"], k["calls"], k["us"], k["shape"]) for k in kernels] == [("mix_fusion", 3, 80, "u32[4]"),
                                                                                ("copy.1", 1, 20, "u32[4]")]
    assert dict(kernels[0]["ops"]) == {"multiply": 1, "xor": 1, "add": 1}
    assert dict(kernels[0]["sources"]) == {"rng.mix32": 2, "grid.GridWorld._targets": 1}
    assert functions["rng.mix32"] == 80 * 2 / 3
    assert abs(functions["grid.GridWorld._targets"] - (80 / 3 + 20)) < 1e-9


def test_benchmark_profile_quick(capsys):
    """Part 'profile' end to end (no numba needed): JAX's real trace and XLA's real dump parse."""
    bench = _load("benchmark_throughput")
    assert bench.main(["--quick", "--parts", "profile", "--profile-worlds", "marginal", "--profile-top", "4"]) == 0
    out = capsys.readouterr().out
    assert "-- TeleportGrid-10x10 marginal:" in out and "by source function" in out
    rows = out.split("kernel: ops (source functions)", 1)[1].split("by source function", 1)[0].strip().splitlines()
    shares = [float(row.split("%")[0]) for row in rows]
    assert len(shares) == 4 and shares == sorted(shares, reverse=True) and 0 < sum(shares) <= 100.0
    assert bench.main(["--parts", "profile", "--profile-worlds", "full,nope"]) == 2
    assert "--profile-worlds: unknown world 'nope'" in capsys.readouterr().err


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
    assert "the fewest moves: 25 (29 without corner cutting)" in out
    # the value-iteration readings the quick run's worlds allow
    assert "value iteration at gamma 0.6, moves -1/-sqrt(2), goal 100: all ties not all shortest; paper-tie path " \
           "33.66 (not shortest)" in out
    assert "value iteration at gamma 0.6, moves -1/-1, goal 0: all ties not all shortest; paper-tie path 29.56 " \
           "(shortest); fewest moves" in out
    ds = xr.load_dataset(tmp_path / "seed002.nc")
    for name in ("greedy_path_optimal", "paper_tie_path_optimal", "greedy_path_fewest_moves"):
        assert ds[name].dims == ("setting", "seed", "episode")
    for name in ("curves", "path"):
        assert (tmp_path / f"seed002_{name}.png").exists()


def test_seed002_paper_action_order():
    """The paper's list of moves, "upward, downward, left, right, right-lower, left-lower,
    right-upper, left-upper", as jaxqnav's actions, and the model permuted to it: the first of
    two tied actions in that order is the one the paper-tie path takes."""
    import jaxqnav as jq
    from jaxqnav import planning

    module = _load("seed002_shortest_path")
    env, params = jq.make("StaticGrid-20x20")
    paper_words = {"upward": (-1, 0), "downward": (1, 0), "left": (0, -1), "right": (0, 1),
                   "right-lower": (1, 1), "left-lower": (1, -1), "right-upper": (-1, 1), "left-upper": (-1, -1)}
    deltas = [tuple(int(v) for v in d) for d in np.asarray(env.action_deltas)]
    assert [deltas[i] for i in module.PAPER_ORDER] == list(paper_words.values())
    model = planning.cell_model(env, params)
    permuted = module.paper_order(model)
    np.testing.assert_array_equal(np.asarray(permuted.target), np.asarray(model.target)[:, module.PAPER_ORDER])
    # an open 5x5 room, start (0, 0), goal (4, 4): on the diagonal, Q ties down_right (jaxqnav 7,
    # the paper's right-lower, its 5th) with down_left (jaxqnav 6, its left-lower, 6th)
    open_env, open_params = jq.make("StaticGrid-20x20", height=5, width=5, obstacle_map=np.zeros((5, 5), bool),
                                    start=(0, 0), goal=(4, 4))
    m = planning.cell_model(open_env, open_params)
    q = np.full((25, 8), -5.0, np.float32)
    for cell in range(0, 24, 6):  # the diagonal cells 0, 6, 12, 18
        q[cell, 7] = q[cell, 6] = 0.0
    costs, lengths = planning.cost_to_goal(open_env, open_params), planning.move_lengths(open_env)
    order = list(module.PAPER_ORDER)
    paper = planning.greedy_path_check(module.paper_order(m), jnp.asarray(q[:, order]), 0, costs, lengths[order],
                                       max_steps=20)
    mine = planning.greedy_path_check(m, jnp.asarray(q), 0, costs, lengths, max_steps=20)
    assert float(mine.length) == math.inf  # jaxqnav's first index (down_left) hits the wall: no goal
    assert float(paper.length) == pytest.approx(4 * math.sqrt(2))  # the paper's right-lower first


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
    # the ablation's variant row trains the same agents on the same random layouts as the main
    # study's variant (one batch with other rows): the same late clean share, to the bit
    module = _load("seed000_point_robot")
    variant_row = [r for r in module.ABLATION if r[0].startswith("variant: all of them")]
    table, late = module.run_causes((30,), 3, 6, {"n_obstacles": 6}, True, variant_row + [module.ABLATION[0]])
    sub = ds.sel(protocol="variant", layout="random").isel(obstacles=0)
    clean = (sub["success"] & (sub["collisions"] == 0)).values[:, late]
    assert table[6, variant_row[0][0]][0] == clean.mean()


def test_seed000_causes_quick(capsys):
    assert _load("seed000_point_robot").main(["--quick", "--causes-only"]) == 0
    out = capsys.readouterr().out
    assert "candidate causes of standing still" in out
    for label in ("previous default", "reward_step -0.1", "temperature floor 0.2", "chosen: alpha 0.1"):
        assert label in out
    assert _load("seed000_point_robot").main(["--quick", "--ablation", "--ablation-rows", "0,5,8"]) == 0
    out = capsys.readouterr().out
    assert "ablation:" in out and "paper protocol (seed000_paper)" in out
    assert "paper + near-class penalty -0.2" in out and "variant, near-class penalty -0.2" in out
    assert "paper + gamma 0.95" not in out  # only the rows asked for
    assert "by the clearance of each layout's widest start-target route" in out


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
    # goal by goal: the printed mean |learned - Algorithm 2 as written| at T = 100 after 10
    # episodes is the saved maps' (recomputed here)
    learned = hm["success"].sel(policy="learned", max_steps=100, num_episodes=10).values
    written = hm["success"].sel(policy="random_fixed", max_steps=100).values
    written = written[0] if written.ndim == 3 else written
    ok = np.isfinite(learned) & np.isfinite(written)
    assert f"T=100, 10 episodes: random_fixed {np.abs(learned[ok] - written[ok]).mean():.3f}, r " in out
    assert (tmp_path / "seed003_difference.png").exists()
    assert xr.load_dataset(tmp_path / "seed003_heatmap_final.nc").attrs["table"] == "final"
    import json

    assert json.loads(xr.load_dataset(tmp_path / "seed003_heatmap_overlap.nc").attrs["env_spec"])["obstacle_overlap"]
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


def test_benchmark_default_sweep_tiny(capsys):
    from jaxqnav import backends

    if not backends.native_status()[0]:
        pytest.skip("the native kernel is not available here")
    bench = _load("benchmark_default_sweep")
    assert bench.main(["--seeds", "2", "--episodes", "3", "--repeat", "1"]) == 0
    out = capsys.readouterr().out
    assert "command:" in out and "machine:" in out and out.count("same bits: True") == 2


def test_benchmark_kernel_tiny(capsys):
    pytest.importorskip("numba", reason="the kernel benchmark's peer needs numba (pip install '.[bench]')")
    bench = _load("benchmark_kernel")
    assert bench.main(["--batch", "64", "--episodes", "3", "--repeat", "1"]) == 0
    out = capsys.readouterr().out
    assert "command:" in out and "machine:" in out and "distinct" in out and "full" in out


def test_benchmark_tabular_quick(capsys):
    """The tabular benchmark at toy size: both trainers, the same bits."""
    assert _load("benchmark_tabular").main(["--quick"]) == 0
    out = capsys.readouterr().out
    assert "native / JAX:" in out and "the same bits: yes" in out


def test_benchmark_gym_quick(capsys):
    pytest.importorskip("gymnasium")
    bench = _load("benchmark_gym")
    assert bench.main(["--quick"]) == 0
    out = capsys.readouterr().out
    assert "command:" in out and "machine:" in out
    for part in ("to_vector_env, num_envs = 16:", "to_gymnasium, one copy:", "SyncVectorEnv of 8 to_gymnasium copies:"):
        assert part in out
