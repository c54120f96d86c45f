"""The paper's action parametrisation (hill-a stable-baselines' single action space) against hand-worked
cases: which side of the threshold skips, clipping, the sign of CartPole's push, the log-prob of the
unclipped sample, and the initial sampling probability Phi(0.5)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

import obsjax
from obsjax import train as train_cli
from obsjax.agents.acting import POLICY_MODES, policy_actor
from obsjax.agents.policy import make_policy


def _policy(env_id, scenario, head):
    env, params = obsjax.make(env_id, scenario)
    return env, params, make_policy(env, params, (8,), head=head)


def test_b_bit_is_a_box_dimension_thresholded_at_one_half_with_one_meaning_skip():
    env, params, policy = _policy("Pendulum-v0", "B", "paper")
    assert (policy.dist.control.name, policy.dist.decision.name) == ("diag_gaussian", "diag_gaussian")
    raw = jnp.array([[-3.0], [0.0], [0.49], [0.5], [0.51], [1.0], [7.0]])
    control = jnp.array([[5.0], [-5.0], [0.1], [0.0], [0.0], [0.0], [0.0]])
    to_control, bit = policy.to_env((control, raw))
    assert bit.tolist() == [0, 0, 0, 1, 1, 1, 1] and bit.dtype == jnp.int32  # 1 = skip, as beta = 1
    np.testing.assert_allclose(np.asarray(to_control)[:, 0], [2.0, -2.0, 0.1, 0, 0, 0, 0])  # clipped to the torque
    obs, state = env.reset(jax.random.PRNGKey(0), params)
    info = env.step(jax.random.PRNGKey(1), state, (to_control[3], bit[3]), params)[-1]
    assert not bool(info["sampled"][0])  # >= 0.5 skipped the sample


def test_the_log_prob_is_of_the_unclipped_unrounded_sample():
    env, params, policy = _policy("Pendulum-v0", "B", "paper")
    actor = jax.jit(policy.init)(jax.random.PRNGKey(0))["actor"]
    obs = jnp.zeros((64, 3))
    _, env_action, (raw, log_prob) = jax.jit(policy_actor(policy, actor))((), obs, jax.random.PRNGKey(3))
    _, dist = policy.actor(actor, (), obs)
    (mean_c, logstd_c), (mean_d, logstd_d) = dist
    expected = stats.norm.logpdf(np.asarray(raw[0]), np.asarray(mean_c), np.exp(np.asarray(logstd_c))).sum(-1)
    expected += stats.norm.logpdf(np.asarray(raw[1]), np.asarray(mean_d), np.exp(np.asarray(logstd_d))).sum(-1)
    np.testing.assert_allclose(np.asarray(log_prob), expected, rtol=1e-5, atol=1e-5)
    assert raw[1].dtype == jnp.float32 and env_action[1].dtype == jnp.int32  # learned from the raw sample
    assert float(jnp.max(jnp.abs(env_action[0]))) <= 2.0  # the env's torque is clipped; the raw one need not be


def test_a_fresh_paper_policy_samples_with_probability_phi_of_one_half():
    _, _, policy = _policy("Pendulum-v0", "B", "paper")
    actor = jax.jit(policy.init)(jax.random.PRNGKey(0))["actor"]
    _, env_action, _ = jax.jit(policy_actor(policy, actor))((), jnp.zeros((40_000, 3)), jax.random.PRNGKey(5))
    take = float(jnp.mean(env_action[1] == 0))
    assert take == pytest.approx(stats.norm.cdf(0.5), abs=0.01)  # 0.69, not a Bernoulli's 0.5


def test_cartpole_a_pushes_by_sign_inside_the_box():
    _, _, policy = _policy("CartPole-v1", "A", "paper")
    assert policy.dist.control.name == "diag_gaussian"
    push, beta = policy.to_env((jnp.array([[-0.2], [0.0], [0.3]]), jnp.array([[-1.0, 0.5, 2.0, 0.2]] * 3)))
    assert push.tolist() == [0, 1, 1]
    np.testing.assert_allclose(np.asarray(beta)[0], [0.0, 0.5, 1.0, 0.2])  # beta clipped to [0, 1]


@pytest.mark.parametrize(
    "env_id, scenario, paper, factored",
    [
        ("CartPole-v1", "B", ("categorical", "categorical"), ("categorical", "bernoulli")),
        ("CartPole-v1", "component-skip", ("categorical", "categoricals"), ("categorical", "bernoulli")),
        ("Pendulum-v0", "B", ("diag_gaussian", "diag_gaussian"), ("diag_gaussian", "bernoulli")),
        ("Pendulum-v0", "A", ("diag_gaussian", "diag_gaussian"), ("diag_gaussian", "diag_gaussian")),
        ("CartPole-v1", "none", ("categorical", "empty"), ("categorical", "empty")),
    ],
)
def test_each_head_by_name(env_id, scenario, paper, factored):
    for head, names in (("paper", paper), ("factored", factored)):
        dist = _policy(env_id, scenario, head)[2].dist
        assert (dist.control.name, dist.decision.name) == names


def test_levels_inside_the_box_round_to_the_nearest_level():
    _, _, policy = _policy("Pendulum-v0", "levels", "paper")
    _, level = policy.to_env((jnp.zeros((5, 1)), jnp.array([[-1.0], [0.49], [0.5], [1.6], [9.0]])))
    assert level.tolist() == [0, 0, 1, 2, 2]


def test_an_unknown_head_is_refused(capsys):
    with pytest.raises(ValueError, match="unknown policy head 'box'; valid: paper, factored"):
        _policy("CartPole-v1", "B", "box")
    with pytest.raises(SystemExit):
        train_cli.main(["--policy-head", "box"])
    assert "invalid choice" in capsys.readouterr().err


@pytest.mark.parametrize("env_id", ["Pendulum-v0", "CartPole-v1"])
@pytest.mark.parametrize("head", ["paper", "factored"])
def test_a_mode_for_one_part_takes_its_mode_and_samples_the_other_as_stochastic_does(env_id, head):
    env, params, policy = _policy(env_id, "B", head)
    actor = jax.jit(policy.init)(jax.random.PRNGKey(0))["actor"]
    actor = jax.tree.map(lambda x: x + 0.3, actor)  # a mean off zero, so that modes and samples differ
    obs = jax.random.normal(jax.random.PRNGKey(1), (512, env.observation_space(params).shape[0]))
    key = jax.random.PRNGKey(3)
    acts = {m: jax.jit(policy_actor(policy, actor, m))((), obs, key) for m in POLICY_MODES}
    _, dist = policy.actor(actor, (), obs)
    raw = {m: a[2][0] for m, a in acts.items()}
    modes = policy.dist.mode(dist)
    same = lambda a, b: np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6)  # noqa: E731
    same(raw["deterministic-control"][0], modes[0])
    same(raw["deterministic-control"][1], raw["stochastic"][1])  # the decision drawn from the same key
    same(raw["deterministic-decision"][0], raw["stochastic"][0])
    same(raw["deterministic-decision"][1], modes[1])
    assert not np.array_equal(np.asarray(raw["stochastic"][1]), np.asarray(modes[1]))  # the sample is no mode
    assert not np.array_equal(np.asarray(raw["stochastic"][0]), np.asarray(modes[0]))
    for _, env_action, (a, log_prob) in acts.values():  # the record is the action the env got
        same(log_prob, policy.dist.log_prob(dist, a))
        jax.tree.map(same, env_action, policy.to_env(a))


def test_an_unknown_policy_mode_is_refused_naming_the_valid_ones():
    _, _, policy = _policy("Pendulum-v0", "B", "paper")
    with pytest.raises(ValueError, match="deterministic-control"):
        policy_actor(policy, None, "greedy")
