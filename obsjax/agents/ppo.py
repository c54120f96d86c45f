"""Clipped PPO (Schulman et al. 2017) with stable-baselines3's defaults.

Per minibatch, with r_t = pi_theta(a_t|o_t) / pi_old(a_t|o_t) and advantages standardised within
the minibatch:

    L = -mean min(r_t A_t, clip(r_t, 1 - eps, 1 + eps) A_t) + vf_coef mean (V(o_t) - R_t)^2 - ent_coef mean H

Defaults (as stable-baselines3's PPO): lr 3e-4, 10 epochs, minibatches of 64, eps 0.2, ent_coef 0,
vf_coef 0.5, gradient norm clipped at 0.5, Adam eps 1e-5. Actor and critic are separate networks
updated by one optimiser over both. With a recurrent policy the minibatches are whole segments of
``seq_len`` steps (purejaxrl's ``ppo_rnn`` cuts whole env sequences; segments also serve one env),
each replayed from the carry stored at its first step. ``Config`` holds the settings; ``ALGORITHM`` is what
``agents/registry.py`` lists.

Beyond stable-baselines3, two choices other PPOs make (both off by default, so the defaults stay
stable-baselines3's): ``grad_clip`` says what ``max_grad_norm`` bounds -- ``"global"`` (the default,
stable-baselines3's: one norm over actor and critic together), ``"per_network"`` (each network's
gradient norm on its own, as with an optimiser per network) or ``"elementwise"`` (each gradient
component clipped to +-max_grad_norm: ``optax.clip``, which rejax's PPO uses under the name
``max_grad_norm``); and ``vf_clip`` > 0 clips the value loss as openai baselines' PPO2, cleanrl
and rejax do, mean max((V - R)^2, (V_old + clip(V - V_old, -vf_clip, vf_clip) - R)^2), with V_old
= R - A the value the rollout recorded (stable-baselines3's ``clip_range_vf`` clamps the prediction
without the max, a different loss). With unnormalised returns in the hundreds (Pendulum), the
critic's gradient dwarfs the actor's under the joint norm and the policy barely moves: at
rejax's settings (``benchmarks/versus_rejax.py``, 16 seeds) Pendulum's final return is -1115 with
the global clip and -994 with the elementwise one (rejax -979).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import optax
from flax import struct

from obsjax.agents.algorithm import Algorithm, UpdateStats, segments, setting, shuffled_minibatches


@struct.dataclass
class Config:
    """PPO's settings (stable-baselines3's defaults); traced ones can be vmapped over."""

    lr: float = setting(3e-4, "PPO: Adam learning rate", traced=True, low=0, low_open=True)
    epochs: int = setting(10, "PPO: epochs per update", low=1)
    minibatch: int = setting(64, "PPO: minibatch size", low=1)
    clip_eps: float = setting(0.2, "PPO: clipping range", traced=True, low=0, low_open=True)
    ent_coef: float = setting(0.0, "PPO: entropy coefficient", traced=True, low=0)
    vf_coef: float = setting(0.5, "PPO: value-loss coefficient", traced=True, low=0)
    max_grad_norm: float = setting(0.5, "PPO: gradient clip: a norm, or each component's bound (grad_clip)", low=0)
    grad_clip: str = setting(
        "global", "PPO: what max_grad_norm bounds: global (one norm over both networks, stable-baselines3), "
        "per_network (each network's norm) or elementwise (each component, optax.clip: rejax's)",
    )  # fmt: skip
    vf_clip: float = setting(
        0.0, "PPO: value-loss clip around the rollout's values, as PPO2 / cleanrl / rejax (0: off)", low=0
    )
    seq_len: int = setting(
        16, "PPO with a recurrent policy: minibatches are segments of this many steps (must divide the steps per env)",
        low=1,
    )  # fmt: skip


class PPOStats(NamedTuple):
    kl: jax.Array
    entropy: jax.Array
    value_loss: jax.Array
    clip_fraction: jax.Array


GRAD_CLIPS = ("global", "per_network", "elementwise")


def per_network_clip(max_norm: float) -> optax.GradientTransformation:
    """Clip the gradient of each top-level entry of the parameters (actor, critic) to norm
    ``max_norm`` on its own, as an optimiser per network does. Stateless, as
    ``optax.clip_by_global_norm`` is, so the optimiser state has one shape for every choice."""
    clip = optax.clip_by_global_norm(max_norm)

    def update(grads, state, params=None):
        del params
        return {k: clip.update(g, optax.EmptyState())[0] for k, g in grads.items()}, state

    return optax.GradientTransformation(lambda params: optax.EmptyState(), update)


def check_grad_clip(grad_clip: str) -> str:
    if grad_clip not in GRAD_CLIPS:
        raise ValueError(f"unknown grad_clip {grad_clip!r}; valid: {', '.join(GRAD_CLIPS)}")
    return grad_clip


def optimizer(max_grad_norm: float, grad_clip: str = "global"):
    clip = {"global": optax.clip_by_global_norm, "per_network": per_network_clip, "elementwise": optax.clip}
    return optax.chain(clip[check_grad_clip(grad_clip)](max_grad_norm), optax.scale_by_adam(eps=1e-5))


def value_loss(value, targets, advantages, vf_clip: float = 0.0):
    """mean (V - R)^2; with ``vf_clip`` > 0 (static: with 0 the program is the one without it)
    PPO2's clipped form, mean max((V - R)^2, (V_old + clip(V - V_old, -vf_clip, vf_clip) - R)^2),
    V_old = R - A the rollout's values (the targets are advantages plus values, ``gae``)."""
    if vf_clip <= 0:
        return jnp.mean((value - targets) ** 2)
    old = targets - advantages
    clipped = old + jnp.clip(value - old, -vf_clip, vf_clip)
    return jnp.mean(jnp.maximum((value - targets) ** 2, (clipped - targets) ** 2))


