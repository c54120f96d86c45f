"""Observation scenarios: what the agent decides about its next observation, and what it gets.

A scenario is a small pure object made by a factory. Given the decision, the true observation
and the last acquired one, its ``acquire`` returns an ``Acquisition``:

- ``seen``: the observation the agent receives;
- ``beta``: the accuracy actually applied, one per sensor. A skipped sensor reports 1, as in the
  paper's implementation ("we have mapped infinity to 1", Section 4.1); ``sampled`` tells the
  two apart;
- ``sampled``: whether each sensor took a fresh reading;
- ``cost``: the observation cost c, so that the shaped reward is r~ = r - c.

Scenarios:

=================  ==============================  =============================================
name               decision                        cost c
=================  ==============================  =============================================
``none``           nothing (shape (0,))            0
``A``              beta in [lo, hi]^n (float)      cost model, default -kappa * mean(beta) (eq. 10)
``B``              skip bit (int, 1 = skip)        kappa if a sample is taken (A.2: r + kappa g)
``levels``         level index k (int)             kappa * weight_k
``component-skip`` skip bit per sensor (int, (n,)) kappa * mean_i(taken_i)
``random-skip``    none: skips with probability p   kappa if a sample is taken
``timer``          delay index k (int): next sample kappa if a sample is taken
                   k + 1 steps on; read only when
                   a fresh reading was just seen
``periodic``       none: samples every k-th step    kappa if a sample is taken
``fixed-beta``     none: beta fixed for all sensors as A
``send-on-delta``  none: samples when the reading   kappa if a sample is taken
                   has moved more than delta Q
                   from the held one
=================  ==============================  =============================================

The last four are fixed schedules, not decisions: the baselines that show what learning to
observe buys. Their setting (p, k, beta or delta) is the traced param ``schedule``, so a grid of
them vmaps like kappa does. ``send-on-delta`` is a rule of the sensor, not of the agent: it reads
the true observation to decide, which no agent can (event-triggered sampling's send-on-delta).

The skip convention follows the paper's decision variable beta in {0, 1}, where 1 means no
sample. Scenario B is the two-level case ``levels(betas=(beta_F, inf), weights=(1, 0))``.

Besides its dynamics, each scenario declares what the rest of the library needs to know about it,
so that no other module compares a scenario's name to a string:

- ``decision_family``: the distribution a policy should use for the decision (``"gaussian"``,
  ``"bernoulli"``, ``"categorical"``, or ``None`` for no decision);
- ``cost_weight``: which of a preset's cost weights applies (``"kappa_A"``, ``"kappa_B"`` or ``None``);
- ``shows``: what the figures draw over the observation space (``"beta"``: the noise level, or
  ``"skip"``: the skip frequency), and ``per_sensor``: one curve per sensor, or one for all;
- ``frontier_axis``: the sweep's x-axis (``"mean_beta"`` or ``"observation_fraction"``), and
  ``baselines``: the fixed schedules a sweep of it compares against;
- for a fixed schedule, ``matched_schedules``: its settings that match a learned agent's
  (observation fraction, mean beta).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from gymnax.environments import spaces as gspaces

from obsjax.envs.batched import LARGE_BATCH, Uniforms, drawn
from obsjax.observation.costs import CostModel, get_cost_model
from obsjax.observation.noise import NoiseModel, get_noise_model
from obsjax.observation.sensors import Sensors, mean_over_sensors
from obsjax.observation.spaces import MultiBinary


class Acquisition(NamedTuple):
    seen: jax.Array
    beta: jax.Array
    sampled: jax.Array
    cost: jax.Array


@dataclass(frozen=True, kw_only=True, eq=False)
class Scenario:
    """A scenario's dynamics and its declared semantics (see the module docs). Build it by keyword."""

    name: str
    decision_space: Callable[[int], gspaces.Space]
    decision_shape: Callable[[int], tuple[int, ...]]
    decision_dtype: Any
    # (key, decision, obs, held_obs, params, sensors, t) -> Acquisition; t: the env's step count
    # in the episode after this step (1 on the first step), for schedules that depend on it
    acquire: Callable[..., Acquisition]
    # the distribution family of the decision, for a policy (None: there is no decision)
    decision_family: str | None
    # which cost weight of a preset applies: "kappa_A", "kappa_B", or None (no cost)
    cost_weight: str | None
    # what the figures draw: "beta" (noise level) or "skip" (skip frequency); one curve per sensor?
    shows: str = "skip"
    per_sensor: bool = False
    # the sweep's x-axis and the fixed schedules it compares against (empty: not swept)
    frontier_axis: str = "observation_fraction"
    baselines: tuple[str, ...] = ()
    # fixed schedules only: the settings matching learned agents' [(observation fraction, mean beta)]
    matched_schedules: Callable[[list[tuple[float, float]]], list[float]] | None = None
    # fixed schedules only: how the frontier figure labels each of its points by its setting (a
    # format of the value; None: unlabelled, where the points sit at the learned agents' fractions)
    schedule_label: str | None = None
    # extra params this scenario reads, as NumPy arrays: {"level_beta": ..., "level_weight": ...,
    # "schedule": ...}
    param_defaults: dict[str, np.ndarray] = field(default_factory=dict)
    # whether ``acquire`` draws random numbers; if not, the wrapper spends no key split on it
    uses_key: bool = True
    # n sensors -> how many numbers uniform on [-1, 1) ``acquire`` reads when handed them drawn ahead
    # (``obsjax.envs.batched.Uniforms``) in place of its key; None: it needs a key. The batched
    # stepping draws a whole batch's in one call (docs/benchmarks.md)
    draws: Callable[[int], int] | None = None
    # the batched stepping's resets from a pool (one per ``batched.RESET_POOL_DIVISOR`` envs) from this
    # many envs on, whatever the env's ``reset_pool_divisor`` (None: the env's divisor at every size)
    pooled_resets_from: int | None = None
    # whether ``acquire`` reads ``t``: the wrapped env's state must then count steps (``time``)
    needs_step_count: bool = False
    # (raw decision, params) -> whether it is a decision this scenario defines (e.g. a bit in {0, 1});
    # an invalid one is replaced by ``fallback(n, params)``, a full-accuracy sample at full cost
    valid: Callable[[Any, Any], Any] = field(default=lambda decision, params: jnp.asarray(True))
    # (n sensors, params) -> the decision that reads every sensor exactly at full cost; None: zeros
    # of the decision's shape and dtype (beta 0 in A, "take" for the skip bits)
    fallback: Callable[[int, Any], Any] | None = None
    # a scenario that remembers something between steps (the timer's countdown): () -> its value at
    # an episode's start; ``acquire`` then also takes ``carry=`` and returns ``(Acquisition, carry)``
    initial_carry: Callable[[], Any] | None = None
    # a scenario that does not read every decision (the timer, while its countdown runs): carry (its
    # value before the step) -> whether this step's decision is read; None: every decision is read.
    # The wrapper reports it as ``info["decision_read"]``, and training can leave unread decisions out
    # of the policy's log-prob, entropy and KL (``TrainConfig.mask_unread``)
    reads_decision: Callable[[Any], Any] | None = None
    # the noise model of its noisy readings (None: every reading it takes is exact), for the Kalman fill
    noise: NoiseModel | None = None

    def __post_init__(self):
        checks = {
            "decision_family": (self.decision_family, DECISION_FAMILIES),
            "cost_weight": (self.cost_weight, COST_WEIGHTS),
            "shows": (self.shows, SHOWS),
            "frontier_axis": (self.frontier_axis, FRONTIER_AXES),
        }
        for what, (value, valid) in checks.items():
            if value not in valid:
                raise ValueError(
                    f"scenario {self.name!r}: unknown {what} {value!r}; valid: {', '.join(map(str, valid))}"
                )

    @property
    def is_schedule(self) -> bool:
        """A fixed schedule: the agent decides nothing, and the setting is the traced param ``schedule``."""
        return self.matched_schedules is not None

    @property
    def chooses_accuracy(self) -> bool:
        """Whether observation accuracy varies at all (by a decision or a schedule): what figures can show."""
        return self.decision_family is not None or self.is_schedule


