"""Policies: separate actor and critic MLPs and a (control x decision) action distribution.

The actor maps an observation to the parameters of ``ActionDist`` (control x decision); Gaussian
parts have a state-independent log std, initialised to 0. The critic maps it to a value.
``to_env`` maps a sampled action to the one the env gets; log-probs are of the sample itself.

Two heads (``HEADS``), i.e. two ways to parametrise the action distribution:

- ``"paper"``: what the paper's agent could be, hill-a stable-baselines 2, whose policy takes one
  action space. With any continuous part (Pendulum, Mountain Car, CartPole in Scenario A) that is
  one Box, a diagonal Gaussian over every part: a discrete decision (Scenario B's skip bit, a
  level index, per-sensor bits) is a Box dimension in [0, k - 1] rounded to the nearest choice
  (for B's bit: clipped to [0, 1], skip if >= 0.5, so a fresh policy, mean 0 and std 1, samples
  with probability Phi(0.5) = 0.69); a discrete control (CartPole A) is a Box dimension whose sign
  picks the action (*choice*: the paper does not say how CartPole's action joined its Box; >= 0
  pushes right). With every part discrete (CartPole in B) it is stable-baselines' MultiDiscrete:
  a categorical per choice (``categoricals``);
- ``"factored"``: each part in its natural family, as the scenario declares it (a Bernoulli for
  B's bit, a categorical for a level, a Gaussian for beta): beyond the paper.

Two networks (``NETWORKS``):

- ``"mlp"`` (the paper's): separate tanh MLPs for actor and critic; the carry is empty.
- ``"gru"`` (beyond the paper): the actor embeds the observation (a tanh layer of ``hidden[0]``
  units), runs a GRU cell of ``gru_size`` units over the episode, and maps its output through the
  rest of ``hidden`` to the distribution's parameters. The carry is the GRU state h_t, zeroed at
  every episode start (``reset_carry``). The critic is an MLP on the observation and the actor's
  GRU state after it, V(o_t, h_t), with the state's gradient stopped: it reads the actor's memory
  of the episode without training it, so TRPO's trust region over the actor holds, and its fit
  uses the states stored at collection, as plain minibatches. ``sequence_actor`` replays a batch
  of sequences from their first carries (resetting where an episode starts); the algorithms
  evaluate surrogate, KL and Fisher-vector products through it.

Three explorations (``EXPLORATIONS``), for the Gaussian parts: ``"white"`` (the paper's: a fresh
draw each step, state-independent std), ``"gsde"`` (beyond the paper, MLP only: noise that is a
function of the state, drawn once an episode; ``_gsde_policy``) and ``"ar1"`` (beyond the paper,
MLP only: white noise's distribution at every step, its draws correlated from step to step;
``_ar1_policy``).

A decision held fixed (``freeze_decision``, ``FREEZES``; beyond the paper, MLP and white noise only):
the actor's parameters are two copies, ``{"live": ..., "decision": ...}``; the control's distribution
comes from the live copy and the decision's from the other, under ``stop_gradient``, so an update
trains the control alone and the decision stays what the run started with (``frozen_decision``):
``"sampled"`` draws it from that distribution as before, ``"mode"`` takes its mode at every step,
the decision a deterministic evaluation takes.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from obsjax.agents.distributions import ActionDist, categorical, categoricals, diag_gaussian, empty, part_for_space
from obsjax.agents.networks import MLP, RecurrentMLP, check_weight_init, init_drawing_once, recurrent_mlp_sequence

HEADS = ("paper", "factored")
NETWORKS = ("mlp", "gru")
# how the Gaussian parts explore (``exploration``): white noise, a fresh draw every step (the paper's
# stable-baselines), gSDE (beyond the paper; Raffin et al. 2022, stable-baselines3's ``use_sde``), or
# AR(1) noise (beyond the paper: an Ornstein-Uhlenbeck process sampled every step, with unit variance)
EXPLORATIONS = ("white", "gsde", "ar1")
# which Gaussian parts AR(1) exploration correlates in time (``ar1_parts``): the control only (the
# decision's draws stay white), or every Gaussian part, the decision's too
AR1_PARTS = ("control", "all")
# whether the decision trains (``freeze_decision``): "off" (it does), or held at the starting actor's,
# drawn from its distribution ("sampled") or taken at its mode at every step ("mode")
FREEZES = ("off", "sampled", "mode")
SDE_EPS = 1e-6  # added to gSDE's variance, as stable-baselines3's ``StateDependentNoiseDistribution``
# what the networks read (``input_scaling``): the observation as the env gives it (the paper), or
# each component with finite bounds mapped from [low, high] to [-1, 1] (beyond the paper)
INPUT_SCALINGS = ("raw", "bounds")
UNBOUNDED = 1e6  # a bound this large or larger (gym's float max for CartPole's velocities) means unbounded


class Policy(NamedTuple):
    dist: ActionDist
    init: Callable[[jax.Array], dict]  # key -> {"actor": ..., "critic": ...}
    actor: Callable[[Any, Any, jax.Array], tuple[Any, Any]]  # (actor params, carry, obs) -> (carry, dist params)
    critic: Callable[..., jax.Array]  # (critic params, obs, memory=None) -> value; memory: the actor's carry after obs
    initial_carry: Callable[[int], Any]  # batch size -> carry
    reset_carry: Callable[[Any, jax.Array], Any]  # (carry, done) -> carry
    to_env: Callable[[Any], Any]  # sampled action -> action sent to the env
    recurrent: bool = False
    # (actor params, carry0 (B, ...), obs (S, B, ...), starts (S, B)) -> dist params (S, B, ...): a replay of
    # B sequences of S steps, the carry zeroed before each step where ``starts`` (an episode begins)
    sequence_actor: Callable[..., Any] | None = None
    # (actor params, carry, obs, key) -> (carry, dist params, sampled action): a policy whose samples
    # are not ``dist.sample``'s (gSDE: noise held in the carry); None: ``dist.sample``
    explore: Callable[..., Any] | None = None


def _box_clip(space):
    from gymnax.environments import spaces

    if isinstance(space, spaces.Box) and space.shape and space.shape[0] > 0:
        return lambda a: jnp.clip(a, space.low, space.high)
    return lambda a: a


def _discrete(space) -> tuple[int, int, bool] | None:
    """(choices, values per choice, whether a scalar) of a discrete space, or None for a Box."""
    from gymnax.environments import spaces

    from obsjax.observation.spaces import MultiBinary

    if isinstance(space, MultiBinary):
        return space.n, 2, False
    if isinstance(space, spaces.Discrete):
        return 1, int(space.n), True
    return None


def _box_part(space, role: str):
    """A part of the paper's single Box policy for ``space``: (distribution part, sample -> env action)."""
    size = _discrete(space)
    if size is None:  # a Box: a Gaussian, clipped to its bounds at the env
        return part_for_space(space), _box_clip(space)
    n, k, scalar = size
    if role == "control" and scalar and k == 2:  # CartPole's push: the sign picks the action
        return diag_gaussian(1), lambda a: (a[..., 0] >= 0.0).astype(jnp.int32)

    def to_choice(a):  # the nearest of 0 .. k - 1, halves up (B's bit: skip if >= 0.5)
        choice = jnp.floor(jnp.clip(a, 0.0, k - 1.0) + 0.5).astype(jnp.int32)
        return choice[..., 0] if scalar else choice

    return diag_gaussian(n), to_choice


