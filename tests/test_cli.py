"""The jaxqnav command: a real run, --help, and one-line errors with status 2."""

import os
import shutil
import subprocess

import numpy as np
import pytest
import xarray as xr

from jaxqnav.cli import PRESETS, main
from jaxqnav.references import CACHE_FILE, ReferenceCache


@pytest.mark.slow
def test_sweep_smoke_writes_results_and_figure(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["sweep", "--preset", "smoke", "--out", str(out)]) == 0
    ds = xr.load_dataset(out / "sweep.nc")
    assert tuple(ds["length"].dims) == ("alpha", "gamma", "epsilon", "max_steps", "seed", "episode")
    assert ds["success"].dtype == bool
    assert ds.attrs["env"] == "TeleportGrid-10x10-v0"
    png = (out / "sweep.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    text = capsys.readouterr().out
    assert "agent-steps/s" in text and "best configurations" in text
    assert not [p for p in os.listdir(out) if p.startswith(".tmp-")]  # atomic writes leave nothing behind
    # each configuration: its test phase, the limit of Q-learning and the bound, as computed by the planners
    import jaxqnav as jq
    from jaxqnav import planning

    env, params = jq.make("TeleportGrid-10x10")
    bound = planning.best_epsilon_greedy_success(env, params, 0.1, 50)
    limit, length = planning.epsilon_greedy_on_q_star(env, params, 0.95, 0.1, 50)
    assert "greedy test success" in text and "(averaged table)" in text
    assert (f"epsilon-greedy on Q* (the limit of epsilon-greedy Q-learning) {limit:.3f}, {length:.1f} steps; "
            f"best epsilon-greedy (bound) {bound:.3f}") in text
    assert "optimum" not in text
    assert ds["greedy_success_mean"].attrs["method"].startswith("exact")


def test_no_bound_is_printed_drawn_or_cached_for_track_memory(tmp_path, capsys, monkeypatch):
    """The best epsilon-greedy success bounds policies that explore uniformly over all actions; an agent
    with track memory explores only off its track, so its configuration gets a note instead."""
    import json

    import jaxqnav as jq
    from jaxqnav import cli, planning, plotting

    out = tmp_path / "run"
    argv = ["sweep", "--preset", "smoke", "--alpha", "0.5", "--seeds", "2", "--episodes", "4",
            "--set", "track_memory=off,avoid_revisits", "--out", str(out)]
    drawn = []
    real = plotting.learning_curves

    def spy(ds, variable="success", **kw):
        fig = real(ds, variable, **kw)
        if variable == "success":
            drawn.append(kw["ax"])
        return fig

    monkeypatch.setattr(plotting, "learning_curves", spy)
    assert main(argv) == 0
    text = capsys.readouterr().out
    env, params = jq.make("TeleportGrid-10x10")
    bound = planning.best_epsilon_greedy_success(env, params, 0.1, 50)
    rows = [line for line in text.splitlines() if "track_memory=" in line or "exact:" in line]
    by_config = dict(zip(rows[::2], rows[1::2]))
    (off,) = [v for k, v in by_config.items() if "track_memory=off" in k]
    (memory,) = [v for k, v in by_config.items() if "track_memory=avoid_revisits" in k]
    assert f"best epsilon-greedy (bound) {bound:.3f}" in off
    assert "bound)" not in memory and "no epsilon-greedy bound with track memory" in memory
    # cached as null, and a cache that holds a number for it (written by an older jaxqnav) is not believed
    cache = json.loads((out / cli.OPTIMA_FILE).read_text())
    values = {("avoid_revisits" in k): v for k, v in cache["optima"].items()}
    assert values[True][2] is None and values[False][2] == pytest.approx(bound, abs=1e-6)
    optima = ReferenceCache(None, None, str(out / CACHE_FILE), cache["config_digest"])
    key = next(k for k in cache["optima"] if "avoid_revisits" in k)
    optima.cache[key] = [0.5, 20.0, 0.4]
    assert optima(json.loads(key))[1] is None
    # the figure (by = track_memory): one dotted bound line, for the curve without track memory, and the note
    (ax,) = drawn
    dotted = [line for line in ax.lines if line.get_linestyle() == ":"]
    assert [line.get_ydata()[0] for line in dotted] == [pytest.approx(bound, abs=1e-6)]
    assert any("no epsilon-greedy bound with track memory" in t.get_text() for t in ax.texts)
    # a finished sweep is reported from the cache, with the note
    assert main(argv) == 0
    again = capsys.readouterr().out
    assert "no epsilon-greedy bound with track memory" in again and again.count("best epsilon-greedy (bound)") == 1


@pytest.mark.slow
def test_flags_override_preset(tmp_path):
    out = tmp_path / "o"
    rc = main(["sweep", "--preset", "smoke", "--alpha", "0.2,0.3,0.4", "--max-steps", "10", "--seeds", "3",
               "--episodes", "5", "--exploration", "boltzmann", "--temperature", "0.5", "--out", str(out),
               "--quiet"])
    assert rc == 0
    ds = xr.load_dataset(out / "sweep.nc")
    assert list(ds["alpha"].values) == [0.2, 0.3, 0.4]
    assert list(ds["exploration"].values) == ["boltzmann"]
    assert ds.sizes["seed"] == 3 and ds.sizes["episode"] == 5


def test_help_documents_every_flag(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["sweep", "--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    for flag in ("--preset", "--env", "--alpha", "--gamma", "--epsilon", "--max-steps", "--temperature",
                 "--exploration", "--seeds", "--episodes", "--root-seed", "--out", "--quiet", "--overwrite",
                 "--memory-budget", "--chunk-agents", "--process-index", "--process-count"):
        assert flag in text


@pytest.mark.parametrize(
    "argv, message",
    [
        (["sweep", "--bogus"], "unrecognized arguments: --bogus"),
        (["sweep", "--alpha", "x"], "expected comma-separated numbers"),
        (["sweep", "--seeds", "0"], "must be >= 1"),
        (["sweep", "--max-steps", "1.5"], "expected comma-separated integers"),
        (["sweep", "--preset", "huge"], "invalid choice"),
        (["fly"], "invalid choice"),
    ],
)
def test_parse_errors_are_one_line_exit_2(argv, message, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--alpha", "1.5"], "alpha: 1.5 is outside the allowed range (0, 1]"),
        (["--gamma", "2"], "gamma: 2.0 is outside"),
        (["--env", "Nope"], "unknown env id 'Nope'"),
        (["--exploration", "greedy"], "unknown kind 'greedy'"),
        # a grid over a field no configuration reads: copies of one run under several labels
        (["--temperature", "0.5,1.0"], "grid['temperature']: no configuration reads it"),
    ],
)
def test_bad_values_are_one_line_exit_2(tmp_path, argv, message, capsys):
    rc = main(["sweep", "--preset", "smoke", "--out", str(tmp_path / "x")] + argv)
    assert rc == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not (tmp_path / "x").exists()  # refused before anything was written


def test_unwritable_output(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    rc = main(["sweep", "--preset", "smoke", "--out", str(blocker / "sub")])
    assert rc == 2
    assert "error" in capsys.readouterr().err


def test_envs_lists_registered(capsys):
    assert main(["envs"]) == 0
    assert "TeleportGrid-10x10" in capsys.readouterr().out


def test_console_script_entry_point(tmp_path):
    exe = shutil.which("jaxqnav")
    if exe is None:
        pytest.skip("jaxqnav console script not installed")
    proc = subprocess.run([exe, "sweep", "--nope"], capture_output=True, text=True)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1


def test_presets_are_valid():
    from jaxqnav.sweeping import sweep_configs

    for name, preset in PRESETS.items():
        grid = {k: v for k, v in preset.items() if k not in ("env", "seeds", "episodes")}
        sweep_configs(grid)


@pytest.mark.slow
def test_heatmap_quick(tmp_path, capsys):
    out = tmp_path / "hm"
    assert main(["heatmap", "--quick", "--out", str(out)]) == 0
    ds = xr.load_dataset(out / "heatmap.nc")
    assert tuple(ds["success"].dims) == ("policy", "max_steps", "row", "col")
    assert (out / "heatmap.png").read_bytes()[:4] == b"\x89PNG"
    assert "learned within 0.05 of optimal" in capsys.readouterr().out


def test_heatmap_bad_policy(tmp_path, capsys):
    assert main(["heatmap", "--quick", "--policies", "best", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "unknown policy 'best'; valid: ['random_fixed', 'random', 'learned', 'optimal']" in err
    assert err.count("\n") == 1


# ----------------------------------------------- --set, --config, --map, rerun
import json  # noqa: E402

FLOOR = "S..#....\n.#.#....\n.#...#.G\n"


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """One small finished sweep on a text map, swept over lam and a reward with --set."""
    folder = tmp_path_factory.mktemp("cli")
    (folder / "floor.txt").write_text(FLOOR)
    out = folder / "run"
    argv = ["sweep", "--map", str(folder / "floor.txt"), "--preset", "smoke", "--set", "lam=0,0.5",
            "--set", "reward_step=-0.01,-0.05", "--episodes", "12", "--out", str(out), "--quiet"]
    assert main(argv) == 0
    return out, argv


@pytest.mark.slow
def test_set_and_map_sweep_any_field(finished):
    out, _ = finished
    ds = xr.load_dataset(out / "sweep.nc")
    assert ds["success"].dims == ("alpha", "gamma", "epsilon", "max_steps", "lam", "reward_step", "seed", "episode")
    assert list(ds["lam"].values) == [0.0, 0.5] and list(ds["reward_step"].values) == [-0.01, -0.05]
    assert ds.attrs["env"] == "Grid-v0" and json.loads(ds.attrs["env_spec"])["width"] == 8
    assert (out / "optima.json").exists()


def test_rerun_on_a_finished_sweep_recomputes_nothing(finished, monkeypatch, capsys):
    out, argv = finished
    before = {p.name: p.stat().st_mtime_ns for p in out.iterdir() if p.is_file()}
    import jaxqnav

    def refuse(*args, **kwargs):
        raise AssertionError("jq.sweep called on a finished sweep")

    monkeypatch.setattr(jaxqnav, "sweep", refuse)
    monkeypatch.setattr("jaxqnav.planning.value_iteration", refuse)  # optima come from optima.json
    assert main([a for a in argv if a != "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "already holds this finished sweep" in text and "nothing recomputed" in text
    assert "epsilon-greedy on Q*" in text and "best epsilon-greedy (bound)" in text and "best configurations" in text
    assert {p.name: p.stat().st_mtime_ns for p in out.iterdir() if p.is_file()} == before
    # --redraw draws the figure again and nothing else
    assert main(argv + ["--redraw"]) == 0
    after = {p.name: p.stat().st_mtime_ns for p in out.iterdir() if p.is_file()}
    assert after["sweep.png"] != before["sweep.png"] and after["sweep.nc"] == before["sweep.nc"]


def test_cached_optima_of_another_sweep_are_not_used(finished, tmp_path, capsys):
    out, argv = finished
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    cache = json.loads((copy / "optima.json").read_text())
    cache["config_digest"] = "0" * 64  # as if left by another sweep
    cache["report"] = ["a stale report"]
    (copy / "optima.json").write_text(json.dumps(cache))
    assert main([a if a != str(out) else str(copy) for a in argv if a != "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "a stale report" not in text and "best configurations" in text


def test_plot_and_summarize_a_saved_sweep(finished, tmp_path, capsys):
    out, _ = finished
    assert main(["plot", str(out), "--out", str(tmp_path), "--quiet"]) == 0
    for name in ("learning_curves.png", "sensitivity.png", "param_heatmaps.png"):
        assert (tmp_path / name).read_bytes()[:4] == b"\x89PNG"
    assert main(["summarize", str(out), "--format", "csv"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].startswith("alpha,gamma,epsilon,max_steps,lam,reward_step,mean,mean_low")
    assert len(lines) == 1 + 2 * 2 * 2  # alpha x lam x reward_step configurations
    assert main(["summarize", str(out), "--format", "markdown", "--metric", "length", "--window", "3"]) == 0
    text = capsys.readouterr().out
    assert "| alpha |" in text and "last 3 episodes" in text
    assert main(["summarize", str(out)]) == 0
    assert "IQM 95% CI" in capsys.readouterr().out


@pytest.mark.parametrize("metric, lower_is_better", [("success", False), ("return", False), ("length", True),
                                                     ("collisions", True)])
def test_summarize_puts_the_best_first_in_each_metrics_direction(finished, metric, lower_is_better, capsys):
    """Best first: the highest success and return, the shortest episodes, the fewest collisions;
    the order checked against jq.summarize's IQM column, and the note says which way."""
    import jaxqnav as jq

    out, _ = finished
    assert main(["summarize", str(out), "--format", "csv", "--metric", metric]) == 0
    rows = capsys.readouterr().out.strip().splitlines()[1:]
    iqm = [float(r.split(",")[-4]) for r in rows]
    assert iqm == sorted(iqm, reverse=not lower_is_better)
    table = jq.summarize(jq.load(out), metric=metric)
    values = np.sort(np.asarray(table["iqm"]).ravel())
    assert np.allclose(iqm, values if lower_is_better else values[::-1], rtol=1e-5)
    if metric in ("length", "return"):  # (this sweep's success is 1 and its collisions 0 everywhere)
        assert len(set(iqm)) > 1, "the sweep's configurations should differ, or the order tests nothing"
    assert main(["summarize", str(out), "--metric", metric]) == 0
    assert ("lowest IQM first" if lower_is_better else "highest IQM first") in capsys.readouterr().out


def test_help_texts_print_one_percent_sign(capsys):
    """argparse %-formats help strings but not descriptions: neither prints '95%%'."""
    for command in ("summarize", "plot", "sweep", "heatmap"):
        with pytest.raises(SystemExit):
            main([command, "--help"])
        text = capsys.readouterr().out
        assert "%%" not in text, command
    with pytest.raises(SystemExit):
        main(["--help"])
    assert "%%" not in capsys.readouterr().out


@pytest.mark.parametrize("argv, message", [
    (["summarize", "{out}", "--metric", "speed"], "--metric: 'speed' is not a metric"),
    (["summarize", "{tmp}/none"], "does not exist"),
    (["plot", "{tmp}"], "is not a sweep folder"),
    (["plot", "{out}", "--window", "500"], "--window: window: must be an integer in [1, 12]"),
])
def test_plot_summarize_bad_input(finished, tmp_path, argv, message, capsys):
    out, _ = finished
    argv = [a.format(out=out, tmp=tmp_path) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not list(tmp_path.iterdir())


@pytest.mark.slow
def test_config_file_flags_override_and_manifest(tmp_path):
    config = tmp_path / "sweep.toml"
    config.write_text('env = "TeleportGrid-10x10"\nseeds = 2\nepisodes = 6\nalpha = [0.1, 0.3]\nmax_steps = 20\n'
                      '[set]\nepsilon_schedule = ["constant", "linear"]\nreward_goal = [1, 2]\n')
    out = tmp_path / "o"
    assert main(["sweep", "--config", str(config), "--seeds", "3", "--out", str(out), "--quiet"]) == 0
    ds = xr.load_dataset(out / "sweep.nc")
    assert ds.sizes["seed"] == 3 and ds.sizes["episode"] == 6  # the flag wins over the file
    assert list(ds["alpha"].values) == [0.1, 0.3] and list(ds["max_steps"].values) == [20]
    assert list(ds["epsilon_schedule"].values) == ["constant", "linear"]
    assert list(ds["reward_goal"].values) == [1.0, 2.0]
    manifest = json.loads((out / "sweep.json").read_text())
    assert manifest["config"] == config.read_text() and manifest["config_file"].endswith("sweep.toml")
    assert xr.load_dataset(out / "sweep.nc").attrs["config"] == config.read_text()


@pytest.mark.parametrize("text, message", [
    ("seeds = 2\nalpha = = 0.1\n", r"TOML syntax error: .*\(at line 2, column \d+\)"),
    ("seeds = 2\nspeed = 3\n", r"unknown key\(s\) \['speed'\]; valid keys"),
    ("seeds = 'many'\n", "seeds: expected an integer"),
    ("[set]\nlamda = [0.1]\n", "--set lamda: unknown name; valid: HParams fields"),
    ("[set]\nlam = [2.0]\n", r"lam: 2.0 is outside the allowed range \[0, 1\]"),
])
def test_bad_config_files(tmp_path, text, message, capsys):
    config = tmp_path / "bad.toml"
    config.write_text(text)
    assert main(["sweep", "--config", str(config), "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    import re

    assert re.search(message, err), err
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("argv, message", [
    (["--set", "lamda=0.1"], "--set lamda: unknown name; valid: HParams fields ['alpha'"),
    (["--set", "lam=high"], "lam: expected comma-separated numbers, got 'high'"),
    (["--set", "lam"], "--set: expected NAME=V1,V2"),
    (["--set", "max_steps=1.5"], "max_steps: expected integers"),
    (["--set", "move_probability=2"], "move_probability"),
    (["--set", "traces=sticky"], "unknown kind 'sticky'"),
    (["--set", "lam=0", "--set", "lam=0.5"], "--set lam: given twice"),
    (["--set", "alpha=0.2", "--alpha", "0.3"], "--set alpha: also given as --alpha"),
    (["--map", "{tmp}/nope.txt"], "map: no such file"),
    (["--map", "{tmp}/bad.txt"], "bad.txt: map: unknown character 'x' at row 1, col 2"),
    (["--map", "{tmp}/walled.txt"], "goal: row 1, col 2 is unreachable"),
    (["--map", "{tmp}/bad.txt", "--env", "TeleportGrid-10x10"], "--env and --map: give one"),
])
def test_bad_set_and_map_are_one_line_exit_2(tmp_path, argv, message, capsys):
    (tmp_path / "bad.txt").write_text("S..\n.#x\n..G\n")
    (tmp_path / "walled.txt").write_text("S.#\n.#G\n")
    out = tmp_path / "x"
    rc = main(["sweep", "--preset", "smoke", "--out", str(out)] + [a.format(tmp=tmp_path) for a in argv])
    assert rc == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1, err
    assert not out.exists()


@pytest.mark.slow
def test_heatmap_on_a_text_map(tmp_path, capsys):
    (tmp_path / "floor.txt").write_text(FLOOR)
    out = tmp_path / "hm"
    assert main(["heatmap", "--map", str(tmp_path / "floor.txt"), "--quick", "--policies", "random,optimal",
                 "--out", str(out)]) == 0
    ds = xr.load_dataset(out / "heatmap.nc")
    assert ds.sizes["row"] == 3 and ds.sizes["col"] == 8
    assert np.isnan(ds["success"].sel(policy="optimal").values[0, 0, 3])  # a wall is no goal
    assert "Grid from" in capsys.readouterr().out


def test_envs_verbose_lists_fields_defaults_and_ranges(capsys, monkeypatch):
    import jaxqnav

    # the point robots' default layouts take seconds to search: list the other worlds here
    listed = {k: v for k, v in jaxqnav.registered().items() if not k.startswith("PointRobot")}
    monkeypatch.setattr(jaxqnav, "registered", lambda: listed)
    assert main(["envs", "--verbose"]) == 0
    text = capsys.readouterr().out
    assert "move_probability = 1 [sweepable]" in text and "reward_step = -0.01 [sweepable]" in text
    assert "connectivity = 4: 4 (up, down, left, right) or 8" in text
    assert "alpha = 0.1: step size, in (0, 1]" in text and "lam = 0" in text
    assert "Grid" in text and "StreetGraph-Irregular" in text


def test_help_of_every_command_lists_what_it_accepts(capsys):
    expected = {
        "sweep": ("--set", "--config", "--map", "--motion", "--connectivity", "--redraw", "lam", "reward_goal"),
        "heatmap": ("--map", "--motion", "--env", "--quick"),
        "plot": ("DIR", "--metric", "--window", "--out"),
        "summarize": ("DIR", "--metric", "--format", "table", "csv", "markdown", "--window"),
        "envs": ("--verbose",),
    }
    for command, flags in expected.items():
        with pytest.raises(SystemExit) as exc:
            main([command, "--help"])
        assert exc.value.code == 0
        text = capsys.readouterr().out
        for flag in flags:
            assert flag in text, (command, flag)


@pytest.mark.slow
def test_heatmap_budgets_and_table(tmp_path, capsys):
    out = tmp_path / "hm"
    argv = ["heatmap", "--quick", "--episodes", "3,6", "--table", "final", "--policies", "learned,optimal",
            "--max-steps", "20", "--out", str(out)]
    assert main(argv) == 0
    ds = xr.load_dataset(out / "heatmap.nc")
    assert tuple(ds["success"].dims) == ("policy", "num_episodes", "max_steps", "row", "col")
    assert list(ds["num_episodes"].values) == [3, 6] and ds.attrs["table"] == "final"
    text = capsys.readouterr().out
    assert "after 3 training episodes:" in text and "after 6 training episodes:" in text


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--episodes", "10,5"], "--episodes: budgets must be strictly increasing"),
        (["--episodes", "0"], "--episodes: must be an integer >= 1"),
        (["--table", "avg"], "invalid choice: 'avg'"),
    ],
)
def test_heatmap_bad_values_one_line_exit_2(tmp_path, argv, message, capsys):
    try:
        rc = main(["heatmap", "--quick", "--out", str(tmp_path / "x")] + argv)
    except SystemExit as exc:
        rc = exc.code
    assert rc == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not (tmp_path / "x").exists()


def test_version_and_short_quiet(capsys):
    """`jaxqnav --version` prints the package's version; -q is --quiet."""
    import jaxqnav

    with pytest.raises(SystemExit) as done:
        main(["--version"])
    assert done.value.code == 0 and capsys.readouterr().out.strip() == f"jaxqnav {jaxqnav.__version__}"
    for command in ("sweep", "heatmap", "plot"):
        with pytest.raises(SystemExit):
            main([command, "--help"])
        assert "-q, --quiet" in capsys.readouterr().out, command


_MY_ENVS = '''
import jaxqnav as jq
from jaxqnav.envs import GridWorld, register

register("Corridor-v0", GridWorld, dict(height=3, width=12, n_obstacles=0, connectivity=4, motion="static"),
         lambda spec: {"start": (1, 0), "goal": (1, 11)}, "a 3 x 12 corridor")


def small_room(connectivity=4):
    return jq.make("Grid", map="S...\\n....\\n...G\\n", connectivity=connectivity)


def not_an_env():
    return 42
'''


def test_your_own_env_on_the_cli(tmp_path, monkeypatch, capsys):
    import sys as _sys

    from jaxqnav.envs import registry

    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._REGISTRY))
    monkeypatch.chdir(tmp_path)
    (tmp_path / "my_envs_for_cli.py").write_text(_MY_ENVS)
    monkeypatch.delitem(_sys.modules, "my_envs_for_cli", raising=False)
    smoke = ["--alpha", "0.5", "--gamma", "0.9", "--epsilon", "0.1", "--max-steps", "30", "--seeds", "2",
             "--episodes", "5", "-q"]
    assert main(["sweep", "--env", "my_envs_for_cli:Corridor-v0", "--out", "a", *smoke]) == 0
    ds = xr.load_dataset("a/sweep.nc")
    assert ds.attrs["env"] == "Corridor-v0" and json.loads(ds.attrs["env_spec"])["width"] == 12
    assert main(["sweep", "--env", "my_envs_for_cli:small_room", "--connectivity", "8", "--out", "b", *smoke]) == 0
    assert json.loads(xr.load_dataset("b/sweep.nc").attrs["env_spec"])["connectivity"] == 8
    capsys.readouterr()
    for env, message in (("no_such_module_here:X", "cannot import module 'no_such_module_here'"),
                         ("my_envs_for_cli:Missing-v0", "neither an id registered by 'my_envs_for_cli'"),
                         ("my_envs_for_cli:not_an_env", "returned int, not (env, params)"),
                         ("my_envs_for_cli:", "expected MODULE:ID or MODULE:FACTORY")):
        assert main(["sweep", "--env", env, "--out", "c", *smoke]) == 2
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1, err
        assert not (tmp_path / "c").exists()


@pytest.mark.slow
def test_ctrl_c_is_one_line_and_the_rerun_resumes(tmp_path):
    import signal
    import sys as _sys
    import time

    out = tmp_path / "run"
    cmd = [_sys.executable, "-m", "jaxqnav.cli", "sweep", "--preset", "smoke", "--episodes", "3000", "--seeds", "64",
           "--chunk-agents", "16", "--backend", "jax", "--out", str(out)]
    # as a terminal's foreground job: SIGINT handled (a job started in the background of a
    # non-interactive shell, as a CI runner may start the suite, inherits it ignored); a small
    # launcher restores the default and execs the command (no preexec_fn in this threaded process)
    launch = [_sys.executable, "-c", "import os, signal, sys; signal.signal(signal.SIGINT, signal.SIG_DFL); "
              "os.execv(sys.argv[1], sys.argv[1:])", *cmd]
    proc = subprocess.Popen(launch, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.time() + 300
    while time.time() < deadline and len(list((out / "chunks").glob("*.nc.sha256"))) < 2:
        time.sleep(0.5)
    assert proc.poll() is None, "the sweep finished before it could be interrupted"
    os.killpg(proc.pid, signal.SIGINT)  # as a terminal's Ctrl-C: the whole process group
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr, stderr
    kept = [line for line in stderr.replace("\r", "\n").splitlines() if "interrupted" in line]
    assert len(kept) == 1 and "chunks kept in" in kept[0] and "run the same command again to resume" in kept[0]
    done = int(kept[0].split("interrupted: ")[1].split(" of ")[0])
    assert done >= 2
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr
    assert f"resuming: {done} of 8 chunks are already in" in again.stdout
    assert f"resumed: {done} of 8 chunks came from the earlier run" in again.stdout
    assert "compiling the training program" in again.stdout


def test_summarize_plot_select_test_phase_metrics_and_several_folders(tmp_path, capsys):
    out = tmp_path / "run"
    smoke = ["--alpha", "0.1,0.5", "--gamma", "0.9", "--epsilon", "0.1", "--max-steps", "30", "--seeds", "4",
             "--episodes", "6", "-q"]
    assert main(["sweep", "--out", str(out), *smoke]) == 0
    capsys.readouterr()
    assert main(["summarize", str(out), "--metric", "greedy_success_mean"]) == 0
    text = capsys.readouterr().out
    assert "greedy_success_mean: per run its test phase after training" in text
    assert main(["summarize", str(out), "--select", "alpha=0.5", "--format", "csv"]) == 0
    rows = [line for line in capsys.readouterr().out.splitlines() if line]
    assert rows[0].startswith("gamma,") and len(rows) == 2  # header and the one cell left
    assert main(["plot", str(out), "--select", "alpha=0.1", "--out", str(tmp_path / "fig"), "-q"]) == 0
    assert (tmp_path / "fig" / "learning_curves.png").exists()
    for args, message in ((["summarize", str(out), "--select", "beta=1"], "'beta' is not a dimension"),
                          (["plot", str(out), "--select", "alpha=0.7"], "alpha=0.7 is not among its values"),
                          (["summarize", str(out), "--metric", "speed"], "valid: success, return, length")):
        assert main(args) == 2
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1, err
    # one sweep split over two processes, each writing its own folder: merged by summarize
    parts = [tmp_path / "p0", tmp_path / "p1"]
    for i, part in enumerate(parts):
        assert main(["sweep", "--out", str(part), "--chunk-agents", "2", "--process-index", str(i),
                     "--process-count", "2", *smoke]) == 0
    capsys.readouterr()
    assert main(["summarize", str(parts[0])]) == 2
    assert "load them together" in capsys.readouterr().err
    assert main(["summarize", *map(str, parts), "--format", "csv"]) == 0
    merged = capsys.readouterr().out
    assert main(["summarize", str(out), "--format", "csv"]) == 0
    assert merged == capsys.readouterr().out  # the same sweep, the same table


def test_spec_fields_from_the_cli_and_toml_and_the_blind_observation_warning(tmp_path, capsys):
    room = tmp_path / "room.txt"
    room.write_text("S....\n.o...\n....G\n")
    smoke = ["--alpha", "0.5", "--gamma", "0.9", "--epsilon", "0.1", "--max-steps", "20", "--seeds", "2",
             "--episodes", "4"]
    assert main(["sweep", "--map", str(room), "--out", str(tmp_path / "a"), *smoke]) == 0
    err = capsys.readouterr().err
    assert "warning: the obstacles move (wander) but observation='cell'" in err
    assert "--spec observation=cell+neighbours" in err
    assert main(["sweep", "--map", str(room), "--spec", "observation=cell+neighbours", "--out", str(tmp_path / "b"),
                 *smoke]) == 0
    assert "warning" not in capsys.readouterr().err
    assert json.loads(xr.load_dataset(tmp_path / "b" / "sweep.nc").attrs["env_spec"])["observation"] == \
        "cell+neighbours"
    config = tmp_path / "c.toml"
    config.write_text('env = "TeleportGrid-10x10"\nseeds = 2\nepisodes = 3\nalpha = [0.5]\ngamma = [0.9]\n'
                      'epsilon = [0.1]\nmax_steps = [10]\n[spec]\nobstacle_sampling = "marginal"\n')
    assert main(["sweep", "--config", str(config), "--out", str(tmp_path / "c"), "-q"]) == 0
    assert json.loads(xr.load_dataset(tmp_path / "c" / "sweep.nc").attrs["env_spec"])["obstacle_sampling"] == \
        "marginal"
    capsys.readouterr()
    bad_toml = tmp_path / "bad.toml"
    for body, message in (('alpha = ["0.1"]\n', "alpha: expected numbers, got ['0.1']"),
                          ('[set]\nexploration = [1]\n', "exploration: expected names (strings)"),
                          ('[spec]\nconnectivity = [4, 8]\n', "spec: expected a table of NAME = value")):
        bad_toml.write_text(body)
        assert main(["sweep", "--config", str(bad_toml), "--out", str(tmp_path / "x")]) == 2
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1, err
    for args, message in ((["--spec", "colour=red"], "--spec colour: not a spec field of GridSpec"),
                          (["--spec", "walls=maybe"], "--spec walls: expected true or false"),
                          (["--spec", "connectivity=8", "--connectivity", "4"], "also given as --connectivity"),
                          (["--spec", "observation"], "--spec: expected NAME=VALUE"),
                          (["--set", "observation=cell"], "a static spec field of the world (one value per sweep): "
                                                          "use --spec observation=VALUE")):
        assert main(["sweep", "--preset", "smoke", *args, "--out", str(tmp_path / "x")]) == 2
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "x").exists()


def test_degenerate_sweeps_say_so(capsys):
    import jaxqnav as jq
    from jaxqnav.cli import _summary

    # the goal is 18 moves away but every episode is cut after 3 steps: nothing ever succeeds
    env, params = jq.make("TeleportGrid-10x10")
    ds = jq.sweep(env, params, grid={"alpha": [0.5]}, num_seeds=2, num_episodes=3, hp=jq.HParams(max_steps=3),
                  progress=False)
    lines = _summary(ds, {"alpha": [0.5]}, echo=False)
    assert any("no agent of any configuration reached the goal" in line for line in lines)
    # a room with a wandering obstacle (so walls end an episode) where a step costs ten times a
    # collision and the goal pays nothing: the agents learn to crash at once
    env, params = jq.make("Grid", map="S.#.......\n..#..o....\n..#.......\n.........G\n", reward_step=-1.0,
                          reward_collision=-0.1, reward_goal=0.0)
    ds = jq.sweep(env, params, grid={"alpha": [0.5]}, num_seeds=4, num_episodes=200,
                  hp=jq.HParams(max_steps=60, epsilon=0.05, gamma=0.9), progress=False)
    lines = _summary(ds, {"alpha": [0.5]}, echo=False)
    assert any("episodes end within" in line for line in lines), lines


def test_heatmap_on_a_map_with_wandering_obstacles_and_a_map_folder(tmp_path, capsys):
    room = tmp_path / "room.txt"
    room.write_text("S....\n.o...\n....G\n")
    out = tmp_path / "hm"
    assert main(["heatmap", "--map", str(room), "--quick", "--policies", "random,optimal", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "optimal n/a (no exact model)" in text
    ds = xr.load_dataset(out / "heatmap.nc")
    success = ds["success"].sel(policy="random").isel(max_steps=0)
    assert np.isnan(success.values[1, 1]) and np.isnan(success.values[0, 0])  # the obstacle's start, the start
    assert np.isfinite(success.values[2, 4])
    assert main(["sweep", "--map", str(tmp_path), "--preset", "smoke", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "is a folder; give a map file in it" in err and len(err.strip().splitlines()) == 1


@pytest.mark.slow
def test_two_runs_on_one_out_split_the_chunks(tmp_path):
    import sys as _sys

    out = tmp_path / "shared"
    cmd = [_sys.executable, "-m", "jaxqnav.cli", "sweep", "--preset", "smoke", "--episodes", "2000", "--seeds", "64",
           "--chunk-agents", "16", "--backend", "jax", "--out", str(out)]
    first = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    second = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    (o1, e1), (o2, e2) = first.communicate(timeout=600), second.communicate(timeout=600)
    assert first.returncode == 0 and second.returncode == 0, (e1, e2)
    # one of them found chunks the other had claimed and waited for them
    assert "another run sharing" in e1 + e2
    alone = subprocess.run(cmd[:-1] + [str(tmp_path / "alone"), "-q"], capture_output=True, text=True, timeout=600)
    assert alone.returncode == 0
    a, b = xr.load_dataset(out / "sweep.nc"), xr.load_dataset(tmp_path / "alone" / "sweep.nc")
    for name in b.data_vars:
        np.testing.assert_array_equal(a[name].values, b[name].values)
    assert not list((out / "chunks").glob("*.claim"))