def _finite(decision, params):
    """A noise level per sensor is valid if finite (out of bounds is clipped, never cheaper than the bound)."""
    return jnp.all(jnp.isfinite(decision))


def _bits(decision, params):
    """Take/skip bits are valid if every one is exactly 0 or 1 (not 0.7, 2, -1 or NaN)."""
    d = jnp.asarray(decision, jnp.float32)
    return jnp.all((d == 0.0) | (d == 1.0))


def _index_below(decision, k):
    """Whether ``decision`` is a whole number in [0, k) (not 0.5, -1, k or NaN)."""
    d = jnp.asarray(decision)
    if jnp.issubdtype(d.dtype, jnp.integer):  # whole and finite already: only the range to check
        return (d >= 0) & (d < k)
    d = d.astype(jnp.float32)
    return jnp.isfinite(d) & (d == jnp.round(d)) & (d >= 0) & (d < k)


def _level_index(decision, params):
    """A level index is valid if it is a whole number in [0, K)."""
    return _index_below(decision, params.level_beta.shape[0])


def _most_expensive_level(n, params):
    return jnp.argmax(params.level_weight).astype(jnp.int32)


DECISION_FAMILIES = (None, "gaussian", "bernoulli", "categorical")
COST_WEIGHTS = (None, "kappa_A", "kappa_B")
SHOWS = ("beta", "skip")
FRONTIER_AXES = ("observation_fraction", "mean_beta")