def _discrete_part(space):
    """A part of stable-baselines' MultiDiscrete policy: a categorical per choice (empty for no decision)."""
    size = _discrete(space)
    if size is None:
        return empty()
    n, k, scalar = size
    return categorical(k) if scalar else categoricals(n, k)


def input_scaler(obs_space, scaling: str = "raw") -> Callable[[jax.Array], jax.Array]:
    """``obs -> network input`` for ``scaling`` (``INPUT_SCALINGS``).

    ``"bounds"`` maps each component whose bounds are finite (below ``UNBOUNDED`` in magnitude) from
    ``[low, high]`` to ``[-1, 1]``, affinely, and leaves the others as they are: Mountain Car's
    velocity (|v| <= 0.07) then reaches the network on the scale of its position. Readings outside
    the bounds (Scenario A's noise) map outside [-1, 1]. Static, from the space alone: there are no
    running statistics to checkpoint, and training and evaluation read the same inputs."""
    if scaling not in INPUT_SCALINGS:
        raise ValueError(f"unknown input scaling {scaling!r}; valid: {', '.join(INPUT_SCALINGS)}")
    if scaling == "raw":
        return lambda obs: obs
    low = jnp.broadcast_to(jnp.asarray(obs_space.low, jnp.float32), obs_space.shape)
    high = jnp.broadcast_to(jnp.asarray(obs_space.high, jnp.float32), obs_space.shape)
    bounded = (jnp.abs(low) < UNBOUNDED) & (jnp.abs(high) < UNBOUNDED) & (high > low)
    center = jnp.where(bounded, (high + low) / 2, 0.0)
    half = jnp.where(bounded, (high - low) / 2, 1.0)
    return lambda obs: (obs - center) / half


