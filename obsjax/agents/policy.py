"""Policies: separate actor and critic MLPs and a factored (control x decision) action distribution.

The actor maps an observation to the parameters of ``ActionDist`` (control x decision); Gaussian
parts have a state-independent log std, initialised to 0. The critic maps it to a value.

The interface is ready for a recurrent policy: ``actor(params, carry, obs) -> (carry, dist)`` and
``reset_carry(carry, done)`` are threaded through the rollout; today's MLP carry is empty.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from obsjax.agents.distributions import ActionDist, part_for_space
from obsjax.agents.networks import MLP


class Policy(NamedTuple):
    dist: ActionDist
    init: Callable[[jax.Array], dict]  # key -> {"actor": ..., "critic": ...}
    actor: Callable[[Any, Any, jax.Array], tuple[Any, Any]]  # (actor params, carry, obs) -> (carry, dist params)
    critic: Callable[[Any, jax.Array], jax.Array]  # (critic params, obs) -> value
    initial_carry: Callable[[int], Any]  # batch size -> carry
    reset_carry: Callable[[Any, jax.Array], Any]  # (carry, done) -> carry
    action_clip: Callable[[Any], Any]  # sampled action -> action sent to the env


def _box_clip(space):
    from gymnax.environments import spaces

    if isinstance(space, spaces.Box) and space.shape and space.shape[0] > 0:
        return lambda a: jnp.clip(a, space.low, space.high)
    return lambda a: a


def make_policy(env, env_params, hidden: Sequence[int] = (64, 64), decision_family: str | None = None) -> Policy:
    """The policy for any env with a Tuple (control, decision) action space (``CostlyObservation``).

    Each part's distribution follows its space (``distributions.part_for_space``). The decision's
    family can be asked for: ``decision_family``, else the env's own ``decision_family`` attribute
    where it declares one (``CostlyObservation`` passes on its scenario's), else the space decides.

    Box parts of a sampled action are clipped to their space's bounds before they reach the env,
    as stable-baselines clips Box actions; the unclipped sample is what log-probs are taken of.
    """
    control_space, decision_space = env.action_space(env_params).spaces
    family = decision_family if decision_family is not None else getattr(env, "decision_family", None)
    dist = ActionDist(part_for_space(control_space), part_for_space(decision_space, family))
    obs_dim = int(env.observation_space(env_params).shape[0])
    actor_net = MLP(tuple(hidden), max(dist.num_outputs, 1), 0.01)
    critic_net = MLP(tuple(hidden), 1, 1.0)
    clip_c, clip_d = _box_clip(control_space), _box_clip(decision_space)

    def init(key):
        ka, kc = jax.random.split(key)
        dummy = jnp.zeros((obs_dim,))
        logstd = tuple(jnp.zeros((d,)) for d in dist.logstd_dims)
        return {
            "actor": {"net": actor_net.init(ka, dummy), "logstd": logstd},
            "critic": critic_net.init(kc, dummy),
        }

    def actor(params, carry, obs):
        out = actor_net.apply(params["net"], obs)[..., : dist.num_outputs]
        return carry, dist.from_outputs(out, params["logstd"])

    def critic(params, obs):
        return critic_net.apply(params, obs)[..., 0]

    return Policy(
        dist=dist,
        init=init,
        actor=actor,
        critic=critic,
        initial_carry=lambda n: (),
        reset_carry=lambda carry, done: carry,
        action_clip=lambda a: (clip_c(a[0]), clip_d(a[1])),
    )
