"""Persisted sweeps: chunk files, resume (also after kill -9), refusal, corruption, disk full, processes."""

import errno
import os
import signal
import subprocess
import sys
import time

import jax
import numpy as np
import pytest
import xarray as xr

import jaxqnav as jq
from jaxqnav import results
from jaxqnav.cli import main

GRID = {"alpha": [0.1, 0.5], "gamma": [0.9, 0.95]}
SEEDS, EPISODES = 24, 12


@pytest.fixture(scope="module")
def reference(teleport):
    env, params = teleport
    return jq.sweep(env, params, GRID, num_seeds=SEEDS, num_episodes=EPISODES, workers=0)


def _sweep(teleport, out, **kw):
    env, params = teleport
    kw.setdefault("chunk_agents", 20)
    return jq.sweep(env, params, GRID, num_seeds=SEEDS, num_episodes=EPISODES, out=out, workers=0, **kw)


@pytest.mark.slow
def test_persisted_equals_in_memory_and_resume_skips_work(teleport, reference, tmp_path):
    out = tmp_path / "s"
    ds = _sweep(teleport, out)
    assert ds.identical(reference)
    assert jq.load(out).identical(reference)
    store_files = sorted(os.listdir(out / "chunks"))
    assert len(store_files) == 2 * 5  # 96 agents in chunks of 20: 5 data files + 5 checksums
    stamps = {n: os.stat(out / "chunks" / n).st_mtime_ns for n in store_files}
    again = _sweep(teleport, out, chunk_agents=7)  # the stored plan wins over a new one
    assert again.identical(reference)
    assert {n: os.stat(out / "chunks" / n).st_mtime_ns for n in store_files} == stamps
    assert not [n for n in os.listdir(out / "chunks") if n.startswith(".tmp-")]


def test_an_interrupted_sweep_resumed_with_another_chunk_size_keeps_the_stored_plan(teleport, reference,
                                                                                     tmp_path):
    out = tmp_path / "s"
    _sweep(teleport, out)  # 96 agents in chunks of 20: chunks 0-4, the last of 16
    # interrupted: chunks 1 and 4 never written (chunk 1 without its checksum, chunk 4 not at all)
    (out / "chunks" / "chunk-00001.nc.sha256").unlink()
    for suffix in ("", ".sha256"):
        (out / "chunks" / ("chunk-00004.nc" + suffix)).unlink()
    kept = {n: os.stat(out / "chunks" / n).st_mtime_ns for n in os.listdir(out / "chunks") if n.startswith("chunk-")
            and not n.startswith(("chunk-00001", "chunk-00004"))}
    # resumed with chunk_agents=7 (a plan of 14 chunks): the stored 20 decides which agents each chunk holds
    resumed = _sweep(teleport, out, chunk_agents=7)
    assert resumed.identical(reference)
    assert jq.load(out).identical(reference)
    assert sorted(n for n in os.listdir(out / "chunks") if n.endswith(".nc")) == [
        f"chunk-{i:05d}.nc" for i in range(5)]
    assert {n: os.stat(out / "chunks" / n).st_mtime_ns for n in kept} == kept  # finished chunks not re-run


def test_result_file_records_how_to_reproduce(teleport, reference, tmp_path):
    ds = _sweep(teleport, tmp_path / "s")
    for k in ("env", "env_spec", "env_params", "base_hparams", "root_key_data", "jaxqnav_version",
              "jax_version", "seed_key"):
        assert ds.attrs[k] != ""
    # re-run one cell alone from what the file says
    env, params = teleport
    hp = jq.HParams(alpha=0.5, gamma=0.9)
    out = jq.train(env, params, hp, jq.seed_key(jax.random.key(0), 5), EPISODES)
    np.testing.assert_array_equal(out.metrics["length"], ds["length"].sel(alpha=0.5, gamma=0.9, seed=5).values)


