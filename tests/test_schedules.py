"""Schedules equal optax's where optax applies, and accept traced parameters."""

import numpy as np
import jax
import jax.numpy as jnp
import optax
import pytest

from jaxqnav.learning import schedules as sch


def test_exponential_matches_optax():
    ours = sch.exponential_schedule(25.0, 0.95, 0.5)
    ref = optax.exponential_decay(25.0, transition_steps=1, decay_rate=0.95, end_value=0.5)
    counts = jnp.arange(200)
    np.testing.assert_allclose(jax.vmap(ours)(counts), jax.vmap(ref)(counts), rtol=1e-5)


def test_linear_matches_optax():
    ours = sch.linear_schedule(1.0, 0.05, 100)
    ref = optax.linear_schedule(1.0, 0.05, 100)
    counts = jnp.arange(300)
    np.testing.assert_allclose(jax.vmap(ours)(counts), jax.vmap(ref)(counts), rtol=1e-5, atol=1e-7)


def test_constant():
    assert float(sch.constant_schedule(0.3)(17)) == pytest.approx(0.3)


def test_traced_parameters_and_kind_selection():
    @jax.jit
    def values(kind, init, end, decay, n, count):
        return sch.schedule_value(kind, init, end, decay, n, count)

    assert float(values(sch.CONSTANT, 0.5, 0.0, 0.9, 10, 5)) == pytest.approx(0.5)
    assert float(values(sch.EXPONENTIAL, 0.5, 0.0, 0.9, 10, 2)) == pytest.approx(0.5 * 0.81)
    assert float(values(sch.LINEAR, 0.5, 0.1, 0.9, 10, 5)) == pytest.approx(0.3)
    assert float(values(sch.LINEAR, 0.5, 0.1, 0.9, 10, 50)) == pytest.approx(0.1)
    # vmapped over kinds and parameters at once
    out = jax.vmap(values)(jnp.array([0, 1, 2]), jnp.array([1.0, 1.0, 1.0]), jnp.zeros(3),
                           jnp.array([0.5, 0.5, 0.5]), jnp.array([4, 4, 4]), jnp.array([2, 2, 2]))
    np.testing.assert_allclose(out, [1.0, 0.25, 0.5])


def primitive_names(closed_jaxpr) -> set:
    """Every primitive of a jaxpr, nested jaxprs (jit, where) included."""
    names = set()

    def visit(jaxpr):
        for eqn in jaxpr.eqns:
            names.add(eqn.primitive.name)
            for value in eqn.params.values():
                for sub in value if isinstance(value, (list, tuple)) else (value,):
                    if hasattr(sub, "jaxpr") and hasattr(sub.jaxpr, "eqns"):
                        visit(sub.jaxpr)
                    elif hasattr(sub, "eqns"):
                        visit(sub)

    visit(closed_jaxpr.jaxpr)
    return names


def _primitives(kinds):
    return primitive_names(jax.make_jaxpr(
        lambda kind, count: sch.schedule_value(kind, 2.0, 0.1, 0.5, 3.0, count, kinds=kinds))(jnp.int32(0),
                                                                                            jnp.int32(1)))


def test_restricted_kinds_compile_only_those():
    """What is traced: the exponential alone has its power and no division
    and no select on the kind; the linear alone its division and no power;
    all three kinds need both and the selects between them."""
    exponential = _primitives((sch.EXPONENTIAL,))
    assert "pow" in exponential and "div" not in exponential and "select_n" not in exponential
    linear = _primitives((sch.LINEAR,))
    assert "div" in linear and "pow" not in linear and "select_n" not in linear
    constant = _primitives((sch.CONSTANT,))
    assert not {"pow", "div", "select_n"} & constant
    every = _primitives((sch.CONSTANT, sch.EXPONENTIAL, sch.LINEAR))
    assert {"pow", "div", "select_n"} <= every
    # and the restricted program computes its kind
    value = sch.schedule_value(sch.EXPONENTIAL, 2.0, 0.0, 0.5, 3, 1, kinds=(sch.EXPONENTIAL,))
    assert float(value) == pytest.approx(1.0)


def test_the_trainer_traces_only_the_kinds_a_batch_holds():
    """variant_of reads the kinds present; the trainer's action selection then
    traces the Boltzmann sampler's exp only when a Boltzmann agent is there."""
    from jaxqnav import rng
    from jaxqnav.hparams import HParams, hparams_as_arrays, variant_of
    from jaxqnav.training import select_action

    def prims(hp):
        variant = variant_of(hp)
        arrays = hparams_as_arrays(hp)
        key = rng.words_key(jnp.uint32(1), jnp.uint32(2))
        return primitive_names(jax.make_jaxpr(
            lambda h: select_action(key, jnp.zeros(4), h, jnp.int32(3), variant))(arrays))

    assert "exp" not in prims(HParams(exploration="epsilon_greedy"))
    assert "pow" not in prims(HParams(exploration="epsilon_greedy", epsilon_schedule="constant"))
    assert "exp" in prims(HParams(exploration="boltzmann"))
    assert "pow" in prims(HParams(exploration="epsilon_greedy", epsilon_schedule="exponential"))


@pytest.mark.parametrize("kind", ["constant", "exponential", "linear"])
def test_schedules_equal_the_numpy_formulas(kind):
    """schedule_value against the formulas written out in tests/reference.py,
    over counts and parameters."""
    from reference import np_schedule

    code = sch.SCHEDULE_KINDS[kind]
    fn = jax.jit(jax.vmap(lambda i, e, d, n, c: sch.schedule_value(code, i, e, d, n, c)))
    gen = np.random.default_rng(code)
    m = 500
    init, end = gen.uniform(0, 30, m), gen.uniform(0, 1, m)
    decay, length, count = gen.uniform(0.5, 1.0, m), gen.integers(1, 300, m), gen.integers(0, 600, m)
    ours = np.asarray(fn(*(jnp.asarray(x, jnp.float32) for x in (init, end, decay, length)), jnp.asarray(count)))
    ref = np.array([np_schedule(kind, *args) for args in zip(init, end, decay, length, count)])
    np.testing.assert_allclose(ours, ref, rtol=2e-5, atol=1e-6)