LEARNED = ("none", "A", "B", "levels", "component-skip", "timer")
# Fixed observation schedules: the agent makes no decision; the baselines of ``python -m obsjax.sweep``
# (send-on-delta, the sensor's own trigger, trains with ``train`` only)
SCHEDULES = ("random-skip", "periodic", "fixed-beta", "send-on-delta")
SCENARIOS = LEARNED + SCHEDULES


def _check_beta(name: str, value: float) -> float:
    value = float(value)
    if not 0.0 <= value <= 1.0:
        raise ValueError(f"{name} must lie in [0, 1], got {value}")
    return value


def _fresh(key, obs, beta, params, sensors: Sensors, noise: NoiseModel) -> jax.Array:
    return sensors.perturb(obs, noise.sample(key, beta, params.Q))


def _one_per_sensor(noise: NoiseModel) -> Callable[[int], int] | None:
    """The ``draws`` of a scenario whose only random numbers are one noise draw per sensor."""
    return (lambda n: n) if noise.takes_uniforms else None


def _no_decision(n: int) -> gspaces.Space:
    return gspaces.Box(0.0, 1.0, (0,), jnp.float32)


def _take_or_hold(take, reading, held, beta_f, params, sensors: Sensors) -> Acquisition:
    """The whole observation: ``reading`` (at accuracy ``beta_f``) if ``take``, else the held one; cost kappa per "
    "sample."""
    seen = jnp.where(take, reading, held)
    beta = jnp.where(take, beta_f, 1.0) * jnp.ones(sensors.n)
    return Acquisition(seen, beta, jnp.full(sensors.n, take), params.kappa * take.astype(jnp.float32))


def _fixed_accuracy(beta_f: float, noise: NoiseModel):
    """The fresh reading at a fixed accuracy ``beta_f``: the exact observation, with no draw, when it is 0."""
    if beta_f == 0.0:
        return lambda key, obs, params, sensors: obs
    return lambda key, obs, params, sensors: _fresh(key, obs, jnp.full(sensors.n, beta_f), params, sensors, noise)