def _is_empty(space) -> bool:
    return _discrete(space) is None and tuple(space.shape) == (0,)


def _parts(control_space, decision_space, head: str, family: str | None):
    """(ActionDist, to_env) of a head (``HEADS``) for the two action spaces."""
    if head not in HEADS:
        raise ValueError(f"unknown policy head {head!r}; valid: {', '.join(HEADS)}")
    if head == "factored":
        dist = ActionDist(part_for_space(control_space), part_for_space(decision_space, family))
        clip_c, clip_d = _box_clip(control_space), _box_clip(decision_space)
        return dist, lambda a: (clip_c(a[0]), clip_d(a[1]))
    all_discrete = _discrete(control_space) is not None and (
        _discrete(decision_space) is not None or _is_empty(decision_space)
    )
    if all_discrete:  # stable-baselines' MultiDiscrete: the samples are the env's actions
        return ActionDist(_discrete_part(control_space), _discrete_part(decision_space)), lambda a: a
    (c, to_c), (d, to_d) = _box_part(control_space, "control"), _box_part(decision_space, "decision")
    return ActionDist(c, d), lambda a: (to_c(a[0]), to_d(a[1]))


def make_policy(
    env,
    env_params,
    hidden: Sequence[int] = (64, 64),
    decision_family: str | None = None,
    head: str = "factored",
    network: str = "mlp",
    gru_size: int = 64,
    input_scaling: str = "raw",
    exploration: str = "white",
    sde_sample_freq: int = 0,
    sde_log_std_init: float = 0.0,
    ar1_rho: float = 0.0,
    ar1_parts: str = "control",
    reverse_mode_only: bool = False,
    weight_init: str = "orthogonal",
    freeze_decision: str = "off",
    clock_prior: int = 0,
    clock_prior_slope: float = 4.0,
) -> Policy:
    """The policy for any env with a Tuple (control, decision) action space (``CostlyObservation``).

    Each part's distribution follows its space (``distributions.part_for_space``). The decision's
    family can be asked for: ``decision_family``, else the env's own ``decision_family`` attribute
    where it declares one (``CostlyObservation`` passes on its scenario's), else the space decides.

    Box parts of a sampled action are clipped to their space's bounds before they reach the env,
    as stable-baselines clips Box actions; the unclipped sample is what log-probs are taken of.
    Both networks read the observation through ``input_scaler(space, input_scaling)``.
    ``exploration="gsde"`` (MLP only) explores with state-dependent noise (``_gsde_policy``),
    ``"ar1"`` (MLP only) with noise correlated in time (``_ar1_policy``, correlation ``ar1_rho``).
    ``reverse_mode_only`` (for an algorithm that never takes ``jax.jvp`` of the networks, PPO) gives
    the MLP networks a faster backward pass (``networks.MLP``); the parameters are the same.
    ``weight_init`` picks how the kernels start (``networks.WEIGHT_INITS``).
    ``freeze_decision`` (``FREEZES``) holds the decision at the starting actor's (``frozen_decision``).
    ``clock_prior`` (a period, 0: none) adds a clock's timing to the skip decision (``clock_prior_policy``),
    read from the env's age feature (``observation.memory``: its ``obs_names`` and ``age_max``).
    """
    if network not in NETWORKS:
        raise ValueError(f"unknown network {network!r}; valid: {', '.join(NETWORKS)}")
    check_weight_init(weight_init)
    check_exploration(exploration, network)
    control_space, decision_space = env.action_space(env_params).spaces
    family = decision_family if decision_family is not None else getattr(env, "decision_family", None)
    dist, to_env = _parts(control_space, decision_space, head, family)
    obs_space = env.observation_space(env_params)
    obs_dim = int(obs_space.shape[0])
    scale = input_scaler(obs_space, input_scaling)
    check_freeze_decision(freeze_decision, network, exploration)
    check_clock_prior(clock_prior, clock_prior_slope, network, exploration)
    if network == "gru":
        return _gru_policy(dist, to_env, obs_dim, tuple(hidden), int(gru_size), scale, weight_init)
    mlp = _mlp_policy(dist, to_env, obs_dim, tuple(hidden), scale, reverse_mode_only, weight_init)
    if clock_prior:
        mlp = clock_prior_policy(mlp, *age_input(env), int(clock_prior), float(clock_prior_slope))
    if exploration == "gsde":
        return _gsde_policy(mlp, tuple(hidden), scale, int(sde_sample_freq), float(sde_log_std_init))
    if exploration == "ar1":
        return _ar1_policy(mlp, float(ar1_rho), ar1_parts)
    return mlp if freeze_decision == "off" else frozen_decision(mlp, freeze_decision)


