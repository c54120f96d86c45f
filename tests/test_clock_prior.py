"""The clock prior (``clock_prior``, beyond the paper): a periodic schedule's timing added to Scenario
B's skip logit, which the network learns to change. The logit against hand-worked values, a fresh
agent's timing against the periodic schedule's, and the refusals."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from obsjax.agents import TrainConfig
from obsjax.experiment import build_trainer

MEMORY = dict(
    env="CartPole-v1", features=("age", "flag", "last-action"), age_max=16, num_envs=4, timesteps_per_batch=128
)


def _trainer(**settings):
    return build_trainer(TrainConfig.create(**{**MEMORY, **settings}).validate())


def _skip_logit(trainer, params, obs):
    _, (_, decision) = trainer.policy.actor(params["actor"], (), obs)
    part = trainer.policy.dist.decision
    return decision if part.name == "bernoulli" else decision[..., 1] - decision[..., 0]


@pytest.mark.parametrize("head", ["paper", "factored"])
def test_the_skip_logit_is_the_networks_plus_the_clocks_line_in_the_age(head):
    """At every age 0..16 the skip logit is the prior-free network's plus -slope * (age - (k - 1.5)),
    so a fresh network's mode skips ages 0 to k - 2 and samples from k - 1 on; one step's age
    moves the skip's log-odds by the slope."""
    plain, prior = (
        _trainer(scenario="B", policy_head=head),
        _trainer(scenario="B", policy_head=head, clock_prior=6, clock_prior_slope=3.0),
    )
    assert prior.policy.dist.decision.name == ("categorical" if head == "paper" else "bernoulli")
    params = plain.policy.init(jax.random.PRNGKey(0))  # one set of parameters for both: the prior has none
    index = list(prior.env.obs_names).index("age_all") if "age_all" in prior.env.obs_names else 4
    ages = np.arange(17)
    obs = np.random.default_rng(0).normal(size=(17, len(prior.env.obs_names))).astype(np.float32) * 0.1
    obs[:, index] = ages / 16.0
    obs = jnp.asarray(obs)
    added = np.asarray(_skip_logit(prior, params, obs)) - np.asarray(_skip_logit(plain, params, obs))
    np.testing.assert_allclose(added, -3.0 * (ages - 4.5), rtol=1e-5, atol=1e-5)
    mode = np.asarray(prior.policy.dist.mode(prior.policy.actor(params["actor"], (), obs)[1])[1])
    assert mode.tolist() == [1] * 5 + [0] * 12  # 1 = skip: ages 0-4 skip, 5 on samples


def _samples(trainer, steps=80):
    """Which steps took a sample and the step of its episode each was (1 the first after the free
    reset), a fresh network's mode acting; episodes end and restart within the steps."""
    env, policy, env_params = trainer.env, trainer.policy, trainer.hyper.env_params
    params = policy.init(jax.random.PRNGKey(0))["actor"]

    def step(carry, key):
        obs, state, t = carry
        action = policy.to_env(policy.dist.mode(policy.actor(params, (), obs)[1]))
        obs, state, _, term, trunc, info = env.step(key, state, action, env_params)
        return (obs, state, jnp.where(term | trunc, 0, t + 1)), (jnp.asarray(info["sampled"]).reshape(-1)[0], t + 1)

    obs, state = env.reset(jax.random.PRNGKey(1), env_params)
    keys = jax.random.split(jax.random.PRNGKey(2), steps)
    sampled, t = jax.jit(lambda: jax.lax.scan(step, (obs, state, jnp.int32(0)), keys)[1])()
    return np.asarray(sampled), np.asarray(t)


def test_a_fresh_agent_with_the_prior_samples_when_the_periodic_schedule_does():
    """On every 7th step of each episode (steps 7, 14, ... after the free first observation), as the
    periodic schedule's definition, and its own rollout, say; across several episodes."""
    for trainer in (_trainer(scenario="B", policy_head="factored", clock_prior=7),
                    _trainer(scenario="periodic", schedule=7, kappa=0.0)):  # fmt: skip
        sampled, t = _samples(trainer)
        assert sampled.tolist() == (t % 7 == 0).tolist() and sampled.sum() >= 3
        assert (t[1:] < t[:-1]).sum() >= 2  # episodes ended and started again within the rollout


@pytest.mark.parametrize(
    "settings, message",
    [
        (dict(scenario="A", clock_prior=4), "decision is one skip bit"),
        (dict(scenario="B", clock_prior=4, features=("flag",)), "decision is one skip bit"),
        (dict(scenario="component-skip", clock_prior=4), "decision is one skip bit"),
        (dict(scenario="timer", clock_prior=4), "decision is one skip bit"),
        (dict(scenario="B", clock_prior=20), "age_max >= 20, got 16"),
        (dict(scenario="B", clock_prior=-1), "clock_prior must be a whole number of steps >= 0"),
        (dict(scenario="B", clock_prior=4, clock_prior_slope=0.0), "clock_prior_slope must be > 0"),
        (dict(scenario="B", clock_prior=4, policy="gru"), "takes the mlp policy with white exploration"),
        (dict(scenario="B", clock_prior=4, exploration="ar1"), "takes the mlp policy with white exploration"),
    ],
)
def test_a_clock_prior_it_cannot_serve_is_refused_naming_why(settings, message):
    with pytest.raises(ValueError, match=message):
        TrainConfig.create(**{**MEMORY, **settings}).validate()


def test_a_run_with_the_prior_is_its_own_family_in_the_frontiers_tables():
    from obsjax.frontier import family_name

    config = TrainConfig.create(**MEMORY, scenario="B", clock_prior=7).validate()
    assert family_name("learned", config) == "learned+age+flag+last-action+clock-prior7"
    assert family_name("learned", config.replace(clock_prior=0)) == "learned+age+flag+last-action"


def test_the_papers_box_decision_is_refused_naming_the_head_that_serves():
    """Pendulum's B bit under the paper's head is a Gaussian Box dimension, not a logit."""
    config = TrainConfig.create(**{**MEMORY, "env": "Pendulum-v0"}, scenario="B", clock_prior=4).validate()
    with pytest.raises(ValueError, match="this decision is diag_gaussian .* use policy_head factored"):
        build_trainer(config)
    assert build_trainer(config.replace(policy_head="factored")).policy.dist.decision.name == "bernoulli"
