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