def check_clock_prior(period: int, slope: float = 4.0, network: str = "mlp", exploration: str = "white") -> None:
    """A clock prior's period is a whole number >= 0 (0: none), its slope > 0, and it takes the mlp
    network with white noise (``clock_prior_policy``)."""
    if int(period) != period or period < 0:
        raise ValueError(f"clock_prior must be a whole number of steps >= 0 (0: none), got {period}")
    if not slope > 0:
        raise ValueError(f"clock_prior_slope must be > 0, got {slope}")
    if period and (network != "mlp" or exploration != "white"):
        raise ValueError(
            f"a clock prior takes the mlp policy with white exploration, got policy {network} and exploration "
            f"{exploration}"
        )


def check_freeze_decision(freeze: str, network: str = "mlp", exploration: str = "white") -> None:
    """``freeze`` is one of ``FREEZES``; a held decision takes the mlp network with white noise: a
    GRU's state and gSDE's or AR(1)'s noise would have to be carried twice, once for each copy."""
    if freeze not in FREEZES:
        raise ValueError(f"unknown freeze_decision {freeze!r}; valid: {', '.join(FREEZES)}")
    if freeze != "off" and (network != "mlp" or exploration != "white"):
        raise ValueError(
            f"freeze_decision is for the mlp policy with white exploration, not policy {network!r} with "
            f"exploration {exploration!r}; valid with it: --policy mlp --exploration white"
        )


