"""Sensor models: which quantities the agent pays to observe, and how noise on them enters the observation.

An environment's observation vector need not be its list of sensors. Pendulum observes
``[cos(theta), sin(theta), theta_dot]`` but the paper gives two noise scales, for the angle and
the angular velocity: two sensors, with the angle's noise applied before cos/sin.

A ``Sensors`` object says:

- ``names``: one name per sensor; n = len(names) is the length of beta, Q and the decision;
- ``obs_index``: for each observation component, the sensor it comes from (used when sensors
  are held or skipped one by one);
- ``perturb(obs, delta)``: the observation when sensor i reads off by ``delta[i]``. It must
  return ``obs`` exactly when ``delta`` is 0;
- ``read(obs)``: the sensor readings behind an observation (n,), the variables the paper's plots
  are drawn over (Pendulum: the angle and the angular velocity).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp


class Sensors(NamedTuple):
    names: tuple[str, ...]
    obs_index: tuple[int, ...]
    perturb: Callable[[jax.Array, jax.Array], jax.Array]
    read: Callable[[jax.Array], jax.Array] = lambda obs: obs

    @property
    def n(self) -> int:
        return len(self.names)


def identity(names: Sequence[str]) -> Sensors:
    """One sensor per observation component; noise adds to the component itself."""
    names = tuple(names)
    return Sensors(names, tuple(range(len(names))), lambda obs, delta: obs + delta.astype(obs.dtype))


def pendulum_angle() -> Sensors:
    """Pendulum's two sensors: angle theta and angular velocity theta_dot.

    The observation ``[cos(theta), sin(theta), theta_dot]`` becomes
    ``[cos(theta + d0), sin(theta + d0), theta_dot + d1]``, computed as a rotation of (cos, sin) by
    d0 so that d0 = 0 gives the observation exactly.
    """

    def perturb(obs, delta):
        c, s, w = obs[0], obs[1], obs[2]
        cd, sd = jnp.cos(delta[0]), jnp.sin(delta[0])
        return jnp.stack([c * cd - s * sd, s * cd + c * sd, w + delta[1]]).astype(obs.dtype)

    def read(obs):
        return jnp.stack([jnp.arctan2(obs[..., 1], obs[..., 0]), obs[..., 2]], axis=-1)

    return Sensors(("theta", "theta_dot"), (0, 0, 1), perturb, read)


def sum_over_sensors(values: jax.Array) -> jax.Array:
    """The sum over the last axis (the sensors, a handful) as a chain of adds, first to last.

    ``jnp.sum`` would give the same number, up to the order of the adds, but XLA's CPU backend hands
    a reduction to YNNPACK, and under vmap over thousands of envs that reduction of 4 numbers an
    env cost more than the rest of Scenario A's step (profiled at 65536 envs); the adds fuse with
    the arithmetic around them."""
    if values.shape[-1] == 0:
        return jnp.zeros(values.shape[:-1], values.dtype)
    total = values[..., 0]
    for i in range(1, values.shape[-1]):
        total = total + values[..., i]
    return total


def mean_over_sensors(values: jax.Array) -> jax.Array:
    """The mean over the last axis, ``sum_over_sensors(values) / n``."""
    return sum_over_sensors(values) / values.shape[-1]