def test_different_config_is_refused_and_overwrite_replaces(teleport, tmp_path):
    env, params = teleport
    out = tmp_path / "s"
    _sweep(teleport, out)
    with pytest.raises(ValueError, match=r"holds a different sweep \(num_episodes: 12 on disk vs 10 now"):
        jq.sweep(env, params, GRID, num_seeds=SEEDS, num_episodes=10, out=out, workers=0)
    with pytest.raises(ValueError, match="grid_values"):
        jq.sweep(env, params, {"alpha": [0.1, 0.6], "gamma": [0.9, 0.95]}, num_seeds=SEEDS,
                 num_episodes=EPISODES, out=out, workers=0)
    ds = jq.sweep(env, params, GRID, num_seeds=SEEDS, num_episodes=10, out=out, workers=0, overwrite=True)
    assert ds.sizes["episode"] == 10 and jq.load(out).sizes["episode"] == 10


def test_foreign_results_without_manifest_are_refused(teleport, tmp_path):
    out = tmp_path / "s"
    out.mkdir()
    (out / "sweep.nc").write_bytes(b"old")
    with pytest.raises(ValueError, match="without a jaxqnav manifest"):
        _sweep(teleport, out)


@pytest.mark.slow
def test_cli_refuses_other_config_with_exit_2(tmp_path, capsys):
    out = str(tmp_path / "c")
    assert main(["sweep", "--preset", "smoke", "--out", out, "--quiet"]) == 0
    assert main(["sweep", "--preset", "smoke", "--out", out, "--quiet"]) == 0  # same config: resumes
    assert main(["sweep", "--preset", "smoke", "--episodes", "7", "--out", out, "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "holds a different sweep" in err and "--overwrite" in err and err.count("\n") == 1
    assert main(["sweep", "--preset", "smoke", "--episodes", "7", "--out", out, "--quiet", "--overwrite"]) == 0
    assert xr.load_dataset(os.path.join(out, "sweep.nc")).sizes["episode"] == 7


def test_corrupt_chunk_is_detected_and_rerun(teleport, reference, tmp_path):
    out = tmp_path / "s"
    _sweep(teleport, out)
    path = out / "chunks" / "chunk-00002.nc"
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(ValueError, match="chunk"):
        jq.load(out)
    with pytest.warns(UserWarning, match="checksum mismatch"):
        ds = _sweep(teleport, out)
    assert ds.identical(reference)
    assert jq.load(out).identical(reference)


def test_truncated_chunk_without_checksum_is_rerun(teleport, reference, tmp_path):
    out = tmp_path / "s"
    _sweep(teleport, out)
    os.remove(out / "chunks" / "chunk-00001.nc.sha256")  # as if killed between the two renames
    (out / "chunks" / "chunk-00001.nc").write_bytes(b"\x89HDF")
    with pytest.raises(ValueError, match=r"1 of 5 chunks missing or corrupt \(1\)"):
        jq.load(out)
    assert _sweep(teleport, out).identical(reference)


def test_disk_full_is_a_clear_error_and_resumable(teleport, reference, tmp_path, monkeypatch):
    out = tmp_path / "s"
    real = xr.Dataset.to_netcdf
    calls = {"n": 0}

    def full_disk(self, path, *a, **k):
        calls["n"] += 1
        if calls["n"] == 3:
            with open(path, "wb") as f:  # a partial file, then the disk is full
                f.write(b"partial")
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(self, path, *a, **k)

    monkeypatch.setattr(xr.Dataset, "to_netcdf", full_disk)
    with pytest.raises(OSError, match=r"could not write chunk 2 .*No space left on device.*2 finished chunks "
                                      r"are kept.*resume"):
        _sweep(teleport, out)
    monkeypatch.setattr(xr.Dataset, "to_netcdf", real)
    assert not [n for n in os.listdir(out / "chunks") if n.startswith(".tmp-")]
    assert sorted(n for n in os.listdir(out / "chunks") if n.endswith(".nc")) == ["chunk-00000.nc", "chunk-00001.nc"]
    assert _sweep(teleport, out).identical(reference)


def test_unwritable_output_folder(teleport, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.raises(OSError, match="cannot create"):
        _sweep(teleport, blocker / "sub")


def test_memory_budget_too_small_for_one_agent(teleport, tmp_path, capsys):
    with pytest.raises(ValueError, match=r"memory_budget: 1000 bytes is less than one agent needs"):
        _sweep(teleport, tmp_path / "s", memory_budget=1000)
    assert not (tmp_path / "s").exists()  # refused before anything was written
    rc = main(["sweep", "--preset", "smoke", "--out", str(tmp_path / "c"), "--memory-budget", "1K"])
    assert rc == 2 and "memory_budget" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["sweep", "--memory-budget", "lots"])


def test_memory_budget_sets_chunk_size(teleport, tmp_path):
    env, params = teleport
    from jaxqnav.runner import bytes_per_agent

    from jaxqnav.hparams import variant_of

    # the test phase (on by default) needs both tables of each agent
    per_agent = bytes_per_agent(env, EPISODES, True, params=params, variant=variant_of(jq.HParams()))
    _sweep(teleport, tmp_path / "s", chunk_agents=None, memory_budget=per_agent * 30)
    manifest = jq.load(tmp_path / "s")  # loads fine
    assert manifest.sizes["seed"] == SEEDS
    files = [n for n in os.listdir(tmp_path / "s" / "chunks") if n.endswith(".nc")]
    assert len(files) == 4  # 96 agents, 30 per chunk


def test_chunk_assignment_interleaves():
    assert results.my_chunks(7, 0, 2) == [0, 2, 4, 6]
    assert results.my_chunks(7, 1, 2) == [1, 3, 5]
    assert sorted(results.my_chunks(7, 0, 3) + results.my_chunks(7, 1, 3) + results.my_chunks(7, 2, 3)) == \
        list(range(7))
    assert results.chunk_plan(96, 20) == 5 and results.chunk_plan(100, 20) == 5


def test_process_share_and_merge_from_several_folders(teleport, reference, tmp_path):
    a = _sweep(teleport, tmp_path / "a", process_index=0, process_count=2)
    assert a is None  # chunks 1 and 3 are another process's
    b = _sweep(teleport, tmp_path / "b", process_index=1, process_count=2)
    assert b is None
    with pytest.raises(ValueError, match="missing"):
        jq.load(tmp_path / "a")
    assert jq.load([tmp_path / "a", tmp_path / "b"]).identical(reference)
    with pytest.raises(ValueError, match="process_index: must be < process_count"):
        _sweep(teleport, tmp_path / "c", process_index=2, process_count=2)
    with pytest.raises(ValueError, match="needs an output folder"):
        env, params = teleport
        jq.sweep(env, params, GRID, num_seeds=2, num_episodes=2, process_index=0, process_count=2)


def _cli(out, *extra):
    code = "import sys; from jaxqnav.cli import main; sys.exit(main(sys.argv[1:]))"
    return [sys.executable, "-c", code, "sweep", "--preset", "smoke", "--alpha", "0.1,0.5", "--gamma", "0.9,0.95",
            "--seeds", str(SEEDS), "--episodes", str(EPISODES), "--max-steps", "100", "--out", str(out),
            "--quiet", *extra]


def _reference_cli(teleport):
    env, params = teleport
    grid = {"alpha": [0.1, 0.5], "gamma": [0.9, 0.95], "epsilon": [0.1], "max_steps": [100]}
    return jq.sweep(env, params, grid, num_seeds=SEEDS, num_episodes=EPISODES, workers=0)


@pytest.mark.slow
def test_two_local_processes_share_one_folder(teleport, tmp_path):
    out = tmp_path / "shared"
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=1")
    procs = [subprocess.Popen(_cli(out, "--chunk-agents", "20", "--process-index", str(i), "--process-count", "2"),
                              env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for i in range(2)]
    for p in procs:
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
    merged = jq.load(out)
    expected = _reference_cli(teleport)
    for k in ("return", "length", "success", "collisions"):
        np.testing.assert_array_equal(merged[k].values, expected[k].values)


_DISTRIBUTED = """
import sys
import jax
jax.distributed.initialize(coordinator_address=sys.argv[1], num_processes=2, process_id=int(sys.argv[2]))
assert (jax.process_index(), jax.process_count()) == (int(sys.argv[2]), 2)
from jaxqnav import results
from jaxqnav.cli import main
write_chunk = results.SweepStore.write_chunk

def logged(self, i, arrays):  # which chunks this process computed
    with open(sys.argv[3], "a") as f:
        f.write(f"{i}\\n")
    return write_chunk(self, i, arrays)

results.SweepStore.write_chunk = logged
sys.exit(main(sys.argv[4:]))
"""


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_jax_distributed_processes_share_one_folder(teleport, tmp_path):
    """Two processes joined by jax.distributed.initialize (CPU, a localhost
    coordinator) run `jaxqnav sweep --out DIR` with no share flags: each takes
    the chunks of its jax.process_index(), and the merged Dataset is the
    single-process run's, bit for bit."""
    out = tmp_path / "shared"
    address = f"localhost:{_free_port()}"
    env = dict(os.environ, JAX_NUM_CPU_DEVICES="1", JAX_PLATFORMS="cpu")
    env.pop("XLA_FLAGS", None)
    argv = _cli(out, "--chunk-agents", "20")[3:]  # after [python, -c, code]
    logs = [tmp_path / f"process-{i}.txt" for i in range(2)]
    procs = [subprocess.Popen([sys.executable, "-c", _DISTRIBUTED, address, str(i), str(logs[i]), *argv], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for i in range(2)]
    for p in procs:
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
    # 96 agents in 5 chunks of 20: process p computed the chunks i % 2 == p, and only those
    assert [log.read_text().split() for log in logs] == [["0", "2", "4"], ["1", "3"]]
    merged = jq.load(out)
    expected = _reference_cli(teleport)
    for k in ("return", "length", "success", "collisions"):
        np.testing.assert_array_equal(merged[k].values, expected[k].values)
    if not merged.identical(expected):
        diffs = [k for k in merged.data_vars if not merged[k].identical(expected[k])]
        attrs = {k: (merged.attrs.get(k), expected.attrs.get(k)) for k in set(merged.attrs) | set(expected.attrs) if merged.attrs.get(k) != expected.attrs.get(k)}
        raise AssertionError(f"vars {diffs} attrs {attrs}")


@pytest.mark.slow
def test_kill_9_mid_run_then_resume_is_bit_identical(teleport, tmp_path):
    out = tmp_path / "killed"
    # 96 agents in 24 chunks of 4: enough chunks that the kill lands mid-run.
    proc = subprocess.Popen(_cli(out, "--chunk-agents", "4", "--episodes", "60"), stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    chunks = out / "chunks"
    deadline = time.time() + 240
    while time.time() < deadline:
        done = [n for n in os.listdir(chunks) if n.endswith(".sha256")] if chunks.exists() else []
        if len(done) >= 2 or proc.poll() is not None:
            break
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    finished = [n for n in os.listdir(chunks) if n.endswith(".sha256")]
    assert 1 <= len(finished) < 24, "the kill must land mid-run for this test to mean anything"
    resumed = subprocess.run(_cli(out, "--chunk-agents", "4", "--episodes", "60"), capture_output=True, text=True,
                             timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    env, params = teleport
    grid = {"alpha": [0.1, 0.5], "gamma": [0.9, 0.95], "epsilon": [0.1], "max_steps": [100]}
    expected = jq.sweep(env, params, grid, num_seeds=SEEDS, num_episodes=60, workers=0)
    loaded = jq.load(out)
    assert loaded.identical(expected)


def test_progress_bar_reports_chunks(teleport, tmp_path, capsys):
    _sweep(teleport, tmp_path / "s", progress=True)
    err = capsys.readouterr().err
    assert "agents" in err and "chunk 5/5" in err and "agent-steps/s" in err
    _sweep(teleport, tmp_path / "t", progress=False)
    assert capsys.readouterr().err == ""


def test_load_bad_paths(tmp_path):
    with pytest.raises(FileNotFoundError):
        jq.load(tmp_path / "nothing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="is not a sweep folder"):
        jq.load(tmp_path / "empty")


def test_load_single_file(reference, tmp_path):
    path = tmp_path / "x.nc"
    reference.to_netcdf(path)
    assert jq.load(path).equals(reference)


def test_chunks_of_another_sweep_are_never_taken(teleport, tmp_path):
    env, params = teleport
    out = tmp_path / "s"
    _sweep(teleport, out)
    os.remove(out / "sweep.json")  # as if an overwrite was interrupted
    with pytest.raises(ValueError, match="without a jaxqnav manifest"):
        jq.sweep(env, params, GRID, num_seeds=SEEDS, num_episodes=7, out=out, workers=0, chunk_agents=20)
    # a chunk file copied in from another sweep is recomputed, not used
    other = tmp_path / "o"
    jq.sweep(env, params, GRID, num_seeds=SEEDS, num_episodes=7, out=other, workers=0, chunk_agents=20)
    ds = jq.sweep(env, params, GRID, num_seeds=SEEDS, num_episodes=EPISODES, out=out, workers=0, chunk_agents=20,
                  overwrite=True)
    for suffix in ("", ".sha256"):
        name = "chunk-00001.nc" + suffix
        (out / "chunks" / name).write_bytes((other / "chunks" / name).read_bytes())
    with pytest.raises(ValueError, match=r"1 of 5 chunks missing or corrupt \(1\)"):
        jq.load(out)
    with pytest.warns(UserWarning, match="a chunk of another sweep"):
        again = _sweep(teleport, out)
    assert again.identical(ds)


def test_overwrite_keeps_other_results_in_the_folder(teleport, tmp_path):
    out = tmp_path / "results"
    out.mkdir()
    (out / "heatmap.nc").write_bytes(b"a heatmap")  # jaxqnav heatmap shares the default folder
    _sweep(teleport, out)
    ds = _sweep(teleport, out, overwrite=True)
    assert ds.sizes["seed"] == SEEDS and (out / "heatmap.nc").read_bytes() == b"a heatmap"


def test_malformed_manifest_is_a_clear_error(teleport, tmp_path):
    out = tmp_path / "s"
    _sweep(teleport, out)
    (out / "sweep.json").write_text("[]")
    with pytest.raises(ValueError, match="not a jaxqnav sweep manifest"):
        _sweep(teleport, out)
    with pytest.raises(ValueError, match="load: .*sweep.json"):
        jq.load(out)
    (out / "sweep.json").write_text("")
    with pytest.raises(ValueError, match="not a readable jaxqnav manifest"):
        jq.load(out)


def test_netcdf_runtime_error_is_a_resumable_oserror(teleport, reference, tmp_path, monkeypatch):
    out = tmp_path / "s"
    real = xr.Dataset.to_netcdf

    def hdf_error(self, path, *a, **k):
        raise RuntimeError("NetCDF: HDF error")

    monkeypatch.setattr(xr.Dataset, "to_netcdf", hdf_error)
    with pytest.raises(OSError, match="could not write chunk 0 .*HDF error.*resume"):
        _sweep(teleport, out)
    monkeypatch.setattr(xr.Dataset, "to_netcdf", real)
    assert _sweep(teleport, out).identical(reference)


@pytest.mark.slow
def test_keep_q_and_kinds_and_env_params_persist(teleport, tmp_path):
    env, params = teleport
    grid = {"exploration": ["epsilon_greedy", "boltzmann"], "max_steps": [30, 60], "reward_step": [-0.01, -0.05]}
    memory = jq.sweep(env, params, grid, num_seeds=3, num_episodes=4, keep_q=True, workers=0)
    disk = jq.sweep(env, params, grid, num_seeds=3, num_episodes=4, keep_q=True, workers=0, out=tmp_path / "s",
                    chunk_agents=5)
    assert disk.identical(memory) and jq.load(tmp_path / "s").identical(memory)
    assert list(disk["exploration"].values) == ["epsilon_greedy", "boltzmann"]


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--process-count", "2"], "give both or neither"),
        (["--process-index", "1"], "give both or neither"),
        (["--process-index", "2", "--process-count", "2"], "must be < --process-count"),
        (["--root-seed", str(2**70)], "--root-seed: must fit in 64 bits"),
    ],
)
def test_cli_share_and_seed_errors(tmp_path, argv, message, capsys):
    assert main(["sweep", "--preset", "smoke", "--out", str(tmp_path / "x")] + argv) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


def test_cli_memory_budget_must_be_finite(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["sweep", "--memory-budget", "inf"])
    assert exc.value.code == 2 and "finite" in capsys.readouterr().err


def test_agent_blocks_cover_a_chunk():
    from jaxqnav.sweeping import PROGRESS_MIN_AGENTS, _agent_blocks

    assert _agent_blocks(0, 100) == [(0, 100)]
    blocks = _agent_blocks(10, 10 + 3 * PROGRESS_MIN_AGENTS + 5)
    assert len(blocks) == 3 and blocks[0][0] == 10 and blocks[-1][1] == 10 + 3 * PROGRESS_MIN_AGENTS + 5
    assert all(a[1] == b[0] for a, b in zip(blocks, blocks[1:]))
    assert len(_agent_blocks(0, 10**6)) == 8
    # the native kernel's blocks are larger (it pays per call what the JAX path does, for faster steps)
    from jaxqnav.sweeping import NATIVE_PROGRESS_MIN_AGENTS

    assert _agent_blocks(0, 3 * PROGRESS_MIN_AGENTS, "native") == [(0, 3 * PROGRESS_MIN_AGENTS)]
    assert len(_agent_blocks(0, 2 * NATIVE_PROGRESS_MIN_AGENTS + 1, "native")) == 2


def test_blocks_inside_a_chunk_do_not_change_results(teleport, reference, tmp_path, monkeypatch):
    from jaxqnav import sweeping as sweep_module
    monkeypatch.setattr(sweep_module, "PROGRESS_MIN_AGENTS", 7)  # chunks of 20 run as blocks of 10
    monkeypatch.setattr(sweep_module, "NATIVE_PROGRESS_MIN_AGENTS", 7)  # on either backend
    assert _sweep(teleport, tmp_path / "s").identical(reference)


def _same_params(a, b):
    return all(np.array_equal(np.asarray(x), np.asarray(y), equal_nan=True)
               for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)))


@pytest.mark.parametrize("env_id", sorted(jq.registered()))
def test_make_from_rebuilds_every_registered_env(env_id):
    env, params = jq.make(env_id)
    rebuilt_env, rebuilt = jq.make_from(results.env_attrs(env, params))
    assert rebuilt_env == env and _same_params(rebuilt, params)


def test_make_from_a_sweep_dataset_and_its_cells(teleport, tmp_path):
    """From the Dataset (in memory and loaded from disk): the env and params
    the sweep ran, not just the registry id; a selected cell of an env-param
    sweep gives that cell's params. An unregistered env comes back through
    its class."""
    from jaxqnav.envs import GridSpec, GridWorld

    env, params = jq.make("TeleportGrid-10x10", n_obstacles=7, goal=(3, 8), reward_goal=2.0)
    ds = jq.sweep(env, params, {"reward_step": [-0.01, -0.05]}, num_seeds=1, num_episodes=1,
                  hp=jq.HParams(max_steps=3), out=tmp_path / "s", workers=0)
    results.save_netcdf(ds, str(tmp_path / "one.nc"))
    for source in (ds, jq.load(tmp_path / "s"), jq.load(tmp_path / "one.nc")):
        rebuilt_env, rebuilt = jq.make_from(source)
        assert rebuilt_env == env and _same_params(rebuilt, params)
    _, cell = jq.make_from(ds.sel(reward_step=-0.05))
    assert float(cell.reward_step) == np.float32(-0.05) and float(cell.reward_goal) == 2.0
    custom = GridWorld(GridSpec(height=4, width=6, n_obstacles=0, connectivity=8, motion="static"), name="mine")
    custom_params = custom.make_params(start=(0, 0), goal=(3, 5), obstacle_map="......\n.##...\n......\n......")
    attrs = results.env_attrs(custom, custom_params)
    assert attrs["env_class"] == "jaxqnav.envs.grid:GridWorld"
    rebuilt_env, rebuilt = jq.make_from(attrs)
    assert rebuilt_env == custom and _same_params(rebuilt, custom_params)


def test_make_from_refuses_what_cannot_be_rebuilt():
    env, params = jq.make("TeleportGrid-10x10")
    attrs = results.env_attrs(env, params)
    with pytest.raises(ValueError, match=r"attributes \['env_spec'\] are missing"):
        jq.make_from({k: v for k, v in attrs.items() if k != "env_spec"})
    with pytest.raises(ValueError, match="env_class: 'nowhere.module:World' is in module 'nowhere.module', which "
                                         "is not imported"):
        jq.make_from(dict(attrs, env_class="nowhere.module:World"))
    with pytest.raises(ValueError, match="env_spec/env_params: they do not rebuild"):
        jq.make_from(dict(attrs, env_spec='{"height": 1}'))


def test_chunk_claims_split_the_work_and_stale_ones_are_taken_over(tmp_path):
    """Two runs sharing a folder claim chunks (an exclusive chunk-i.nc.claim naming host and
    pid); a claim of a live process is respected, one whose process is gone is taken over."""
    import socket
    import subprocess as sp
    import sys as _sys

    import jaxqnav as jq
    from jaxqnav.results import SweepStore

    env, params = jq.make("TeleportGrid-10x10")
    kwargs = dict(grid={"alpha": [0.1, 0.5]}, num_seeds=4, num_episodes=5, hp=jq.HParams(max_steps=10),
                  chunk_agents=2, progress=False)
    reference = jq.sweep(env, params, **kwargs)
    out = str(tmp_path / "run")
    jq.sweep(env, params, **kwargs, out=str(tmp_path / "prep"))  # a manifest to open the store with
    import json as _json

    manifest = _json.loads((tmp_path / "prep" / "sweep.json").read_text())
    store = SweepStore.open(out, manifest)
    live = sp.Popen([_sys.executable, "-c", "import time; time.sleep(60)"])
    dead = sp.Popen([_sys.executable, "-c", "pass"])
    dead.wait()
    try:
        host = socket.gethostname()
        with open(store.chunk_path(1) + ".claim", "w") as f:
            f.write(f"{host} {live.pid}\n")
        with open(store.chunk_path(2) + ".claim", "w") as f:
            f.write(f"{host} {dead.pid}\n")
        assert store.claim_alive(1) and not store.claim_alive(2)
        assert not store.claim(1)  # a live run holds it
        assert store.claim(2)  # its run is gone: taken over
        store.release(2)
        live.kill()
        live.wait()
        assert store.claim(1)  # now its run is gone too
        store.release(1)
        # a sweep waits for a live claim and finishes once the chunk appears; a dead one it takes over
        with open(store.chunk_path(3) + ".claim", "w") as f:
            f.write(f"{host} {dead.pid}\n")
        ds = jq.sweep(env, params, **kwargs, out=out)
    finally:
        live.kill()
    for name in reference.data_vars:
        np.testing.assert_array_equal(ds[name].values, reference[name].values)
    assert not list((tmp_path / "run" / "chunks").glob("*.claim"))