def frozen_decision(policy: Policy, how: str = "sampled") -> Policy:
    """``policy`` with its decision held: the actor's parameters are ``{"live": p, "decision": q}``,
    both made by ``policy.init``'s actor (so they start equal); the control's distribution is
    ``policy``'s at ``p``, the decision's at ``stop_gradient(q)``. The gradient of any loss in ``q``
    is zero, so TRPO's step (conjugate gradient from zero on a zero gradient) and Adam's leave it
    exactly as it is: the decision is the starting policy's for the whole run, and the trust region
    and KL are the control's alone (the decision's KL is zero; its entropy, a constant, is reported).

    ``how="mode"``: every step's decision is that distribution's mode (``explore``), as a
    deterministic evaluation takes it, so the control trains under the timing it is evaluated with.
    The log-prob recorded is still the distribution's, whose decision term, the same before and
    after any update, cancels from the likelihood ratio: the control's gradient is exact."""
    if how not in FREEZES[1:]:
        raise ValueError(f"unknown held decision {how!r}; valid: {', '.join(FREEZES[1:])}")
    if policy.recurrent or policy.explore is not None:
        raise ValueError("frozen_decision takes a memoryless policy with white noise")

    def init(key):
        params = policy.init(key)
        return {**params, "actor": {"live": params["actor"], "decision": params["actor"]}}

    def actor(params, carry, obs):
        carry, (control, _) = policy.actor(params["live"], carry, obs)
        _, (_, decision) = policy.actor(jax.lax.stop_gradient(params["decision"]), carry, obs)
        return carry, (control, decision)

    def explore(params, carry, obs, key):
        carry, dist_params = actor(params, carry, obs)
        control, _ = policy.dist.sample(key, dist_params)  # the draw a sampled decision's run makes too
        return carry, dist_params, (control, policy.dist.decision.mode(dist_params[1]))

    return policy._replace(init=init, actor=actor, explore=explore if how == "mode" else None)


def age_input(env) -> tuple[int, int]:
    """(index, age_max) of the first sensor's scaled age in ``env``'s observation (``MemoryFeatures``)."""
    names = tuple(getattr(env, "obs_names", ()))
    ages = [i for i, n in enumerate(names) if n.startswith("age_")]
    if not ages or not hasattr(env, "age_max"):
        raise ValueError("a clock prior reads the age feature: give the env memory features with age (--features age)")
    return ages[0], int(env.age_max)


def clock_prior_policy(policy: Policy, age_index: int, age_max: int, period: int, slope: float = 4.0) -> Policy:
    """``policy`` with a clock's timing added to its skip decision (beyond the paper): the skip
    logit gets ``-slope * (age - (period - 1.5))``, age being the steps since the last fresh reading
    (read back from the scaled age feature at ``age_index``, times ``age_max``). That is ``slope *
    0.5`` or more while the reading is younger than ``period - 1`` steps and ``-slope * 0.5`` or less
    from then on, so the mode skips ``period - 1`` steps and samples the next: a sample every
    ``period`` steps, the periodic schedule's, while the network's own logit is small (a fresh one
    is, its output layer scaled 0.01). The network learns what it adds to the clock, state by state:
    residual learning on a fixed schedule. The prior has no parameters; log-probs, entropy, KL and
    their gradients are of the whole logit.

    For a memoryless actor with white noise whose decision is one skip bit: a Bernoulli (its logit
    is of a skip) or a two-way categorical (take, skip; the prior goes on the skip's logit)."""
    part = policy.dist.decision
    if not (part.name == "bernoulli" and part.num_inputs == 1) and not (
        part.name == "categorical" and part.num_inputs == 2
    ):
        raise ValueError(
            f"a clock prior adds to one skip bit's logit (scenario B's decision as a bernoulli or a 2-way "
            f"categorical); this decision is {part.name} with {part.num_inputs} output(s) (the paper's head makes "
            f"a continuous control's skip bit a Box dimension: use policy_head factored, --policy-head factored)"
        )
    if policy.recurrent or policy.explore is not None:
        raise ValueError("a clock prior takes a memoryless policy with white noise")
    if not 1 <= period <= age_max:
        raise ValueError(f"the clock prior's period must be in 1..age_max ({age_max}), got {period}")

    def actor(params, carry, obs):
        carry, (control, decision) = policy.actor(params, carry, obs)
        age = obs[..., age_index] * age_max
        prior = -slope * (age - (period - 1.5))
        if part.name == "bernoulli":
            decision = decision + prior
        else:
            decision = decision.at[..., 1].add(prior)
        return carry, (control, decision)

    return policy._replace(actor=actor)