def ppo_step(
    policy, params, opt_state, batch, key, hp: Config, *, epochs: int, minibatch: int, max_grad_norm: float,
    seq_len: int = 16, grad_clip: str = "global", vf_clip: float = 0.0,
):  # fmt: skip
    """``epochs`` of clipped-PPO minibatch steps (``hp``: the traced ``Config``). Returns ``(params, opt_state, "
    "PPOStats)``."""
    dist = policy.dist
    tx = optimizer(max_grad_norm, grad_clip)
    if policy.recurrent:  # minibatches of whole segments, each replayed from its stored first carry
        data: Any = segments(batch.sequences, seq_len)
        size = data.starts.shape[1]
        minibatch = max(minibatch // seq_len, 1)  # segments per minibatch

        def take(i):
            return jax.tree.map(lambda x: x[:, i], data._replace(carry=()))._replace(
                carry=jax.tree.map(lambda c: c[i], data.carry)
            )

        def dist_of(actor_params, mb):
            return policy.sequence_actor(actor_params, mb.carry, mb.obs, mb.starts)

    else:
        data, size = batch, batch.targets.shape[0]

        def take(i):
            return jax.tree.map(lambda x: x[i], data)

        def dist_of(actor_params, mb):
            return policy.actor(actor_params, (), mb.obs)[1]

    def loss_fn(params, mb):
        p = dist_of(params["actor"], mb)
        logp = dist.log_prob(p, mb.actions, mb.decision_read)
        ratio = jnp.exp(logp - mb.log_prob)
        adv = (mb.advantages - mb.advantages.mean()) / (mb.advantages.std() + 1e-8)
        pg = -jnp.mean(jnp.minimum(ratio * adv, jnp.clip(ratio, 1 - hp.clip_eps, 1 + hp.clip_eps) * adv))
        v_loss = value_loss(policy.critic(params["critic"], mb.obs, mb.memory), mb.targets, mb.advantages, vf_clip)
        entropy = jnp.mean(dist.entropy(p, mb.decision_read))
        loss = pg + hp.vf_coef * v_loss - hp.ent_coef * entropy
        approx_kl = jnp.mean((ratio - 1) - (logp - mb.log_prob))
        clipped = jnp.mean((jnp.abs(ratio - 1) > hp.clip_eps).astype(jnp.float32))
        return loss, PPOStats(approx_kl, entropy, v_loss, clipped)

    def epoch(carry, key):
        params, opt_state = carry
        idx = shuffled_minibatches(key, size, minibatch)

        def mb_step(carry, xs):
            params, opt_state = carry
            mb = take(xs) if policy.recurrent else xs  # xs: a recurrent policy's indices, else the minibatch itself
            (_, stats), grads = jax.value_and_grad(loss_fn, has_aux=True)(params, mb)
            updates, opt_state = tx.update(grads, opt_state)
            params = jax.tree.map(lambda p, u: p - hp.lr * u, params, updates)
            return (params, opt_state), stats

        # a memoryless policy's minibatches are gathered for the whole epoch at once, (num_mb, minibatch,
        # ...), and scanned over: the same rows in the same order, without a gather of every array
        # of the batch in each of the loop's sequential steps
        xs = idx if policy.recurrent else take(idx)
        (params, opt_state), stats = jax.lax.scan(mb_step, (params, opt_state), xs)
        return (params, opt_state), jax.tree.map(jnp.mean, stats)

    (params, opt_state), stats = jax.lax.scan(epoch, (params, opt_state), jax.random.split(key, epochs))
    return params, opt_state, jax.tree.map(lambda x: x[-1], stats)


def init(params, config: Config):
    """Adam over both networks, behind the gradient clip."""
    return optimizer(config.max_grad_norm, config.grad_clip).init(params)


def update(policy, params, opt_state, batch, key, config: Config):
    """One PPO update. Returns ``(params, opt_state, UpdateStats)``."""
    params, opt_state, stats = ppo_step(
        policy,
        params,
        opt_state,
        batch,
        key,
        config,
        epochs=config.epochs,
        minibatch=config.minibatch,
        max_grad_norm=config.max_grad_norm,
        seq_len=config.seq_len,
        grad_clip=config.grad_clip,
        vf_clip=config.vf_clip,
    )
    return params, opt_state, UpdateStats(stats.kl, stats.entropy, stats.value_loss, jnp.asarray(True))


def check(config: Config, batch_size: int) -> None:
    check_grad_clip(config.grad_clip)
    if config.minibatch > batch_size:
        raise ValueError(f"the minibatch ({config.minibatch}) is larger than the batch ({batch_size})")


ALGORITHM = Algorithm("ppo", Config, init, update, check, reverse_mode_only=True)  # no jax.jvp of the networks