def none() -> Scenario:
    """The original task: the exact observation every step, at no cost, and no decision."""

    def acquire(key, decision, obs, held, params, sensors, t):
        n = sensors.n
        return Acquisition(obs, jnp.zeros(n), jnp.ones(n, bool), jnp.zeros((), jnp.float32))

    return Scenario(
        name="none",
        decision_space=_no_decision,
        decision_shape=lambda n: (0,),
        decision_dtype=jnp.float32,
        acquire=acquire,
        decision_family=None,
        cost_weight=None,
        uses_key=False,
    )


def continuous(
    noise: str | NoiseModel = "uniform",
    cost: str | CostModel = "inaccuracy-bonus",
    beta_bounds: Sequence[float] = (0.0, 1.0),
) -> Scenario:
    """Scenario A: a noise level beta_i per sensor, clipped to ``beta_bounds`` when applied.

    o~ = perturb(o, noise(beta, Q)); with the default uniform noise, o~_i = o_i + Q_i D_i,
    D_i ~ U(-beta_i, beta_i) (eqs. 9, 14). Every sensor is read every step.
    """
    noise, cost = get_noise_model(noise), get_cost_model(cost)
    lo, hi = (_check_beta("beta_bounds[0]", beta_bounds[0]), _check_beta("beta_bounds[1]", beta_bounds[1]))
    if lo > hi:
        raise ValueError(f"beta_bounds must have low <= high, got {tuple(beta_bounds)}")

    def acquire(key, decision, obs, held, params, sensors, t):
        beta = jnp.clip(decision.astype(jnp.float32), lo, hi)
        seen = _fresh(key, obs, beta, params, sensors, noise)
        return Acquisition(seen, beta, jnp.ones(sensors.n, bool), cost.cost(beta, params))

    return Scenario(
        name="A",
        noise=noise,
        decision_space=lambda n: gspaces.Box(lo, hi, (n,), jnp.float32),
        decision_shape=lambda n: (n,),
        decision_dtype=jnp.float32,
        acquire=acquire,
        decision_family="gaussian",
        cost_weight="kappa_A",
        shows="beta",
        per_sensor=True,
        frontier_axis="mean_beta",
        baselines=("fixed-beta",),
        valid=_finite,
        draws=_one_per_sensor(noise),
        # measured: at 65536 envs CartPole A stepped 1.00-1.28x faster with a pool than with a reset
        # for every env (nine runs), Mountain Car A 1.15-1.22x; at 8192 the pool lost or tied
        # (docs/benchmarks.md)
        pooled_resets_from=LARGE_BATCH,
    )


def skip(beta_f: float = 0.0, noise: str | NoiseModel = "uniform") -> Scenario:
    """Scenario B: take the whole observation (at accuracy ``beta_f``, default exact) or skip it.

    On a skip the agent sees the last acquired observation (hold-last, Section 4.1). Cost:
    kappa when a sample is taken, 0 otherwise (r~ = r + kappa_B g, g = -1 for a sample, A.2).
    """
    beta_f = _check_beta("beta_f", beta_f)
    noise = get_noise_model(noise)
    reading = _fixed_accuracy(beta_f, noise)

    def acquire(key, decision, obs, held, params, sensors, t):
        return _take_or_hold(decision == 0, reading(key, obs, params, sensors), held, beta_f, params, sensors)

    return Scenario(
        name="B",
        noise=noise,
        decision_space=lambda n: gspaces.Discrete(2),
        decision_shape=lambda n: (),
        decision_dtype=jnp.int32,
        acquire=acquire,
        decision_family="bernoulli",
        cost_weight="kappa_B",
        baselines=("random-skip", "periodic"),
        uses_key=beta_f > 0,
        valid=_bits,
        draws=_one_per_sensor(noise),
    )


DEFAULT_LEVELS = ((0.0, 0.5, math.inf), (1.0, 0.5, 0.0))