def _mlp_policy(
    dist: ActionDist, to_env, obs_dim: int, hidden: tuple[int, ...], scale, reverse_mode_only: bool = False,
    weight_init: str = "orthogonal",
) -> Policy:  # fmt: skip
    """The ``"mlp"`` network (the paper's): separate tanh MLPs, a state-independent log std."""
    actor_net = MLP(
        hidden, max(dist.num_outputs, 1), 0.01, reverse_mode_only=reverse_mode_only, weight_init=weight_init
    )
    critic_net = MLP(hidden, 1, 1.0, reverse_mode_only=reverse_mode_only, weight_init=weight_init)

    def init(key):
        ka, kc = jax.random.split(key)
        dummy = jnp.zeros((obs_dim,))
        logstd = tuple(jnp.zeros((d,)) for d in dist.logstd_dims)
        return init_drawing_once(
            lambda: {
                "actor": {"net": actor_net.init(ka, dummy), "logstd": logstd},
                "critic": critic_net.init(kc, dummy),
            }
        )

    def actor(params, carry, obs):
        out = actor_net.apply(params["net"], scale(obs))[..., : dist.num_outputs]
        return carry, dist.from_outputs(out, params["logstd"])

    def critic(params, obs, memory=None):
        return critic_net.apply(params, scale(obs))[..., 0]

    return Policy(
        dist=dist,
        init=init,
        actor=actor,
        critic=critic,
        initial_carry=lambda n: (),
        reset_carry=lambda carry, done: carry,
        to_env=to_env,
    )


def _gru_policy(
    dist: ActionDist, to_env, obs_dim: int, hidden: tuple[int, ...], gru_size: int, scale=lambda obs: obs,
    weight_init: str = "orthogonal",
) -> Policy:  # fmt: skip
    """The ``"gru"`` network (see the module docs): a recurrent actor, a critic reading its state."""
    if gru_size < 1:
        raise ValueError(f"gru_size must be >= 1, got {gru_size}")
    actor_net = RecurrentMLP(hidden, gru_size, max(dist.num_outputs, 1), 0.01, weight_init=weight_init)
    critic_net = MLP(hidden, 1, 1.0, weight_init=weight_init)

    def initial_carry(n):
        return jnp.zeros((n, gru_size), jnp.float32)

    def init(key):
        ka, kc = jax.random.split(key)
        logstd = tuple(jnp.zeros((d,)) for d in dist.logstd_dims)
        return init_drawing_once(
            lambda: {
                "actor": {"net": actor_net.init(ka, jnp.zeros((gru_size,)), jnp.zeros((obs_dim,))), "logstd": logstd},
                "critic": critic_net.init(kc, jnp.zeros((obs_dim + gru_size,))),
            }
        )

    def actor(params, carry, obs):
        carry, out = actor_net.apply(params["net"], carry, scale(obs))
        return carry, dist.from_outputs(out[..., : dist.num_outputs], params["logstd"])

    def critic(params, obs, memory=None):
        if memory is None:
            raise ValueError("the GRU policy's critic reads the actor's state: pass memory=")
        return critic_net.apply(params, jnp.concatenate([scale(obs), jax.lax.stop_gradient(memory)], -1))[..., 0]

    def reset_carry(carry, done):
        return jnp.where(jnp.asarray(done)[..., None], 0.0, carry)

    def sequence_actor(params, carry0, obs, starts):  # what a scan of ``actor`` gives, computed faster
        out = recurrent_mlp_sequence(actor_net, params["net"], carry0, scale(obs), starts)
        return dist.from_outputs(out[..., : dist.num_outputs], params["logstd"])

    return Policy(
        dist=dist,
        init=init,
        actor=actor,
        critic=critic,
        initial_carry=initial_carry,
        reset_carry=reset_carry,
        to_env=to_env,
        recurrent=True,
        sequence_actor=sequence_actor,
    )


def check_exploration(exploration: str, network: str = "mlp") -> str:
    if exploration not in EXPLORATIONS:
        raise ValueError(f"unknown exploration {exploration!r}; valid: {', '.join(EXPLORATIONS)}")
    if exploration in ("gsde", "ar1") and network != "mlp":
        raise ValueError(f"exploration {exploration} is for the mlp policy only, not {network!r}; valid with it: white")
    return exploration


