"""The update-rule contract (jaxqnav.learning.contract, jaxqnav.learning.rules):
every registered rule, run by the trainer, against its NumPy reference, on a
world whose episodes end in two terminal states (a hole and a goal) or at
the horizon, from a non-zero initial table; rules mixed in one sweep; the
registry and bad input."""

import numpy as np
import jax
import jax.numpy as jnp
import pytest

import jaxqnav as jq
from jaxqnav import rng
from jaxqnav.learning import contract, rules

from reference import RefTabular, one_step_td, watkins_q_lambda

# A 7-state, 3-action MDP drawn once, with every probability a multiple of
# 1/8 (exact in float32, so the cumulative sums the samplers invert are the
# same in any order) and rewards on a grid of 1/16. State 5 is a hole
# (terminal, -1 on entry), state 6 the goal (terminal, +1 on entry).
S, A, HOLE, GOAL = 7, 3, 5, 6
_gen = np.random.default_rng(21)
_P_DRAW = [0.21, 0.21, 0.21, 0.21, 0.1, 0.03, 0.03]  # terminal states are rarer targets
TRANSITIONS = np.stack([np.stack([np.bincount(_gen.choice(S, size=8, p=_P_DRAW), minlength=S) / 8.0
                                  for _ in range(A)]) for _ in range(S)]).astype(np.float32)
REWARDS = np.broadcast_to((_gen.integers(-4, 2, size=(S, A, 1)) / 16.0), (S, A, S)).copy().astype(np.float32)
REWARDS[:, :, HOLE] = -1.0
REWARDS[:, :, GOAL] = 1.0
START = np.array([0.5, 0.5, 0, 0, 0, 0, 0], np.float32)
TERMINAL = np.zeros(S, bool)
TERMINAL[[HOLE, GOAL]] = True
GOALS = np.zeros(S, bool)
GOALS[GOAL] = True
KEY_WORDS = (np.uint32(0x2545F491), np.uint32(0x9E3779B9))
EPISODES, HORIZON, Q_INIT = 40, 10, 0.5


@pytest.fixture(scope="module")
def world():
    return jq.envs.tabular_mdp(TRANSITIONS, REWARDS, START, TERMINAL, goal=GOALS)


def _ref_env():
    return RefTabular(TRANSITIONS, REWARDS, START, TERMINAL, KEY_WORDS, goal=GOALS)


def _train(world, **hp):
    env, params = world
    key = rng.words_key(jnp.uint32(KEY_WORDS[0]), jnp.uint32(KEY_WORDS[1]))
    hp = jq.HParams(alpha=0.4, gamma=0.9, max_steps=HORIZON, q_init_low=Q_INIT, q_init_high=Q_INIT, **hp)
    return jq.train(env, params, hp, key, num_episodes=EPISODES)


def _assert_same(out, q, lengths, returns, successes=None):
    assert np.array_equal(np.asarray(out.metrics["length"]), lengths)
    if successes is not None:
        assert np.array_equal(np.asarray(out.metrics["success"]), successes)
    np.testing.assert_allclose(np.asarray(out.metrics["return"]), returns, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.asarray(out.q), q, rtol=1e-5, atol=1e-6)


EXPLORATIONS = [dict(exploration="epsilon_greedy", epsilon=0.3),
                dict(exploration="epsilon_greedy", epsilon=0.8, epsilon_schedule="exponential", epsilon_decay=0.9,
                     epsilon_end=0.05),
                dict(exploration="boltzmann", temperature=0.3)]


@pytest.mark.parametrize("rule", [r.name for r in rules.RULES])
@pytest.mark.parametrize("explore", EXPLORATIONS, ids=["eps", "eps-exp", "boltzmann"])
def test_every_rule_equals_its_numpy_reference(world, rule, explore):
    """A registered rule without a reference in tests/reference.py fails here
    (the reference raises on an unknown name)."""
    out = _train(world, rule=rule, **explore)
    kind = explore.get("epsilon_schedule", "constant")
    schedule = (kind, explore.get("epsilon_end"), explore.get("epsilon_decay"), None)
    q, lengths, returns, successes = one_step_td(
        _ref_env(), KEY_WORDS, EPISODES, rule=rule, alpha=0.4, gamma=0.9, max_steps=HORIZON,
        exploration=explore["exploration"], epsilon=explore.get("epsilon", 0.1),
        temperature=explore.get("temperature", 1.0), schedule=schedule, q_init=Q_INIT)
    _assert_same(out, q, lengths, returns, successes)
    # the world exercises what the rules differ on: both terminal states and the horizon
    assert successes.any() and (~successes & (lengths < HORIZON)).any() and (lengths == HORIZON).any()


@pytest.mark.parametrize("case", [
    dict(lam=0.7),
    dict(lam=0.7, traces="accumulating"),
    dict(lam=0.7, trace_cut="none"),
    dict(lam=0.6, trace_decay="lambda", trace_reset="never"),
    # seed 000's Steps 5-6 as written: e(s, a) <- 1, no decay, no cut, e = 0 once
    dict(lam=1.0, trace_decay="lambda", trace_cut="none", trace_reset="never"),
], ids=["watkins", "accumulating", "no-cut", "lambda-decay-never-reset", "seed000-literal"])
def test_q_lambda_equals_the_numpy_watkins_box(world, case):
    out = _train(world, epsilon=0.3, **case)
    q, lengths, returns = watkins_q_lambda(
        _ref_env(), KEY_WORDS, EPISODES, alpha=0.4, gamma=0.9, lam=case["lam"], max_steps=HORIZON,
        exploration="epsilon_greedy", epsilon=0.3, traces=case.get("traces", "replacing"),
        cut=case.get("trace_cut", "watkins") == "watkins", decay=case.get("trace_decay", "gamma_lambda"),
        reset=case.get("trace_reset", "episode"), q_init=Q_INIT)
    _assert_same(out, q, lengths, returns)


