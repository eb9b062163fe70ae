"""runner: the batch plan (one program per sweep) and the memory each agent is
budgeted, checked against XLA's own accounting of the compiled program."""

import numpy as np
import jax.numpy as jnp
import pytest

import jaxqnav as jq
from jaxqnav import runner
from jaxqnav.hparams import HParams, hparams_as_arrays, variant_of


@pytest.mark.parametrize("env_id, hp, keep_q", [
    ("TeleportGrid-10x10", HParams(), True),
    ("TeleportGrid-10x10", HParams(), False),
    ("TeleportGrid-10x10", HParams(lam=0.5), True),
    ("StreetGraph-Irregular", HParams(), True),
], ids=["grid", "grid-no-q", "grid-traces", "street"])
def test_bytes_per_agent_bounds_what_xla_allocates(env_id, hp, keep_q):
    """For a call of one tile (where the carried state of every agent is live
    at once) XLA's arguments + outputs + temporaries per agent stay below the
    budgeted bytes, Q(lambda) traces included, and within 3x of them."""
    env, params = jq.make(env_id)
    episodes, tile = 20, 32
    variant = variant_of(hp)._replace(q_mean=keep_q)
    fn, _ = runner.compiled_runner(env, episodes, variant, 8, tile, 1)
    batch = hparams_as_arrays(HParams(**{f: np.full(tile, np.asarray(getattr(hp, f))) for f in
                                         HParams.__dataclass_fields__}))
    compiled = fn.lower(params, {}, batch, np.zeros((tile, 2), np.uint32), jnp.full(tile, episodes)).compile()
    stats = compiled.memory_analysis()
    measured = (stats.argument_size_in_bytes + stats.output_size_in_bytes + stats.temp_size_in_bytes) / tile
    budgeted = runner.bytes_per_agent(env, episodes, keep_q, params=params, variant=variant)
    assert measured <= budgeted <= 3 * measured, (measured, budgeted)


def test_traces_are_budgeted():
    env, params = jq.make("TeleportGrid-10x10")
    plain = runner.bytes_per_agent(env, 10, params=params, variant=variant_of(HParams(lam=0.0)))
    traced = runner.bytes_per_agent(env, 10, params=params, variant=variant_of(HParams(lam=0.5)))
    assert traced - plain == 2 * env.num_states * env.num_actions * 4  # the carried [S, A] traces, twice


def test_plan_fills_tiles_and_keeps_the_budget():
    env, params = jq.make("TeleportGrid-10x10")
    variant = variant_of(HParams())
    per_agent = runner.bytes_per_agent(env, 10, params=params, variant=variant)
    plan = runner.plan_batch(env, params, 10, variant, max_agents=1000, tile=64, devices=1, block_steps=8,
                             budget=per_agent * 300)
    assert (plan.tile, plan.n_devices) == (64, 1)
    assert plan.call_agents == 256  # the most whole tiles within 300 agents' bytes
    small = runner.plan_batch(env, params, 10, variant, max_agents=5, tile=64, devices=1, block_steps=8,
                              budget=per_agent * 300)
    assert small.tile == 5 and small.call_agents == 5  # a small batch is one tile, not a padded 64
    assert runner.plan_batch(env, params, 10, variant, max_agents=1, tile=64, devices=1, block_steps=8,
                             budget=10 ** 9).tile == 2  # never below MIN_BATCH