def check_ar1_parts(parts: str) -> str:
    if parts not in AR1_PARTS:
        raise ValueError(f"unknown ar1_parts {parts!r}; valid: {', '.join(AR1_PARTS)}")
    return parts


class SdeNoise(NamedTuple):
    """gSDE's carry: each Gaussian part's exploration matrix per env (N, latent, d), and the steps
    since the episode started (``age``: a new matrix is drawn at 0, and every ``sample_freq``)."""

    matrices: tuple
    age: jax.Array


def _gsde_policy(mlp: Policy, hidden: tuple[int, ...], scale, sample_freq: int, log_std_init: float) -> Policy:
    """The MLP policy ``mlp`` with generalized state-dependent exploration (gSDE; beyond the paper):
    its networks and critic, another log std and actor, and noise of its own.

    stable-baselines3's ``StateDependentNoiseDistribution`` with ``full_std`` and the features
    detached (its defaults): each Gaussian part's noise is ``phi(o) @ W``, with ``phi`` the actor's
    last hidden layer (its gradient stopped) and ``W`` a (latent, d) matrix of independent
    N(0, sigma_ij^2) entries, sigma = exp(log_std) a learned (latent, d) parameter initialised to
    ``log_std_init``. ``W`` is drawn per env at each episode's start and, with ``sample_freq`` k > 0,
    again every k steps (stable-baselines3 draws it per rollout and every ``sde_sample_freq``
    steps); between draws the noise is a smooth function of the state, so exploration is
    correlated in time, as pumping Mountain Car needs. The distribution the algorithms see, for
    log-probs, entropy and KL, is each action's marginal over ``W``: a diagonal Gaussian with
    mean mu(o) and variance ``phi(o)^2 @ sigma^2 + SDE_EPS``, state-dependent. Parts that are not
    Gaussian (a Bernoulli or categorical decision) are sampled as before."""
    dist = mlp.dist
    dims = dist.logstd_dims
    if not any(dims):
        raise ValueError(
            "exploration gsde needs a Gaussian (Box) action part, and this policy's action has none; valid: white"
        )
    sample_freq = int(sample_freq)
    if sample_freq < 0:
        raise ValueError(f"sde_sample_freq must be >= 0 (0: once an episode), got {sample_freq}")
    latent = hidden[-1]
    actor_net = MLP(hidden, max(dist.num_outputs, 1), 0.01, features=True)  # mlp's actor, with its features

    def init(key):
        params = mlp.init(key)
        params["actor"]["logstd"] = tuple(jnp.full((latent, d), log_std_init, jnp.float32) for d in dims)
        return params

    def forward(params, obs):
        out, phi = actor_net.apply(params["net"], scale(obs))
        phi = jax.lax.stop_gradient(phi)
        logstd = tuple(0.5 * jnp.log((phi**2) @ jnp.exp(2.0 * s) + SDE_EPS) for s in params["logstd"])
        return dist.from_outputs(out[..., : dist.num_outputs], logstd), phi

    def actor(params, carry, obs):
        return carry, forward(params, obs)[0]

    def initial_carry(n):
        return SdeNoise(tuple(jnp.zeros((n, latent, d), jnp.float32) for d in dims), jnp.zeros((n,), jnp.int32))

    def reset_carry(carry, done):
        return carry._replace(age=jnp.where(done, 0, carry.age))

    def explore(params, carry, obs, key):
        p, phi = forward(params, obs)
        k_parts, k_matrices = jax.random.split(key)
        part_keys = jax.random.split(k_parts)  # as ``dist.sample`` splits, for the parts that are not Gaussian
        fresh = carry.age == 0 if sample_freq == 0 else carry.age % sample_freq == 0
        matrices, sample = [], []
        parts = (dist.control, dist.decision)
        for i, (d, s, w) in enumerate(zip(dims, params["logstd"], carry.matrices)):
            if d == 0:
                matrices.append(w)
                sample.append(parts[i].sample(part_keys[i], p[i]))
                continue
            drawn = jnp.exp(s) * jax.random.normal(jax.random.fold_in(k_matrices, i), w.shape)
            w = jnp.where(fresh[..., None, None], drawn, w)
            matrices.append(w)
            sample.append(p[i][0] + jnp.einsum("...l,...ld->...d", phi, w))
        return SdeNoise(tuple(matrices), carry.age + 1), p, tuple(sample)

    return mlp._replace(init=init, actor=actor, initial_carry=initial_carry, reset_carry=reset_carry, explore=explore)


