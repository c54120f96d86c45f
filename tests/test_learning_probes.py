"""Layer 4: both algorithms learn probe environments whose answers are known (tiny budgets)."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from obsjax.agents import TrainConfig, make_trainer
from obsjax.observation import CostlyObservation
from tests.probe_envs import HoldProbe, StaticProbe

pytestmark = pytest.mark.slow  # end-to-end: trains and runs entry points

# Fast settings for probes: a larger trust region (and PPO step) than the defaults, so a few dozen updates suffice.
FAST = dict(num_envs=16, timesteps_per_batch=256, gamma=0.9)
FAST_ALGO = {"trpo": dict(vf_minibatch=64, max_kl=0.02), "ppo": dict(minibatch=64, lr=1e-3)}


def _train(env, algo, updates, **kw):
    config = TrainConfig.create(algo=algo, total_timesteps=256 * updates, **{**FAST, **FAST_ALGO[algo], **kw})
    trainer = make_trainer(config, env, env.default_params)
    state, metrics = jax.jit(trainer.train)(jax.random.PRNGKey(0))
    return jax.tree.map(np.asarray, metrics)


@pytest.mark.parametrize("algo", ["trpo", "ppo"])
def test_hybrid_action_learns_when_to_observe(algo):
    """Control and observation decision together: sample when the sign changes, skip when it does not."""
    fresh = _train(CostlyObservation(HoldProbe(), "B", Q=[1.0], kappa=0.3), algo, 60)
    static = _train(CostlyObservation(StaticProbe(), "B", Q=[1.0], kappa=0.3), algo, 60)
    assert fresh.obs_fraction[-1] > 0.85 and static.obs_fraction[-1] < 0.15
    assert fresh.task_return[-1] > 7.0 and static.task_return[-1] > 9.0  # and the control is learned too
    assert fresh.task_return[0] < 6.0  # (from random control: 5 of 10)
    if algo == "trpo":  # every accepted step respects the trust region's tolerance
        for m in (fresh, static):
            assert m.accepted.mean() > 0.5 and np.all(m.kl[m.accepted] <= 1.5 * FAST_ALGO["trpo"]["max_kl"])