def levels(
    betas: Sequence[float] = DEFAULT_LEVELS[0],
    weights: Sequence[float] = DEFAULT_LEVELS[1],
    noise: str | NoiseModel = "uniform",
) -> Scenario:
    """Preset accuracy levels: choose one of K levels beta_k for the whole observation.

    A level with beta_k = inf takes no sample (hold-last). Cost: kappa * weight_k. The betas and
    weights become the traced params ``level_beta`` and ``level_weight``. The default levels are
    exact (weight 1), half noise (weight 0.5) and skip (weight 0), a beyond-the-paper choice.
    """
    betas_np, weights_np = np.asarray(betas, np.float32), np.asarray(weights, np.float32)
    if betas_np.ndim != 1 or betas_np.size < 2 or betas_np.shape != weights_np.shape:
        raise ValueError(
            f"levels need matching 1-D betas and weights with at least 2 levels, got {list(betas)} and {list(weights)}"
        )
    finite = betas_np[np.isfinite(betas_np)]
    if np.any(np.isnan(betas_np)) or np.any(finite < 0) or np.any(finite > 1) or np.any(betas_np < 0):
        raise ValueError(f"level betas must lie in [0, 1] or be inf (no sample), got {list(betas)}")
    if np.any(~np.isfinite(weights_np)) or np.any(weights_np < 0):
        raise ValueError(f"level weights must be finite and >= 0, got {list(weights)}")
    noise = get_noise_model(noise)
    num_levels = betas_np.size

    def acquire(key, decision, obs, held, params, sensors, t):
        b = params.level_beta[decision]
        no_sample = jnp.isinf(b)
        level_beta = jnp.where(no_sample, 0.0, b)
        fresh = _fresh(key, obs, jnp.full(sensors.n, level_beta), params, sensors, noise)
        seen = jnp.where(no_sample, held, fresh)
        beta = jnp.where(no_sample, 1.0, b) * jnp.ones(sensors.n)
        cost = params.kappa * params.level_weight[decision]
        return Acquisition(seen, beta, jnp.full(sensors.n, ~no_sample), cost)

    return Scenario(
        name="levels",
        noise=noise,
        decision_space=lambda n: gspaces.Discrete(num_levels),
        decision_shape=lambda n: (),
        decision_dtype=jnp.int32,
        acquire=acquire,
        decision_family="categorical",
        cost_weight="kappa_B",
        param_defaults={"level_beta": betas_np, "level_weight": weights_np},
        valid=_level_index,
        fallback=_most_expensive_level,
        draws=_one_per_sensor(noise),
    )


def component_skip(beta_f: float = 0.0, noise: str | NoiseModel = "uniform") -> Scenario:
    """Beyond the paper: a take/skip bit per sensor, each sensor held on its own.

    Cost: kappa * mean_i(taken_i), so taking every sensor costs what one Scenario B sample does
    and the paper's kappa_B carries over.
    """
    beta_f = _check_beta("beta_f", beta_f)
    noise = get_noise_model(noise)
    reading = _fixed_accuracy(beta_f, noise)

    def acquire(key, decision, obs, held, params, sensors, t):
        take = decision == 0
        # each observation component's bit: its sensor's (no gather where they are one to one: 15% of a step)
        one_to_one = tuple(sensors.obs_index) == tuple(range(len(sensors.obs_index)))
        take_obs = take if one_to_one else take[jnp.asarray(sensors.obs_index)]
        seen = jnp.where(take_obs, reading(key, obs, params, sensors), held)
        beta = jnp.where(take, beta_f, 1.0)
        cost = params.kappa * mean_over_sensors(take.astype(jnp.float32))
        return Acquisition(seen, beta, take, cost)

    return Scenario(
        name="component-skip",
        noise=noise,
        decision_space=MultiBinary,
        decision_shape=lambda n: (n,),
        decision_dtype=jnp.int32,
        acquire=acquire,
        decision_family="bernoulli",
        cost_weight="kappa_B",
        per_sensor=True,
        uses_key=beta_f > 0,
        valid=_bits,
        draws=_one_per_sensor(noise),
    )


TIMER_MAX = 10  # the timer scenario's longest delay, in steps, by default


