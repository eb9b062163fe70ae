"""jaxqnav.metadata: every file jaxqnav writes describes itself, and round-trips."""

import json
import os
import subprocess

import numpy as np
import pytest
import xarray as xr

import jaxqnav as jq
from jaxqnav import metadata
from jaxqnav.results import save_netcdf

# attributes that hold JSON (parsed back in the tests)
JSON_ATTRS = ("env_spec", "env_params", "base_hparams", "hparams", "masked_unreachable_goals", "policies_meaning",
              "root_key_data")


def _check_described(path, command):
    ds = xr.open_dataset(path, engine="netcdf4")
    try:
        for name in list(ds.data_vars) + list(ds.coords):
            assert ds[name].attrs.get("long_name") and "units" in ds[name].attrs, name
        assert ds.attrs["Conventions"] == "CF-1.10"
        assert command in ds.attrs["history"] and ds.attrs["history"].count("\n") == 0
        import jax
        import jaxlib

        assert (ds.attrs["jax_version"], ds.attrs["jaxlib_version"], ds.attrs["numpy_version"]) == \
            (jax.__version__, jaxlib.__version__, np.__version__)
        assert ds.attrs["jaxqnav_version"] == jq.__version__
        parsed = {k: json.loads(ds.attrs[k]) for k in JSON_ATTRS if k in ds.attrs}
        assert {"env_spec", "env_params"} <= set(parsed)
        return ds.load(), parsed
    finally:
        ds.close()


def test_a_sweep_file_describes_itself(tmp_path):
    env, params = jq.make("TeleportGrid-10x10")
    ds = jq.sweep(env, params, grid={"alpha": [0.1, 0.5]}, num_seeds=2, num_episodes=5,
                  hp=jq.HParams(max_steps=10), keep_q=True, progress=False)
    save_netcdf(ds, str(tmp_path / "s.nc"), command="jaxqnav sweep --test")
    back, parsed = _check_described(str(tmp_path / "s.nc"), "jaxqnav sweep --test")
    assert back["length"].attrs["units"] == "steps" and back["alpha"].attrs["units"] == "1"
    assert back["q_mean"].attrs["units"] == "reward" and parsed["base_hparams"]["max_steps"] == 10
    np.testing.assert_array_equal(back["success"].values, ds["success"].values)
    env2, params2 = jq.make_from(back)
    assert env2 == env
    # writing it again appends a line to its history
    save_netcdf(back, str(tmp_path / "t.nc"), command="again")
    with xr.open_dataset(tmp_path / "t.nc") as again:
        lines = again.attrs["history"].split("\n")
    assert len(lines) == 2 and "jaxqnav sweep --test" in lines[0] and "again" in lines[1]


def test_a_heatmap_file_describes_itself_and_rebuilds_its_world(tmp_path):
    env, params = jq.make("TeleportGrid-10x10", n_obstacles=4)
    ds = jq.success_heatmap(env, params, max_steps=(6,), num_seeds=2, num_episodes=5, num_trials=20,
                            policies=("random", "optimal"))
    save_netcdf(ds, str(tmp_path / "h.nc"), compress=False, command="jaxqnav heatmap --test")
    back, parsed = _check_described(str(tmp_path / "h.nc"), "jaxqnav heatmap --test")
    assert parsed["hparams"]["alpha"] == pytest.approx(jq.HParams().alpha)
    assert set(parsed["policies_meaning"]) == {"random", "optimal"}
    env2, params2 = jq.make_from(back)
    assert env2 == env and np.array_equal(np.asarray(params2.goal), np.asarray(params.goal))


def test_git_revision_is_the_checkouts():
    root = os.path.dirname(os.path.dirname(os.path.abspath(metadata.__file__)))
    if not os.path.exists(os.path.join(root, ".git")):
        assert metadata.git_revision() == ""  # an installed copy names no revision
        return
    head = subprocess.run(["git", "-C", root, "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
    assert metadata.git_revision().split("+")[0] == head
    assert metadata.provenance("x")["git_revision"] == metadata.git_revision()


@pytest.mark.slow
def test_the_cli_files_round_trip(tmp_path):
    import sys

    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "jaxqnav.cli", "sweep", "--preset", "smoke", "--out", str(out), "-q"]
    assert subprocess.run(cmd, capture_output=True, timeout=600).returncode == 0
    _check_described(str(out / "sweep.nc"), "jaxqnav sweep --preset smoke")
    cmd = [sys.executable, "-m", "jaxqnav.cli", "heatmap", "--quick", "--policies", "random,optimal",
           "--out", str(out), "-q"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    back, _ = _check_described(str(out / "heatmap.nc"), "jaxqnav heatmap --quick")
    assert jq.make_from(back)[0].name == "TeleportGrid-10x10-v0"