def test_rules_differ_on_this_world(world):
    """The world tells the rules apart (else the comparisons above would not
    show that each rule is the one it claims to be)."""
    tables = [np.asarray(_train(world, rule=r.name, epsilon=0.3).q) for r in rules.RULES]
    for i in range(len(tables)):
        for j in range(i):
            assert not np.allclose(tables[i], tables[j], atol=1e-4), (rules.RULES[i].name, rules.RULES[j].name)


@pytest.mark.slow
def test_rules_mixed_in_one_sweep_equal_each_run_alone(teleport):
    env, params = teleport
    kw = dict(num_seeds=3, num_episodes=12, keep_q=True, greedy_success=False, hp=jq.HParams(max_steps=40,
                                                                                              epsilon=0.3))
    names = [r.name for r in rules.RULES]
    mixed = jq.sweep(env, params, grid={"rule": names, "exploration": ["epsilon_greedy", "boltzmann"]}, **kw)
    for name in names:
        for kind in ("epsilon_greedy", "boltzmann"):
            alone = jq.sweep(env, params, grid={"rule": [name], "exploration": [kind]}, **kw)
            for k in ("q", "q_mean", "return", "length"):
                a = mixed[k].sel(rule=name, exploration=kind).values
                b = alone[k].sel(rule=name, exploration=kind).values
                assert np.array_equal(a, b), (name, kind, k)


def test_registry_and_contract():
    assert [r.name for r in rules.RULES] == list(rules.RULE_KINDS)
    for rule in rules.RULES:
        assert isinstance(rule, contract.UpdateRule)
        contract.check_rule(rule)
        assert rules.rule_named(rule.name) is rule
    assert rules.RULE_KINDS["q_learning"] == 0  # stored results keep their meaning
    assert jq.HParams().rule == rules.Q_LEARNING
    with pytest.raises(ValueError, match="rule: unknown rule 'sarsaa'"):
        rules.rule_named("sarsaa")

    class Incomplete:
        name = "half"
        reads = frozenset({"s_t"})
        traces = False
        citation = ""

    with pytest.raises(TypeError, match="missing \\['td_error'\\]"):
        contract.check_rule(Incomplete())
    Incomplete.td_error = lambda self, t: t.r_t
    with pytest.raises(TypeError, match="unknown transition fields \\['s_t'\\]"):
        contract.check_rule(Incomplete())


def test_td_errors_by_hand():
    t = contract.Transition(q_tm1_a=jnp.float32(2.0), r_t=jnp.float32(1.0), discount_t=jnp.float32(0.9),
                            q_t=jnp.array([1.0, 3.0, -1.0]), a_t=jnp.int32(2),
                            probs_t=jnp.array([0.25, 0.5, 0.25]))
    # Q-learning: 1 + 0.9 * 3 - 2 = 1.7; SARSA: 1 + 0.9 * (-1) - 2 = -1.9;
    # expected SARSA: 1 + 0.9 * (0.25 + 1.5 - 0.25) - 2 = 0.35
    expected = {"q_learning": 1.7, "sarsa": -1.9, "expected_sarsa": 0.35}
    for name, value in expected.items():
        rule = rules.rule_named(name)
        assert float(rule.td_error(t)) == pytest.approx(value, abs=1e-6)
        assert float(jax.jit(rule.td_error)(t)) == pytest.approx(value, abs=1e-6)
        code = jnp.int32(rules.RULE_KINDS[name])
        assert float(rules.td_error(code, t, tuple(rules.RULE_KINDS.values()))) == pytest.approx(value, abs=1e-6)
    # terminal: no bootstrap for any rule
    for rule in rules.RULES:
        assert float(rule.td_error(t._replace(discount_t=jnp.float32(0.0)))) == pytest.approx(-1.0)


@pytest.mark.parametrize("bad, field", [
    (dict(rule="sarsa", lam=0.5), "lam: 0.5 needs eligibility traces, which rule 'sarsa'"),
    (dict(rule="expected_sarsa", lam=0.2), "lam: 0.2 needs eligibility traces, which rule 'expected_sarsa'"),
    (dict(rule="sarsa", track_memory="avoid_revisits"), "track_memory: 'avoid_revisits' is implemented for rule"),
    (dict(rule="sarsa_lambda"), "rule: unknown kind 'sarsa_lambda'"),
    (dict(rule=7), "rule: 7 is outside the allowed range"),
])
def test_bad_rule_options_are_refused_before_compiling(teleport, bad, field):
    env, params = teleport
    with pytest.raises(ValueError, match=field):
        jq.train(env, params, jq.HParams(**bad), jax.random.key(0), 2)


def test_bad_rule_in_a_sweep_grid(teleport):
    env, params = teleport
    with pytest.raises(ValueError, match="lam: 0.5 needs eligibility traces"):
        jq.sweep(env, params, grid={"rule": ["q_learning", "sarsa"], "lam": [0.0, 0.5]}, num_seeds=1,
                 num_episodes=2)