def timer(max_delay: int = TIMER_MAX) -> Scenario:
    """Beyond the paper, after Bellinger et al.'s multi-step observationless agent: commit to when
    the next sample comes.

    When the agent sees a fresh reading (an episode's first observation, or the step after a
    sample), its decision k in {0, ..., K - 1} (``Discrete(K)``, K = ``max_delay``) is a delay of
    d = k + 1 steps: the next d - 1 outcomes are held and the d-th is sampled, exactly. While the
    timer runs no decision is read: whatever the agent outputs then changes nothing and costs
    nothing. Cost: kappa per sample, as Scenario B, so a constant delay d is ``periodic`` with k = d.
    An invalid decision (not a whole number in [0, K)) is the fallback delay 1: a sample now, at full cost.
    The countdown is the wrapper state's ``carry``: the steps left until the next sample, 0 when a
    decision is read.
    """
    if int(max_delay) != max_delay or max_delay < 1:
        raise ValueError(f"the timer's max_delay K must be an integer >= 1, got {max_delay}")
    K = int(max_delay)

    def acquire(key, decision, obs, held, params, sensors, t, carry):
        ready = carry == 0  # a fresh reading was just seen: the decision is read
        wait = jnp.where(ready, decision + 1, carry) - 1  # steps left after this one
        take = wait == 0
        return _take_or_hold(take, obs, held, 0.0, params, sensors), wait.astype(jnp.int32)

    return Scenario(
        name="timer",
        decision_space=lambda n: gspaces.Discrete(K),
        decision_shape=lambda n: (),
        decision_dtype=jnp.int32,
        acquire=acquire,
        decision_family="categorical",
        cost_weight="kappa_B",
        baselines=("random-skip", "periodic"),
        uses_key=False,
        valid=lambda decision, params: _index_below(decision, K),
        initial_carry=lambda: jnp.int32(0),
        reads_decision=lambda carry: carry == 0,
    )


def _schedule_value(name: str, value: float, low: float, high: float) -> np.ndarray:
    value = float(value)
    if not low <= value <= high:
        raise ValueError(f"{name} must lie in [{low}, {high}], got {value}")
    return np.asarray(value, np.float32)


PERIODS = (1, 2, 3, 4)  # the periodic baseline is always matched at these k too, to show where it breaks


def _match_skip_probability(learned: list[tuple[float, float]]) -> list[float]:
    """random-skip at each learned observation fraction f: skip with probability 1 - f."""
    return [float(min(max(v, 0.0), 1.0)) for v in sorted({round(1.0 - f, 3) for f, _ in learned})]


def _match_period(learned: list[tuple[float, float]]) -> list[float]:
    """periodic at each learned fraction f: a sample every k = round(1 / f) steps, and k = 1-4 besides."""
    periods = {max(int(round(1.0 / max(f, 1e-3))), 1) for f, _ in learned} | set(PERIODS)
    return [float(k) for k in sorted(periods)]


def _match_beta(learned: list[tuple[float, float]]) -> list[float]:
    """fixed-beta at each learned mean beta."""
    return [float(min(max(v, 0.0), 1.0)) for v in sorted({round(b, 3) for _, b in learned})]


def _fixed_schedule(name: str, acquire, default: np.ndarray, matched, **declared) -> Scenario:
    """A fixed schedule: no decision (an empty one), its setting the traced param ``schedule``."""
    return Scenario(
        name=name,
        decision_space=_no_decision,
        decision_shape=lambda n: (0,),
        decision_dtype=jnp.float32,
        acquire=acquire,
        decision_family=None,
        matched_schedules=matched,
        param_defaults={"schedule": default},
        **declared,
    )


def random_skip(p_skip: float = 0.5) -> Scenario:
    """Baseline: no decision; each step the sample is skipped with probability ``p_skip`` (traced
    param ``schedule``) and taken exactly otherwise, hold-last and cost as Scenario B."""
    default = _schedule_value("p_skip", p_skip, 0.0, 1.0)

    def acquire(key, decision, obs, held, params, sensors, t):
        # U[0, 1): drawn from the key, or (u + 1) / 2 of one number drawn ahead
        unit = (drawn(key, (1,))[0] + 1.0) * 0.5 if isinstance(key, Uniforms) else jax.random.uniform(key)
        return _take_or_hold(unit >= params.schedule, obs, held, 0.0, params, sensors)

    return _fixed_schedule(
        "random-skip", acquire, default, _match_skip_probability, cost_weight="kappa_B", draws=lambda n: 1
    )


