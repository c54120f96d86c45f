"""``make_train(config) -> train(key)``: a whole training run as one pure, jittable function.

``make_trainer(config, env, env_params)`` does the Python work (the policy, the algorithm from the
registry, sizes) and returns pure functions:

- ``init(key, hyper) -> TrainState``;
- ``update(state, hyper) -> (state, Metrics)``: collect a batch, GAE, one update of the algorithm;
- ``run(state, hyper, n) -> (state, Metrics[n])``: ``n`` updates as a ``lax.scan`` (one jit);
- ``run_masked(state, hyper, n, active)``: the same program, taking effect for the first ``active``;
- ``train(key, hyper=None) -> (state, Metrics[num_updates])``: all of it.

Every function is written for one seed; ``jax.vmap`` over keys (and over ``Hyper`` leaves such as
``hyper.env_params.kappa``) trains many in one compiled call. ``obsjax.runs`` runs ``run`` in
chunks so it can show progress and write checkpoints between them.

The trainer knows the environment only through the gymnax API and its Tuple (control, decision)
action space: any such env trains. Building the env a config names is ``obsjax.experiment``'s job.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from flax import struct

from obsjax.agents.acting import RunnerState, collect, init_runner
from obsjax.agents.algorithm import Batch, Sequences, batch_dist_params
from obsjax.agents.config import Hyper, TrainConfig, hyper_from_config
from obsjax.agents.gae import gae
from obsjax.agents.policy import Policy, make_policy
from obsjax.agents.registry import get_algorithm

EPISODE_WINDOW = 100  # episode statistics are means over the last 100 episodes, as stable-baselines logs


@struct.dataclass
class TrainState:
    params: dict  # {"actor": ..., "critic": ...}
    opt_state: Any  # TRPO: the value function's Adam; PPO: Adam over both networks
    runner: RunnerState
    key: jax.Array
    recent_task_return: jax.Array  # (EPISODE_WINDOW,) ring buffers of finished episodes
    recent_shaped_return: jax.Array
    recent_length: jax.Array
    episodes: jax.Array  # episodes finished so far
    update: jax.Array  # updates done so far


class Metrics(NamedTuple):
    """One row per update (per seed)."""

    update: jax.Array
    env_steps: jax.Array
    task_return: jax.Array  # mean over the last 100 finished episodes (NaN before the first)
    shaped_return: jax.Array
    episode_length: jax.Array
    episodes: jax.Array  # finished in this update
    obs_fraction: jax.Array  # fresh readings / (steps x sensors) in this batch
    mean_beta: jax.Array  # (n,) mean applied beta per sensor in this batch
    kl: jax.Array
    entropy: jax.Array
    value_loss: jax.Array
    accepted: jax.Array  # TRPO: the line search took a step; PPO: 1
    params_finite: jax.Array  # all parameters finite after the update


class Trainer(NamedTuple):
    config: TrainConfig
    env: Any
    policy: Policy
    hyper: Hyper  # the config's defaults
    init: Any
    update: Any
    run: Any
    train: Any
    run_masked: Any  # (state, hyper, num_updates, active) -> only the first ``active`` updates take effect
    make_batch: Any = None  # (params, trajectory, hyper) -> the Batch an update trains on (GAE done)
    # (state, hyper, num_updates, active, axis_name) -> run_masked's result, on two devices (inside
    # jax.shard_map), the value fits beside the next rollouts; for an algorithm whose update splits
    run_pipelined: Any = None


def _ring_insert(buffer, count, values, done):
    """Append ``values[done]`` (time-major order) to a ring buffer holding ``count`` items so far."""
    values, done = values.reshape(-1), done.reshape(-1)
    size = buffer.shape[0]
    total = jnp.sum(done)
    later = total - jnp.cumsum(done)  # episodes finished after this one in the batch
    pos = (count + jnp.cumsum(done) - 1) % size
    keep = done & (later < size)  # only the newest `size` of this batch: no duplicate indices
    idx = jnp.where(keep, pos, size)
    return buffer.at[idx].set(values, mode="drop")


def _window_mean(buffer, count):
    n = jnp.minimum(count, buffer.shape[0])
    mask = jnp.arange(buffer.shape[0]) < n
    return jnp.where(n > 0, jnp.sum(jnp.where(mask, buffer, 0.0)) / jnp.maximum(n, 1), jnp.nan)


def make_trainer(config: TrainConfig, env, env_params, decision_family: str | None = None) -> Trainer:
    """Build the pure training functions for ``config`` on ``env`` (validated first; nothing is compiled yet).

    ``env`` is any gymnax-API env with a Tuple (control, decision) action space, such as a
    ``CostlyObservation``; ``config``'s env and scenario names are not read here
    (``obsjax.experiment.build_trainer(config)`` builds the env they name). ``decision_family``
    picks the decision's distribution (``make_policy``).
    """
    config.validate()
    algorithm = get_algorithm(config.algo)
    policy = make_policy(
        env,
        env_params,
        config.hidden,
        decision_family,
        head=config.policy_head,
        network=config.policy,
        gru_size=config.gru_size,
        input_scaling=config.input_scaling,
        exploration=config.exploration,
        sde_sample_freq=config.sde_sample_freq,
        sde_log_std_init=config.sde_log_std_init,
        ar1_rho=config.ar1_rho,
        ar1_parts=config.ar1_parts,
        reverse_mode_only=algorithm.reverse_mode_only,
        weight_init=config.weight_init,
        freeze_decision=config.freeze_decision,
        clock_prior=config.clock_prior,
        clock_prior_slope=config.clock_prior_slope,
    )
    default_hyper = hyper_from_config(config, env_params)
    num_envs, num_steps = config.num_envs, config.num_steps
    # leave unread decisions (the timer's, while it runs) out of log-probs, entropy and KL: they
    # changed nothing, so their score terms are pure noise in the gradient (zero in expectation)
    mask_unread = config.mask_unread and not getattr(env, "reads_every_decision", True)

    def init(key, hyper: Hyper | None = None) -> TrainState:
        hyper = default_hyper if hyper is None else hyper
        k_params, k_env, key = jax.random.split(key, 3)
        params = policy.init(k_params)
        opt_state = algorithm.init(params, config.algo_config)
        zeros = jnp.zeros(EPISODE_WINDOW, jnp.float32)
        state = TrainState(
            params=params,
            opt_state=opt_state,
            runner=init_runner(policy, env, hyper.env_params, k_env, num_envs),
            key=key,
            recent_task_return=zeros,
            recent_shaped_return=zeros,
            recent_length=zeros,
            episodes=jnp.zeros((), jnp.int32),
            update=jnp.zeros((), jnp.int32),
        )
        # every leaf strongly typed, as a checkpoint restores it: a weakly typed one (an env's
        # step counter reset to a Python 0, as gymnax's envs do) gave a resumed run's chunk another
        # signature, traced and compiled again past the persistent compilation cache
        return jax.tree.map(lambda x: jax.lax.convert_element_type(x, jnp.result_type(x)), state)

    def make_batch(params, traj, hyper) -> Batch:
        done = traj.terminated | traj.truncated
        if policy.recurrent:  # the critic reads the actor's state after each observation
            memory = traj.memory
            next_memory = policy.actor(params["actor"], traj.memory, traj.final_obs)[0]
        else:
            memory = next_memory = None
        values = policy.critic(params["critic"], traj.obs, memory)  # (T, N)
        next_values = policy.critic(params["critic"], traj.final_obs, next_memory)
        terminated = done if config.truncation_as_termination else traj.terminated
        adv, targets = jax.vmap(gae, in_axes=(1, 1, 1, 1, 1, None, None), out_axes=1)(
            traj.reward, values, next_values, terminated, done, hyper.gamma, hyper.lam
        )
        size = num_steps * num_envs
        flat = lambda x: x.reshape((size,) + x.shape[2:])  # noqa: E731 (time-major: index t * N + n)
        sequences = None
        if policy.recurrent:
            starts = jnp.concatenate([jnp.zeros_like(done[:1]), done[:-1]])  # the step after an episode's end
            sequences = Sequences(traj.obs, traj.actions, traj.log_prob, adv, targets, memory, starts, traj.carry)
        batch = Batch(
            obs=flat(traj.obs),
            actions=jax.tree.map(flat, traj.actions),
            log_prob=flat(traj.log_prob),
            advantages=flat(adv),
            targets=flat(targets),
            memory=None if memory is None else flat(memory),
            sequences=sequences,
        )
        if not mask_unread:
            return batch
        # the collecting policy's log-prob of the read parts alone: its distributions again (the
        # params have not changed since collection), with the unread decisions left out
        read = flat(traj.decision_read)
        log_prob = policy.dist.log_prob(batch_dist_params(policy, params["actor"], batch), batch.actions, read)
        if sequences is not None:
            sequences = sequences._replace(
                log_prob=log_prob.reshape(traj.log_prob.shape), decision_read=traj.decision_read
            )
        return batch._replace(log_prob=log_prob, decision_read=read, sequences=sequences)

    if config.kappa_warmup > 0 and not hasattr(env_params, "kappa"):
        raise ValueError(f"kappa_warmup needs an env whose params have a kappa (a CostlyObservation); {env} has none")

    def collect_params(env_params, update):
        """The env params the rollout of ``update`` collects with: kappa ramped over ``kappa_warmup``
        env-steps, kappa_t = kappa * min(1, t / warmup) at the batch's first env-step t."""
        if config.kappa_warmup == 0:
            return env_params
        steps = update.astype(jnp.float32) * (num_envs * num_steps)
        return env_params.replace(kappa=env_params.kappa * jnp.minimum(1.0, steps / config.kappa_warmup))

    def update_keys(key):
        """``(next key, rollout key, update key)`` of the update whose state holds ``key``."""
        return jax.random.split(key, 3)

    def collect_for(actor_params, runner, k_collect, hyper: Hyper, update_index):
        """The rollout of update ``update_index`` (its env params: ``collect_params``)."""
        env_params = collect_params(hyper.env_params, update_index)
        return collect(policy, env, actor_params, runner, k_collect, env_params, num_steps, config.stepping)

    def finish(state: TrainState, key, runner, traj, params, opt_state, stats):
        """The state after an update that collected ``traj`` (leaving ``runner``) and trained to
        ``params``/``opt_state``, and the update's metrics."""
        done = traj.terminated | traj.truncated
        count = state.episodes
        recent_task = _ring_insert(state.recent_task_return, count, traj.ep_task_return, done)
        recent_shaped = _ring_insert(state.recent_shaped_return, count, traj.ep_shaped_return, done)
        recent_len = _ring_insert(state.recent_length, count, traj.ep_length.astype(jnp.float32), done)
        episodes = count + jnp.sum(done)
        finite = jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(params)]))
        new_state = TrainState(
            params=params,
            opt_state=opt_state,
            runner=runner,
            key=key,
            recent_task_return=recent_task,
            recent_shaped_return=recent_shaped,
            recent_length=recent_len,
            episodes=episodes,
            update=state.update + 1,
        )
        metrics = Metrics(
            update=new_state.update,
            env_steps=new_state.update * (num_envs * num_steps),
            task_return=_window_mean(recent_task, episodes),
            shaped_return=_window_mean(recent_shaped, episodes),
            episode_length=_window_mean(recent_len, episodes),
            episodes=jnp.sum(done),
            obs_fraction=jnp.mean(traj.sampled.astype(jnp.float32)),
            mean_beta=jnp.mean(traj.beta, axis=(0, 1)),
            kl=stats.kl,
            entropy=stats.entropy,
            value_loss=stats.value_loss,
            accepted=stats.accepted,
            params_finite=finite,
        )
        return new_state, metrics

    def update(state: TrainState, hyper: Hyper | None = None):
        hyper = default_hyper if hyper is None else hyper
        key, k_collect, k_update = update_keys(state.key)
        runner, traj = collect_for(state.params["actor"], state.runner, k_collect, hyper, state.update)
        batch = make_batch(state.params, traj, hyper)
        params, opt_state, stats = algorithm.update(policy, state.params, state.opt_state, batch, k_update, hyper.algo)
        return finish(state, key, runner, traj, params, opt_state, stats)

    def run(state: TrainState, hyper: Hyper | None = None, num_updates: int = 1):
        return jax.lax.scan(lambda s, _: update(s, hyper), state, None, length=num_updates)

    def run_masked(state: TrainState, hyper: Hyper | None, num_updates: int, active):
        """``run`` where only the first ``active`` (traced) of the ``num_updates`` updates take effect;
        the rest leave the state as it was (their metrics are to be ignored). One compiled chunk
        length then serves a shorter last chunk too."""

        def body(s, i):
            new, metrics = update(s, hyper)
            keep = i < active
            return jax.tree.map(lambda a, b: jnp.where(keep, a, b), new, s), metrics

        return jax.lax.scan(body, state, jnp.arange(num_updates))

    def run_pipelined(state: TrainState, hyper: Hyper | None, num_updates: int, active, axis_name: str):
        """``run_masked`` as two devices run it, for an algorithm whose update splits (``Split``):
        the value fit of each update beside the next rollout, which needs only the new actor.

        To be called inside ``jax.shard_map`` over an axis ``axis_name`` of two devices, the state
        replicated: both compute the batch and the policy step; then the first device collects the
        next batch while the second fits the value function (``lax.switch`` on the device's index,
        so each runs its own half), and each takes the other's result (``all_gather``). The keys,
        the batches and every update are those of ``run_masked``; the state after each update is
        the same ``TrainState``. One rollout comes first, and the last update's rollout is of the
        update after the chunk, done in the value fit's shadow and dropped."""
        hyper = default_hyper if hyper is None else hyper
        split = algorithm.split
        if split is None:
            raise ValueError(f"{algorithm.name}'s update does not split into a policy step and a value fit")
        side = jax.lax.axis_index(axis_name)

        def from_device(x, device: int):
            return jax.lax.all_gather(x, axis_name)[device]

        _, k_collect, _ = update_keys(state.key)
        pending = collect_for(state.params["actor"], state.runner, k_collect, hyper, state.update)

        def body(carry, i):
            s, (runner, traj) = carry
            key, _, k_update = update_keys(s.key)
            batch = make_batch(s.params, traj, hyper)
            out = split.actor_update(policy, s.params["actor"], batch, hyper.algo)
            actor = split.actor(out)
            _, k_next, _ = update_keys(key)  # the next update's rollout key
            nothing_collected = jax.tree.map(jnp.zeros_like, (runner, traj))
            critic, opt_state = s.params["critic"], s.opt_state
            nothing_fitted = jax.tree.map(jnp.zeros_like, (critic, opt_state, jnp.zeros((), jnp.float32)))

            def collect_next():
                return collect_for(actor, runner, k_next, hyper, s.update + 1), nothing_fitted

            def fit():
                fitted = split.critic_update(policy, critic, opt_state, batch, k_update, hyper.algo)
                return nothing_collected, jax.tree.map(lambda x, z: x.astype(z.dtype), fitted, nothing_fitted)

            collected, fitted = jax.lax.switch(side, [collect_next, fit])
            collected = jax.tree.map(lambda x: from_device(x, 0), collected)
            critic, opt_state, v_loss = jax.tree.map(lambda x: from_device(x, 1), fitted)
            stats = split.stats(out, v_loss)
            new, metrics = finish(s, key, runner, traj, {"actor": actor, "critic": critic}, opt_state, stats)
            keep = i < active
            carry = jax.tree.map(lambda a, b: jnp.where(keep, a, b), (new, collected), (s, (runner, traj)))
            return carry, metrics

        (state, _), metrics = jax.lax.scan(body, (state, pending), jnp.arange(num_updates))
        return state, metrics

    def train(key, hyper: Hyper | None = None):
        return run(init(key, hyper), hyper, config.num_updates)

    return Trainer(config, env, policy, default_hyper, init, update, run, train, run_masked, make_batch, run_pipelined)


def make_train(config: TrainConfig, env, env_params, decision_family: str | None = None):
    """``train(key, hyper=None) -> (TrainState, Metrics)``, pure and jittable (see module docs)."""
    return make_trainer(config, env, env_params, decision_family).train
