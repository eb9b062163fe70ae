"""CPU device configuration: importing jaxqnav changes nothing; use_cpu_cores sets
JAX's public jax_num_cpu_devices option unless the user chose a count."""

import os
import subprocess
import sys

import jax
import pytest

import jaxqnav
from jaxqnav._devices import usable_cores


def _in_subprocess(code, **env_changes):
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "JAX_NUM_CPU_DEVICES")}
    env.update(env_changes)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    return out.stdout.strip().splitlines()[-1]


def test_import_has_no_side_effects():
    code = ("import os, jaxqnav, jax; print(repr(os.environ.get('XLA_FLAGS')), jax.config.jax_num_cpu_devices, "
            "len(jax.devices()))")
    assert _in_subprocess(code) == "None -1 1"


def test_use_cpu_cores_gives_one_device_per_core():
    if usable_cores() < 2:
        pytest.skip("one usable core: one device either way")
    code = "import jaxqnav, jax; n = jaxqnav.use_cpu_cores(); print(n, len(jax.devices()))"
    assert _in_subprocess(code) == f"{usable_cores()} {usable_cores()}"


@pytest.mark.parametrize("env_change", [{"XLA_FLAGS": "--xla_force_host_platform_device_count=3"},
                                        {"JAX_NUM_CPU_DEVICES": "3"}])
def test_a_count_the_user_chose_is_respected(env_change):
    code = "import jaxqnav, jax; n = jaxqnav.use_cpu_cores(); print(n, len(jax.devices()))"
    assert _in_subprocess(code, **env_change) == "3 3"


def test_an_explicit_count_wins():
    code = "import jaxqnav, jax; n = jaxqnav.use_cpu_cores(5); print(n, len(jax.devices()))"
    assert _in_subprocess(code, JAX_NUM_CPU_DEVICES="3") == "5 5"


def test_after_jax_started_it_changes_nothing():
    code = ("import jax, jax.numpy as jnp; jnp.zeros(1).block_until_ready(); import jaxqnav; "
            "n = jaxqnav.use_cpu_cores(4); print(n, len(jax.devices()))")
    assert _in_subprocess(code) == "1 1"


@pytest.mark.parametrize("bad", [0, -1, 1.5, True, "2"])
def test_bad_count_is_refused(bad):
    with pytest.raises(ValueError, match="count"):
        jaxqnav.use_cpu_cores(bad)


def test_this_process_has_the_devices():
    if usable_cores() < 2:
        pytest.skip("one usable core")
    if "JAX_NUM_CPU_DEVICES" in os.environ or "device_count" in os.environ.get("XLA_FLAGS", ""):
        pytest.skip("the test run chose its own device count")
    assert len(jax.devices()) == usable_cores()