def periodic(every: float = 2) -> Scenario:
    """Baseline: no decision; an exact sample on every ``every``-th step of an episode (traced param
    ``schedule``, rounded; steps k, 2k, ... after the free first observation), hold-last between,
    cost as Scenario B. The observation fraction is 1/k."""
    default = _schedule_value("every", every, 1.0, 1e9)

    def acquire(key, decision, obs, held, params, sensors, t):
        k = jnp.maximum(jnp.round(params.schedule), 1.0).astype(jnp.int32)
        return _take_or_hold(jnp.mod(jnp.asarray(t, jnp.int32), k) == 0, obs, held, 0.0, params, sensors)

    return _fixed_schedule(
        "periodic",
        acquire,
        default,
        _match_period,
        cost_weight="kappa_B",
        uses_key=False,
        needs_step_count=True,
        schedule_label="k={:g}",  # its k = 1-4 and rounded periods lie off the learned fractions
    )


def fixed_beta(
    beta: float = 0.5, noise: str | NoiseModel = "uniform", cost: str | CostModel = "inaccuracy-bonus"
) -> Scenario:
    """Baseline: no decision; every sensor read at the same noise level ``beta`` (traced param
    ``schedule``) on every step, noise and cost as Scenario A."""
    default = _schedule_value("beta", beta, 0.0, 1.0)
    noise, cost = get_noise_model(noise), get_cost_model(cost)

    def acquire(key, decision, obs, held, params, sensors, t):
        b = jnp.full(sensors.n, params.schedule, jnp.float32)
        seen = _fresh(key, obs, b, params, sensors, noise)
        return Acquisition(seen, b, jnp.ones(sensors.n, bool), cost.cost(b, params))

    return _fixed_schedule(
        "fixed-beta", acquire, default, _match_beta, cost_weight="kappa_A", shows="beta", per_sensor=True,
        frontier_axis="mean_beta", noise=noise, draws=_one_per_sensor(noise),
    )  # fmt: skip


# send-on-delta's thresholds where a schedule must name its matches, in units of each sensor's Q
# (no learned scenario lists it among its sweep baselines, so no sweep trains them today)
DELTAS = (0.25, 0.5, 1.0, 2.0)


def _deltas(learned: list[tuple[float, float]]) -> list[float]:
    """send-on-delta's matches: ``DELTAS`` whatever the learned agents' rates (no threshold follows
    from a rate; its rate is what the states it visits make of it)."""
    return [float(d) for d in DELTAS]


def send_on_delta(delta: float = 1.0, max_gap: int | None = None) -> Scenario:
    """Baseline beyond the paper: no decision; the sensor sends an exact sample when its reading
    has moved by more than ``delta`` (traced param ``schedule``) times its Q from what the agent
    would be shown on a skip (the held reading; with the ``predict`` or ``kalman`` fill, its
    belief), in any observation component (each in units of its sensor's Q:
    ``|obs_j - held_j| > delta Q_i(j)``), and holds otherwise; cost as Scenario B. The trigger
    reads the true observation, which no agent sees: event-triggered sampling at the sensor
    (send-on-delta), the timing of an observer that knows when its reading has gone stale.

    ``max_gap`` K (a whole number >= 1; None: none) adds a clock's bound: a sample at the latest
    on the K-th step after the last one, so the rule is a clock every K-th step that also samples
    early when the reading has moved (the steps since the last sample are the wrapper state's
    ``carry``)."""
    default = _schedule_value("delta", delta, 0.0, 1e9)
    if max_gap is not None and (int(max_gap) != max_gap or max_gap < 1):
        raise ValueError(f"send-on-delta's max_gap must be a whole number >= 1 or None, got {max_gap}")

    def moved(obs, held, params, sensors):
        q = params.Q[jnp.asarray(sensors.obs_index)]
        return jnp.any(jnp.abs(obs - held) > params.schedule * q)

    def acquire(key, decision, obs, held, params, sensors, t):
        return _take_or_hold(moved(obs, held, params, sensors), obs, held, 0.0, params, sensors)

    def acquire_bounded(key, decision, obs, held, params, sensors, t, carry):
        take = moved(obs, held, params, sensors) | (carry + 1 >= max_gap)  # carry: steps since the last sample
        return _take_or_hold(take, obs, held, 0.0, params, sensors), jnp.where(take, 0, carry + 1).astype(jnp.int32)

    bounded = {} if max_gap is None else {"initial_carry": lambda: jnp.int32(0)}
    return _fixed_schedule(
        "send-on-delta", acquire if max_gap is None else acquire_bounded, default, _deltas, cost_weight="kappa_B",
        uses_key=False, schedule_label="d={:g}", **bounded,
    )  # fmt: skip


