"""Wrapping either works or fails clearly, and evaluation runs on any gymnax-API env with a Tuple
(control, decision) action space, wrapped or not, through the same act-and-step as training."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from gymnax.environments import environment, spaces
from gymnax.wrappers.purerl import LogWrapper

import obsjax
from obsjax.agents.acting import steps_itself
from obsjax.agents.distributions import part_for_space
from obsjax.agents.policy import make_policy
from obsjax.evaluation import make_evaluate
from obsjax.observation import CostlyObservation
from obsjax.observation.scenarios import Scenario, get_scenario


class TupleCartPole(environment.Environment):
    """CartPole with a Tuple (control, empty decision) action space, and no obsjax wrapper at all."""

    def __init__(self):
        super().__init__()
        self.inner, _ = obsjax.make("CartPole-v1")

    @property
    def default_params(self):
        return self.inner.default_params

    def step_env(self, key, state, action, params):
        return self.inner.step_env(key, state, action[0], params)

    def reset_env(self, key, params):
        return self.inner.reset_env(key, params)

    def is_truncated(self, state, params):
        return self.inner.is_truncated(state, params)

    def action_space(self, params=None):
        return spaces.Tuple([spaces.Discrete(2), spaces.Box(0.0, 1.0, (0,), jnp.float32)])

    def observation_space(self, params):
        return self.inner.observation_space(params)


class StepOverride(TupleCartPole):
    def step(self, key, state, action, params=None):
        return super().step(key, state, action, params)


@pytest.mark.parametrize("inner", [lambda e: LogWrapper(e), lambda e: StepOverride()])
def test_wrapping_an_env_whose_step_does_work_is_refused(inner):
    base, _ = obsjax.make("CartPole-v1")
    with pytest.raises(ValueError, match=r"step|gymnax wrapper"):
        CostlyObservation(inner(base), "B")


def test_a_gymnax_wrapper_outside_works():
    env, params = obsjax.make("CartPole-v1", "B")
    logged = LogWrapper(env)
    obs, state = logged.reset(jax.random.PRNGKey(0), params)
    total = 0.0
    for t in range(30):
        obs, state, reward, term, trunc, info = logged.step(jax.random.PRNGKey(t), state, (0, 1), params)
        total += float(info["task_reward"])
    assert float(state.episode_returns) != 0.0 or int(state.returned_episode_lengths) > 0
    assert "task_reward" in info and total > 0


def test_evaluation_runs_on_any_env_wrapped_or_not():
    """Three envs with the same dynamics: obsjax's wrapper in 'none', a plain Tuple-action env, and that
    env under gymnax's LogWrapper (stepped with auto-reset). CartPole's step draws nothing, so all
    three play the same episodes from the same keys."""
    wrapped, wparams = obsjax.make("CartPole-v1", "none")
    plain = TupleCartPole()
    logged = LogWrapper(plain)
    assert steps_itself(wrapped) and steps_itself(plain) and not steps_itself(logged)
    policy = make_policy(wrapped, wparams, (8,))
    actor = jax.jit(policy.init)(jax.random.PRNGKey(1))["actor"]
    key = jax.random.PRNGKey(2)
    ref = make_evaluate(wrapped, policy, 16)(actor, key, wparams)
    for env in (plain, logged):
        stats = make_evaluate(env, policy, 16)(actor, key, plain.default_params)
        np.testing.assert_array_equal(np.asarray(stats.length), np.asarray(ref.length))
        np.testing.assert_array_equal(np.asarray(stats.task_return), np.asarray(ref.task_return))
        np.testing.assert_array_equal(np.asarray(stats.sampled), np.asarray(ref.sampled))  # every reading fresh
    assert float(ref.length.min()) >= 8 and float(ref.length.max()) <= 500


def test_the_decision_distribution_is_declared_not_matched_by_name():
    env, params = obsjax.make("CartPole-v1", "B")
    assert env.decision_family == "bernoulli" and make_policy(env, params).dist.decision.name == "bernoulli"
    assert make_policy(env, params, decision_family="categorical").dist.decision.name == "categorical"
    with pytest.raises(ValueError, match="does not fit"):
        part_for_space(spaces.Discrete(3), "gaussian")
    with pytest.raises(ValueError, match="unknown distribution family"):
        part_for_space(spaces.Discrete(2), "beta")


def test_scenarios_are_built_by_keyword_with_checked_semantics():
    b = get_scenario("B")
    with pytest.raises(TypeError):
        Scenario("B", b.decision_space, b.decision_shape, b.decision_dtype, b.acquire, "bernoulli", "kappa_B")  # type: ignore[misc]
    with pytest.raises(ValueError, match="unknown shows"):
        Scenario(
            name="x",
            decision_space=b.decision_space,
            decision_shape=b.decision_shape,
            decision_dtype=b.decision_dtype,
            acquire=b.acquire,
            decision_family="bernoulli",
            cost_weight="kappa_B",
            shows="noise",
        )
    declared = {
        name: (s.cost_weight, s.shows, s.frontier_axis, s.baselines)
        for name in ("A", "B")
        for s in [get_scenario(name)]
    }
    assert declared == {
        "A": ("kappa_A", "beta", "mean_beta", ("fixed-beta",)),
        "B": ("kappa_B", "skip", "observation_fraction", ("random-skip", "periodic")),
    }
    assert obsjax.PRESETS["CartPole-v1"].kappa("fixed-beta") == 0.2 and obsjax.PRESETS["CartPole-v1"].kappa("none") == 0
