"""HParams: names to codes, validation of every field, dtypes."""

import numpy as np
import jax
import jax.numpy as jnp
import pytest

import jaxqnav as jq
from jaxqnav.hparams import Variant, hparams_as_arrays, validate_hparams, variant_of


def test_defaults_validate_and_convert():
    hp = jq.HParams()
    validate_hparams(hp)
    arrays = hparams_as_arrays(hp)
    assert arrays.alpha.dtype == jnp.float32 and arrays.max_steps.dtype == jnp.int32
    assert arrays.exploration.dtype == jnp.int32


def test_kind_names_become_codes():
    hp = jq.HParams(exploration="boltzmann", temperature_schedule="exponential", epsilon_schedule="linear")
    assert (hp.exploration, hp.temperature_schedule, hp.epsilon_schedule) == (1, 1, 2)
    with pytest.raises(ValueError, match="exploration: unknown kind 'softmax'"):
        jq.HParams(exploration="softmax")


def test_trace_options_become_codes_and_unknown_ones_are_refused():
    hp = jq.HParams(trace_decay="lambda", trace_reset="never", trace_cut="none")
    assert (hp.trace_decay, hp.trace_reset, hp.trace_cut) == (1, 1, 1)
    assert (jq.HParams().trace_decay, jq.HParams().trace_reset) == (0, 0)
    for field in ("trace_decay", "trace_reset"):
        with pytest.raises(ValueError, match=f"{field}: unknown kind 'sometimes'"):
            jq.HParams(**{field: "sometimes"})
        with pytest.raises(ValueError, match=f"{field}: 7 is outside the allowed range"):
            validate_hparams(jq.HParams(**{field: 7}))


def test_a_trace_decay_above_one_is_refused_with_the_reason():
    with pytest.raises(ValueError, match=r"lam: 1.01 is outside the allowed range \[0, 1\] .*grow geometrically"):
        validate_hparams(jq.HParams(lam=1.01, trace_decay="lambda"))


def test_is_a_pytree_that_vmaps():
    hp = hparams_as_arrays(jq.HParams(alpha=np.array([0.1, 0.2, 0.3])))
    out = jax.vmap(lambda h: h.alpha * 2, in_axes=(jq.HParams(**{f: (0 if f == "alpha" else None)
                                                                  for f in hp.__dataclass_fields__}),))(hp)
    np.testing.assert_allclose(out, [0.2, 0.4, 0.6])


@pytest.mark.parametrize(
    "field, value, allowed",
    [
        ("alpha", 0.0, r"\(0, 1\]"),
        ("alpha", 1.5, r"\(0, 1\]"),
        ("alpha", float("nan"), r"\(0, 1\]"),
        ("gamma", -0.1, r"\[0, 1\]"),
        ("gamma", 1.01, r"\[0, 1\]"),
        ("epsilon", 1.2, r"\[0, 1\]"),
        ("epsilon", -0.5, r"\[0, 1\]"),
        ("temperature", 0.0, "tau > 0"),
        ("temperature", -1.0, "tau > 0"),
        ("temperature", float("nan"), "not NaN"),
        ("max_steps", 0, "integers >= 1"),
        ("max_steps", 100.5, "integers >= 1"),
        ("epsilon_decay", 0.0, r"\(0, 1\]"),
        ("temperature_decay", 1.5, r"\(0, 1\]"),
        ("epsilon_decay_episodes", 0, "integers >= 1"),
        ("epsilon_end", 2.0, r"\[0, 1\]"),
        ("temperature_end", -1.0, r"\[0, inf\)"),
        ("q_init_low", float("inf"), "finite"),
    ],
)
def test_out_of_range_values_name_field_value_and_range(field, value, allowed):
    hp = jq.HParams(**{field: value})
    with pytest.raises(ValueError, match=rf"{field}: .*{allowed}"):
        validate_hparams(hp)


def test_non_numeric_values():
    with pytest.raises(ValueError, match="alpha: must be a number"):
        validate_hparams(jq.HParams(alpha="fast"))
    with pytest.raises(ValueError, match="max_steps: must be a number, not a boolean"):
        validate_hparams(jq.HParams(max_steps=True))


def test_q_init_range_order():
    with pytest.raises(ValueError, match="q_init_high: must be >= q_init_low"):
        validate_hparams(jq.HParams(q_init_low=1.0, q_init_high=0.0))


def test_arrays_are_checked_elementwise():
    with pytest.raises(ValueError, match="alpha: 0.0 is outside"):
        validate_hparams(jq.HParams(alpha=np.array([0.1, 0.0])))


def test_variant_of_concrete_and_traced():
    v = variant_of(jq.HParams())
    assert v.exploration == (0,) and v.epsilon_schedule == (0,) and not v.random_q_init
    v = variant_of(jq.HParams(exploration=np.array([0, 1]), q_init_high=1.0))
    assert v.exploration == (0, 1) and v.random_q_init
    seen = []
    jax.jit(lambda a: seen.append(variant_of(jq.HParams(alpha=a))) or a)(0.1)
    assert seen[0] == Variant()


def test_track_memory_kind():
    assert int(jq.HParams(track_memory="avoid_revisits").track_memory) == 1
    assert int(jq.HParams().track_memory) == 0
    with pytest.raises(ValueError, match="track_memory: unknown kind 'always'"):
        jq.HParams(track_memory="always")
    with pytest.raises(ValueError, match="track_memory: 2 is outside"):
        validate_hparams(jq.HParams(track_memory=2))
    assert not variant_of(jq.HParams()).track_memory
    assert variant_of(jq.HParams(track_memory=np.array([0, 1]))).track_memory
