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
``periodic``       none: samples every k-th step    kappa if a sample is taken
``fixed-beta``     none: beta fixed for all sensors as A
=================  ==============================  =============================================

The last three are fixed schedules, not decisions: the baselines that show what learning to
observe buys. Their setting (p, k or beta) is the traced param ``schedule``, so a grid of them
vmaps like kappa does.

The skip convention follows the paper's decision variable beta in {0, 1}, where 1 means no
sample. Scenario B is the two-level case ``levels(betas=(beta_F, inf), weights=(1, 0))``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from gymnax.environments import spaces as gspaces

from obsjax.observation.costs import CostModel, get_cost_model
from obsjax.observation.noise import NoiseModel, get_noise_model
from obsjax.observation.sensors import Sensors
from obsjax.observation.spaces import MultiBinary


class Acquisition(NamedTuple):
    seen: jax.Array
    beta: jax.Array
    sampled: jax.Array
    cost: jax.Array


class Scenario(NamedTuple):
    name: str
    decision_space: Callable[[int], gspaces.Space]
    decision_shape: Callable[[int], tuple[int, ...]]
    decision_dtype: Any
    # (key, decision, obs, held_obs, params, sensors, t) -> Acquisition; t: the env's step count
    # in the episode after this step (1 on the first step), for schedules that depend on it
    acquire: Callable[..., Acquisition]
    # extra params this scenario reads, as NumPy arrays: {"level_beta": ..., "level_weight": ...,
    # "schedule": ...}
    param_defaults: dict[str, np.ndarray]
    # whether ``acquire`` draws random numbers; if not, the wrapper spends no key split on it
    uses_key: bool = True
    # whether ``acquire`` reads ``t``: the wrapped env's state must then count steps (``time``)
    needs_step_count: bool = False


LEARNED = ("none", "A", "B", "levels", "component-skip")
# Fixed observation schedules: the agent makes no decision; the baselines of ``python -m obsjax.sweep``
SCHEDULES = ("random-skip", "periodic", "fixed-beta")
SCENARIOS = LEARNED + SCHEDULES


def _check_beta(name: str, value: float) -> float:
    value = float(value)
    if not 0.0 <= value <= 1.0:
        raise ValueError(f"{name} must lie in [0, 1], got {value}")
    return value


def _fresh(key, obs, beta, params, sensors: Sensors, noise: NoiseModel) -> jax.Array:
    return sensors.perturb(obs, noise.sample(key, beta, params.Q))


def _no_decision(n: int) -> gspaces.Space:
    return gspaces.Box(0.0, 1.0, (0,), jnp.float32)


def _take_or_hold(take, reading, held, beta_f, params, sensors: Sensors) -> Acquisition:
    """The whole observation: ``reading`` (at accuracy ``beta_f``) if ``take``, else the held one; cost kappa per sample."""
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

    return Scenario("none", _no_decision, lambda n: (0,), jnp.float32, acquire, {}, False)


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
        "A",
        lambda n: gspaces.Box(lo, hi, (n,), jnp.float32),
        lambda n: (n,),
        jnp.float32,
        acquire,
        {},
    )


def skip(beta_f: float = 0.0, noise: str | NoiseModel = "uniform") -> Scenario:
    """Scenario B: take the whole observation (at accuracy ``beta_f``, default exact) or skip it.

    On a skip the agent sees the last acquired observation (hold-last, Section 4.1). Cost:
    kappa when a sample is taken, 0 otherwise (r~ = r + kappa_B g, g = -1 for a sample, A.2).
    """
    beta_f = _check_beta("beta_f", beta_f)
    reading = _fixed_accuracy(beta_f, get_noise_model(noise))

    def acquire(key, decision, obs, held, params, sensors, t):
        return _take_or_hold(decision == 0, reading(key, obs, params, sensors), held, beta_f, params, sensors)

    return Scenario("B", lambda n: gspaces.Discrete(2), lambda n: (), jnp.int32, acquire, {}, beta_f > 0)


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
        "levels",
        lambda n: gspaces.Discrete(num_levels),
        lambda n: (),
        jnp.int32,
        acquire,
        {"level_beta": betas_np, "level_weight": weights_np},
    )