class Ar1Noise(NamedTuple):
    """AR(1) exploration's carry: each Gaussian part's last standard-normal noise per env (N, d),
    and whether the next step starts an episode (``fresh``: its noise is then drawn anew)."""

    eps: tuple
    fresh: jax.Array


def _ar1_policy(mlp: Policy, rho: float, parts: str = "control") -> Policy:
    """The MLP policy ``mlp`` exploring with AR(1) noise (beyond the paper): the same networks,
    distribution and log-probs, each Gaussian part's sample ``mean + std * eps_t`` with

        eps_t = rho * eps_{t-1} + sqrt(1 - rho^2) * z_t,   z_t ~ N(0, I),   eps_0 = z_0,

    drawn anew at each episode's start: an Ornstein-Uhlenbeck process sampled every step, its
    variance 1 at every step. So each action's marginal is exactly the distribution the algorithms
    are told of (white noise's, mean mu(o_t) and std exp(log_std)), while consecutive draws are
    correlated (``rho``; the noise forgets in about 1 / (1 - rho) steps), so exploration can push
    the same way for many steps, as pumping Mountain Car needs. The algorithms still treat each
    step's draw as independent: the policy gradient's estimate is then biased by the correlation
    (what is measured is whether it learns). ``z_t`` is drawn with the keys ``dist.sample`` would
    use, so ``rho = 0`` samples exactly what white noise samples. ``parts`` (``AR1_PARTS``) says
    which Gaussian parts are correlated: the control only, or the decision too (a Box decision of
    the paper's head); the others, and parts that are not Gaussian (a Bernoulli or categorical
    decision), are sampled as before."""
    check_ar1_parts(parts)
    rho = float(rho)
    if not 0.0 <= rho < 1.0:
        raise ValueError(f"ar1_rho must be in [0, 1) (0: white noise), got {rho}")
    dist = mlp.dist
    dims = dist.logstd_dims if parts == "all" else (dist.logstd_dims[0], 0)
    if not any(dims):
        what = "a Gaussian (Box) action part" if parts == "all" else "a Gaussian (Box) control"
        raise ValueError(f"exploration ar1 needs {what}, and this policy's action has none; valid: white")
    innovation = float(jnp.sqrt(1.0 - rho**2))  # float32's root, as every run so far used

    def initial_carry(n):
        return Ar1Noise(tuple(jnp.zeros((n, d), jnp.float32) for d in dims), jnp.ones((n,), bool))

    def reset_carry(carry, done):
        return carry._replace(fresh=carry.fresh | done)

    def explore(params, carry, obs, key):
        _, p = mlp.actor(params, (), obs)
        part_keys = jax.random.split(key)  # as ``dist.sample`` splits
        eps, sample = [], []
        for i, (part, d, last) in enumerate(zip((dist.control, dist.decision), dims, carry.eps)):
            if d == 0:
                eps.append(last)
                sample.append(part.sample(part_keys[i], p[i]))
                continue
            mean, logstd = p[i]
            z = jax.random.normal(part_keys[i], mean.shape)
            e = jnp.where(carry.fresh[..., None], z, rho * last + innovation * z)
            eps.append(e)
            sample.append(mean + jnp.exp(logstd) * e)
        return Ar1Noise(tuple(eps), jnp.zeros_like(carry.fresh)), p, tuple(sample)

    return mlp._replace(initial_carry=initial_carry, reset_carry=reset_carry, explore=explore)