_BY_NAME: dict[str, Callable[..., Scenario]] = {
    "none": none,
    "A": continuous,
    "B": skip,
    "levels": levels,
    "component-skip": component_skip,
    "timer": timer,
    "random-skip": random_skip,
    "periodic": periodic,
    "fixed-beta": fixed_beta,
    "send-on-delta": send_on_delta,
}
# the keyword of each factory that a fixed schedule's setting (``schedule``) goes to
_SCHEDULE_ARG = {"random-skip": "p_skip", "periodic": "every", "fixed-beta": "beta", "send-on-delta": "delta"}
# the factories that take a noise model
_TAKES_NOISE = ("A", "B", "levels", "component-skip", "fixed-beta")


def check_scenario_name(name: str) -> str:
    if name not in _BY_NAME:
        raise ValueError(f"unknown scenario {name!r}; valid scenarios: {', '.join(SCENARIOS)}")
    return name


def get_scenario(
    scenario: str | Scenario,
    schedule: float | None = None,
    noise: str | None = None,
    timer_max: int | None = None,
    max_gap: int | None = None,
) -> Scenario:
    """A scenario by name (one of ``SCENARIOS``, with its defaults), or the scenario itself.

    ``schedule`` sets a fixed schedule's p_skip, period, beta or delta (only for ``SCHEDULES``); ``noise``
    names the noise model of the scenarios that read with noise (A, B, levels, component-skip,
    fixed-beta; ignored by the others, which read exactly); ``timer_max`` is the timer's longest
    delay K and ``max_gap`` send-on-delta's clock bound K (each ignored by the other scenarios)."""
    if isinstance(scenario, Scenario):
        if schedule is not None or noise is not None or timer_max is not None or max_gap is not None:
            raise ValueError(
                "schedule, noise, timer_max and max_gap apply to a scenario given by name, not to a Scenario object"
            )
        return scenario
    if not isinstance(scenario, str):
        raise ValueError(
            f"scenario must be a name or a Scenario, got {scenario!r}; valid names: {', '.join(SCENARIOS)}"
        )
    check_scenario_name(scenario)
    kwargs: dict[str, Any] = {}
    if schedule is not None:
        if scenario not in _SCHEDULE_ARG:
            raise ValueError(f"schedule applies only to the fixed schedules {', '.join(SCHEDULES)}, not {scenario!r}")
        kwargs[_SCHEDULE_ARG[scenario]] = schedule
    if noise is not None and scenario in _TAKES_NOISE:
        kwargs["noise"] = noise
    if timer_max is not None and scenario == "timer":
        kwargs["max_delay"] = timer_max
    if max_gap is not None and scenario == "send-on-delta":
        kwargs["max_gap"] = max_gap
    return _BY_NAME[scenario](**kwargs)


# scenarios whose frontier ``python -m obsjax.sweep`` draws (those that declare baselines)
SWEEPABLE = tuple(name for name in SCENARIOS if _BY_NAME[name]().baselines)
