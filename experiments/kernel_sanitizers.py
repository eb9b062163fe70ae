"""Run the native grid kernel once under AddressSanitizer and UndefinedBehaviorSanitizer.

Builds the kernel with ``-fsanitize=address,undefined`` (``JAXQNAV_KERNEL_SANITIZE=1``), runs
a child Python with libasan preloaded that trains small ragged batches on every supported
world and instruction set (including a batch that is not a multiple of the lane count and
agents with limit 0) and feeds the kernel's own checks bad sizes through the FFI, and reports
whether the sanitizers printed anything.

    python experiments/kernel_sanitizers.py
"""

from __future__ import annotations

import os
import subprocess
import sys

CHILD = r"""
import numpy as np, jax, jax.numpy as jnp
import jaxqnav as jq
from jaxqnav import kernels
from jaxqnav.hparams import hparams_as_arrays, variant_of
ok, why = kernels.available()
assert ok, why
print("library:", kernels.library_path())
m = np.zeros((6, 6), bool); m[2, 1:5] = True
worlds = {
    "teleport distinct": jq.make("TeleportGrid-10x10"),
    "teleport independent": jq.make("TeleportGrid-10x10", obstacle_overlap=True),
    "teleport dense 5x5": jq.make("TeleportGrid-10x10", height=5, width=5, n_obstacles=15, move_probability=0.5),
    "static 6x6": jq.make("TeleportGrid-10x10", motion="static", n_obstacles=0, height=6, width=6, obstacle_map=m),
    "marginal distinct": jq.make("TeleportGrid-10x10", obstacle_sampling="marginal"),
    "marginal independent": jq.make("TeleportGrid-10x10", obstacle_sampling="marginal", obstacle_overlap=True),
    "teleport 8-connected, no corner cutting": jq.make("TeleportGrid-10x10", connectivity=8,
                                                       diagonal_rule="no_corner_cutting"),
    "static 8-connected": jq.make("TeleportGrid-10x10", motion="static", n_obstacles=0, height=6, width=6,
                                  obstacle_map=m, connectivity=8, diagonal_rule="no_corner_cutting"),
    "teleport with walls": jq.make("TeleportGrid-10x10", height=6, width=6, n_obstacles=4, walls=True,
                                   obstacle_map=m),
    "wander (MiniGrid), cell+neighbours": jq.make("WanderGrid-10x10"),
    "wander (von Neumann) 8-connected": jq.make("WanderGrid-10x10", wander_rule="von_neumann", connectivity=8,
                                                observation="cell", n_obstacles=12),
    "teleport cell+neighbours": jq.make("TeleportGrid-10x10", observation="cell+neighbours"),
    "marginal 8-connected with walls": jq.make("TeleportGrid-10x10", height=6, width=6, n_obstacles=4, walls=True,
                                               obstacle_map=m, connectivity=8, obstacle_sampling="marginal"),
    "tabular FrozenLake 8x8 (slippery)": jq.envs.frozen_lake(["SFFFFFFF", "FFFFFFFF", "FFFHFFFF", "FFFFFHFF",
                                                            "FFFHFFFF", "FHHFFFHF", "FHFFHFHF", "FFFHFFFG"]),
}
for s_, a_, seed in ((37, 3, 1), (10, 7, 2), (5, 1, 3)):  # random tabular MDPs, dense rows
    g = np.random.default_rng(seed)
    p = g.random((s_, a_, s_)) + 1e-3
    term = np.arange(s_) == s_ - 1
    worlds[f"tabular random {s_} states x {a_} actions"] = jq.envs.tabular_mdp(
        p / p.sum(-1, keepdims=True), g.normal(size=(s_, a_)), np.eye(s_)[0], term)
rs = np.random.default_rng(0)
for b in (1, 13, 37):
    # epsilon schedules (the [B, E] table) and a random Q init mixed with constant ones
    hp = hparams_as_arrays(jq.HParams(alpha=rs.choice([0.1, 0.5], b).astype(np.float32), epsilon=0.8,
                                      max_steps=rs.choice([1, 30], b).astype(np.int32),
                                      epsilon_schedule=rs.choice([0, 1, 2], b), epsilon_end=0.05,
                                      epsilon_decay_episodes=5, q_init_low=0.0,
                                      q_init_high=rs.choice([0.0, 1.0], b).astype(np.float32)))
    keys = jax.random.split(jax.random.key(b), b)
    limits = rs.integers(0, 9, b).astype(np.int32)
    for name, (env, params) in worlds.items():
        for isa in ("portable", "avx2", "avx512"):
            out = kernels.run_agents_native(env, params, hp, keys, limits, num_episodes=8, isa=isa, threads=2)
            jax.block_until_ready(out)
            lean = kernels.run_agents_native(env, params, hp, keys, limits, num_episodes=8, isa=isa, threads=2,
                                             variant=variant_of(hp)._replace(q_mean=False),
                                             keep_q=False)  # the per-thread tables
            jax.block_until_ready(lean.metrics)
            snaps = kernels.run_agents_native(env, params, hp, keys, limits, num_episodes=8, isa=isa, threads=2,
                                              variant=variant_of(hp)._replace(snapshots=(2, 5)))  # some past a limit
            jax.block_until_ready(snaps.q_mean_snapshots)
        print(f"B={b} {name}: ran on every isa, {int(np.asarray(out.metrics['length']).sum())} steps")
# the kernel's own checks (bypassing the Python validation): an error, not a crash
call = jax.ffi.ffi_call(kernels.TARGET_NAME, (jax.ShapeDtypeStruct((4, 100, 4), jnp.float32),
                        jax.ShapeDtypeStruct((4, 100, 4), jnp.float32), jax.ShapeDtypeStruct((4, 3, 4), jnp.int32),
                        jax.ShapeDtypeStruct((0,), jnp.float32), jax.ShapeDtypeStruct((0,), jnp.float32)))
bad = dict(height=np.int64(10), width=np.int64(10), n_obstacles=np.int64(20), motion=np.int64(1), overlap=np.int64(0),
           fma=np.int64(15), isa=np.int64(0), threads=np.int64(1), sampling=np.int64(0), blocked_threshold=np.int64(0),
           random_init=np.int64(0), n_actions=np.int64(4), no_corner_cutting=np.int64(0), walls=np.int64(0),
           neighbours=np.int64(0), minigrid=np.int64(0))
for label, fparams, iparams, eps in (
        ("short fparams", jnp.zeros((4, 9), jnp.float32), jnp.zeros((4, 4), jnp.int32), jnp.zeros((0,), jnp.float32)),
        ("goal off the grid", jnp.zeros((4, 10), jnp.float32), jnp.tile(jnp.array([[10, 3, 0, 100]], jnp.int32), (4, 1)),
         jnp.zeros((0,), jnp.float32)),
        ("short epsilon table", jnp.zeros((4, 10), jnp.float32), jnp.tile(jnp.array([[10, 3, 0, 99]], jnp.int32), (4, 1)),
         jnp.zeros((4, 2), jnp.float32))):
    try:
        jax.block_until_ready(call(jnp.zeros((4, 2), jnp.uint32), fparams, iparams, jnp.zeros((4, 1), jnp.uint8), eps,
                                   jnp.zeros((0,), jnp.int32), **bad))
        print(label, ": NOT REFUSED")
    except Exception as e:
        print(label, ": refused:", str(e).splitlines()[0][:120])
tab_call = jax.ffi.ffi_call(kernels.TABULAR_TARGET_NAME, (jax.ShapeDtypeStruct((4, 16, 4), jnp.float32),
                            jax.ShapeDtypeStruct((4, 16, 4), jnp.float32), jax.ShapeDtypeStruct((4, 3, 4), jnp.int32),
                            jax.ShapeDtypeStruct((0,), jnp.float32), jax.ShapeDtypeStruct((0,), jnp.float32)))
tab_attrs = dict(num_states=np.int64(16), n_actions=np.int64(4), fma=np.int64(15), isa=np.int64(0), threads=np.int64(1),
                 random_init=np.int64(0))
for label, cdf in (("short tabular cdf", jnp.zeros((65, 16), jnp.float32)), ):
    try:
        jax.block_until_ready(tab_call(jnp.zeros((4, 2), jnp.uint32), jnp.zeros((4, 10), jnp.float32),
                                       jnp.tile(jnp.array([[10, 3, 0, 0]], jnp.int32), (4, 1)), cdf,
                                       jnp.zeros((16 * 4 * 16,), jnp.float32), jnp.zeros((16,), jnp.int32),
                                       jnp.zeros((0,), jnp.float32), jnp.zeros((0,), jnp.int32), **tab_attrs))
        print(label, ": NOT REFUSED")
    except Exception as e:
        print(label, ": refused:", str(e).splitlines()[0][:120])
print("word probe:", kernels.word_rate(23, agents=37, steps=3, threads=2) > 0)
print("done")
"""


def main() -> int:
    libasan = subprocess.run(["g++", "-print-file-name=libasan.so"], capture_output=True, text=True).stdout.strip()
    libubsan = subprocess.run(["g++", "-print-file-name=libubsan.so"], capture_output=True, text=True).stdout.strip()
    env = dict(os.environ, JAXQNAV_KERNEL_SANITIZE="1", LD_PRELOAD=f"{libasan} {libubsan}",
               ASAN_OPTIONS="detect_leaks=0:abort_on_error=1", UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1")
    print("command:", " ".join([os.path.basename(sys.executable)] + sys.argv))
    print("LD_PRELOAD:", env["LD_PRELOAD"])
    done = subprocess.run([sys.executable, "-c", CHILD], env=env, capture_output=True, text=True)
    print(done.stdout)
    reports = [line for line in done.stderr.splitlines()
               if "AddressSanitizer" in line or "runtime error" in line or "UndefinedBehaviorSanitizer" in line]
    if done.returncode != 0 or reports or "done" not in done.stdout:
        print(f"FAILED (exit {done.returncode}):\n" + "\n".join(reports or done.stderr.splitlines()[-30:]))
        return 1
    print("no sanitizer reports")
    return 0


if __name__ == "__main__":
    sys.exit(main())