def component_skip(beta_f: float = 0.0, noise: str | NoiseModel = "uniform") -> Scenario:
    """Beyond the paper: a take/skip bit per sensor, each sensor held on its own.

    Cost: kappa * mean_i(taken_i), so taking every sensor costs what one Scenario B sample does
    and the paper's kappa_B carries over.
    """
    beta_f = _check_beta("beta_f", beta_f)
    reading = _fixed_accuracy(beta_f, get_noise_model(noise))

    def acquire(key, decision, obs, held, params, sensors, t):
        take = decision == 0
        take_obs = take[jnp.asarray(sensors.obs_index)]
        seen = jnp.where(take_obs, reading(key, obs, params, sensors), held)
        beta = jnp.where(take, beta_f, 1.0)
        cost = params.kappa * jnp.mean(take.astype(jnp.float32))
        return Acquisition(seen, beta, take, cost)

    return Scenario("component-skip", MultiBinary, lambda n: (n,), jnp.int32, acquire, {}, beta_f > 0)


def _schedule_value(name: str, value: float, low: float, high: float) -> np.ndarray:
    value = float(value)
    if not low <= value <= high:
        raise ValueError(f"{name} must lie in [{low}, {high}], got {value}")
    return np.asarray(value, np.float32)


def random_skip(p_skip: float = 0.5) -> Scenario:
    """Baseline: no decision; each step the sample is skipped with probability ``p_skip`` (traced
    param ``schedule``) and taken exactly otherwise, hold-last and cost as Scenario B."""
    default = _schedule_value("p_skip", p_skip, 0.0, 1.0)

    def acquire(key, decision, obs, held, params, sensors, t):
        return _take_or_hold(jax.random.uniform(key) >= params.schedule, obs, held, 0.0, params, sensors)

    return Scenario("random-skip", _no_decision, lambda n: (0,), jnp.float32, acquire, {"schedule": default})


def periodic(every: float = 2) -> Scenario:
    """Baseline: no decision; an exact sample on every ``every``-th step of an episode (traced param
    ``schedule``, rounded; steps k, 2k, ... after the free first observation), hold-last between,
    cost as Scenario B. The observation fraction is 1/k."""
    default = _schedule_value("every", every, 1.0, 1e9)

    def acquire(key, decision, obs, held, params, sensors, t):
        k = jnp.maximum(jnp.round(params.schedule), 1.0).astype(jnp.int32)
        return _take_or_hold(jnp.mod(jnp.asarray(t, jnp.int32), k) == 0, obs, held, 0.0, params, sensors)

    return Scenario("periodic", _no_decision, lambda n: (0,), jnp.float32, acquire, {"schedule": default},
                    uses_key=False, needs_step_count=True)


def fixed_beta(beta: float = 0.5, noise: str | NoiseModel = "uniform", cost: str | CostModel = "inaccuracy-bonus") -> Scenario:
    """Baseline: no decision; every sensor read at the same noise level ``beta`` (traced param
    ``schedule``) on every step, noise and cost as Scenario A."""
    default = _schedule_value("beta", beta, 0.0, 1.0)
    noise, cost = get_noise_model(noise), get_cost_model(cost)

    def acquire(key, decision, obs, held, params, sensors, t):
        b = jnp.full(sensors.n, params.schedule, jnp.float32)
        seen = _fresh(key, obs, b, params, sensors, noise)
        return Acquisition(seen, b, jnp.ones(sensors.n, bool), cost.cost(b, params))

    return Scenario("fixed-beta", _no_decision, lambda n: (0,), jnp.float32, acquire, {"schedule": default})


_BY_NAME: dict[str, Callable[[], Scenario]] = {
    "none": none,
    "A": continuous,
    "B": skip,
    "levels": levels,
    "component-skip": component_skip,
    "random-skip": random_skip,
    "periodic": periodic,
    "fixed-beta": fixed_beta,
}


def check_scenario_name(name: str) -> str:
    if name not in _BY_NAME:
        raise ValueError(f"unknown scenario {name!r}; valid scenarios: {', '.join(SCENARIOS)}")
    return name


def get_scenario(scenario: str | Scenario, schedule: float | None = None) -> Scenario:
    """A scenario by name (one of ``SCENARIOS``, with its defaults), or the scenario itself.

    ``schedule`` sets a fixed schedule's p_skip, period or beta (only for ``SCHEDULES``)."""
    if schedule is not None:
        if scenario not in SCHEDULES:
            raise ValueError(f"schedule applies only to the fixed schedules {', '.join(SCHEDULES)}, not {scenario!r}")
        return _BY_NAME[scenario](schedule)
    if isinstance(scenario, Scenario):
        return scenario
    if not isinstance(scenario, str):
        raise ValueError(f"scenario must be a name or a Scenario, got {scenario!r}; valid names: {', '.join(SCENARIOS)}")
    return _BY_NAME[check_scenario_name(scenario)]()
