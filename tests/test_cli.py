"""The jaxqnav command: a real run, --help, and one-line errors with status 2."""

import os
import shutil
import subprocess

import pytest
import xarray as xr

from jaxqnav.cli import PRESETS, main


def test_sweep_smoke_writes_results_and_figure(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["sweep", "--preset", "smoke", "--out", str(out)]) == 0
    ds = xr.load_dataset(out / "sweep.nc")
    assert tuple(ds["length"].dims) == ("alpha", "gamma", "epsilon", "max_steps", "seed", "episode")
    assert ds["success"].dtype == bool
    assert ds.attrs["env"] == "TeleportGrid-10x10"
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
