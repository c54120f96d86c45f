"""MountainCarContinuous-v0 as a pure gymnax-API environment, equal to gymnasium's.

gymnax's own version does not zero the velocity at the left wall, so the car sticks there;
this one does, as gymnasium does:

    v <- clip(v + power * a - 0.0025 cos(3 x), -0.07, 0.07)
    x <- clip(x + v, -1.2, 0.6);   v <- 0 if x == -1.2 and v < 0
    terminated = x >= 0.45 and v >= 0
    r = 100 * terminated - 0.1 a^2            (a clipped to [-1, 1] for the dynamics only)

Episodes are truncated after 999 steps. ``MountainCarVertical`` (Appendix A.4 of the paper) has
the same dynamics and observes the height y = 0.45 sin(3x) + 0.55 instead of x.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from gymnax.environments import environment, spaces

from obsjax.envs.batched import Uniforms, drawn


@struct.dataclass
class EnvState(environment.EnvState):
    position: jax.Array
    velocity: jax.Array
    time: int


@struct.dataclass
class EnvParams(environment.EnvParams):
    min_action: float = -1.0
    max_action: float = 1.0
    min_position: float = -1.2
    max_position: float = 0.6
    max_speed: float = 0.07
    goal_position: float = 0.45
    goal_velocity: float = 0.0
    power: float = 0.0015
    gravity: float = 0.0025
    max_steps_in_episode: int = 999


def height(position: jax.Array) -> jax.Array:
    """The track's height at ``position``: y = 0.45 sin(3x) + 0.55."""
    return 0.45 * jnp.sin(3.0 * position) + 0.55


class MountainCarContinuous(environment.Environment[EnvState, EnvParams]):
    """MountainCarContinuous-v0. Observation ``[position, velocity]``; action a force of shape (1,)."""

    obs_names = ("position", "velocity")
    step_uses_key = False  # step_env draws nothing (envs.batched gives it no key of its own)
    reset_draws = 1  # reset_env also takes 1 U[-1, 1) number drawn ahead (envs.batched.Uniforms) for its key
    reset_pool_divisor = 1  # batched stepping: every env's reset drawn, cheaper than a pool's gathers

    @property
    def default_params(self) -> EnvParams:
        return EnvParams()

    def step_env(self, key, state: EnvState, action, params: EnvParams):
        del key
        action = jnp.asarray(action, dtype=jnp.float32)
        if action.shape not in ((), (1,)):
            raise ValueError(f"MountainCarContinuous expects a force of shape (1,), got shape {action.shape}")
        a = action.reshape(())
        force = jnp.clip(a, params.min_action, params.max_action)
        velocity = state.velocity + force * params.power - params.gravity * jnp.cos(3.0 * state.position)
        velocity = jnp.clip(velocity, -params.max_speed, params.max_speed)
        position = jnp.clip(state.position + velocity, params.min_position, params.max_position)
        at_wall = jnp.logical_and(position == params.min_position, velocity < 0)
        velocity = jnp.where(at_wall, 0.0, velocity)
        new_state = EnvState(position=position, velocity=velocity, time=state.time + 1)
        terminated = self.is_terminated(new_state, params)
        reward = 100.0 * terminated - 0.1 * a**2
        info = {"invalid_action": ~jnp.isfinite(a)}  # a non-finite force, flagged
        return self.get_obs(new_state), new_state, reward.astype(jnp.float32), terminated, info

    def reset_env(self, key, params: EnvParams):
        if isinstance(key, Uniforms):  # numbers drawn ahead by the batched stepping: the same distribution
            position = np.float32(-0.5) + np.float32(0.1) * drawn(key, (1,))[0]
        else:
            position = jax.random.uniform(key, minval=-0.6, maxval=-0.4)
        state = EnvState(position=position, velocity=jnp.zeros((), jnp.float32), time=0)
        return self.get_obs(state), state

    def get_obs(self, state: EnvState, params=None, key=None) -> jax.Array:
        return jnp.stack([state.position, state.velocity]).astype(jnp.float32)

    def state_from_obs(self, obs: jax.Array, params: EnvParams | None = None) -> EnvState:
        """The state an observation shows (the inverse of ``get_obs``; ``time`` 0): for the predict fill."""
        return EnvState(position=obs[0], velocity=obs[1], time=0)

    def is_terminated(self, state: EnvState, params: EnvParams) -> jax.Array:
        return jnp.logical_and(state.position >= params.goal_position, state.velocity >= params.goal_velocity)

    @property
    def name(self) -> str:
        return "MountainCarContinuous-v0"

    @property
    def num_actions(self) -> int:
        return 1

    def action_space(self, params: EnvParams | None = None) -> spaces.Box:
        params = self.default_params if params is None else params
        return spaces.Box(params.min_action, params.max_action, (1,), jnp.float32)

    def observation_space(self, params: EnvParams) -> spaces.Box:
        low = jnp.array([params.min_position, -params.max_speed], dtype=jnp.float32)
        high = jnp.array([params.max_position, params.max_speed], dtype=jnp.float32)
        return spaces.Box(low, high, (2,), jnp.float32)

    def state_space(self, params: EnvParams) -> spaces.Dict:
        return spaces.Dict(
            {
                "position": spaces.Box(params.min_position, params.max_position, (), jnp.float32),
                "velocity": spaces.Box(-params.max_speed, params.max_speed, (), jnp.float32),
                "time": spaces.Discrete(params.max_steps_in_episode),
            }
        )


class MountainCarVertical(MountainCarContinuous):
    """MountainCarContinuous-v0 observing ``[height, velocity]`` (the paper's Appendix A.4).

    The height y = 0.45 sin(3x) + 0.55 lies in [0.1, 1]; most heights have two positions, so the
    task is partially observed even without noise.
    """

    obs_names = ("height", "velocity")

    def get_obs(self, state: EnvState, params=None, key=None) -> jax.Array:
        return jnp.stack([height(state.position), state.velocity]).astype(jnp.float32)

    # a height has two positions on the hill, so no observation shows the state: no predict fill
    state_from_obs = None  # type: ignore[assignment]

    @property
    def name(self) -> str:
        return "MountainCarContinuousVertical-v0"

    def observation_space(self, params: EnvParams) -> spaces.Box:
        low = jnp.array([0.1, -params.max_speed], dtype=jnp.float32)
        high = jnp.array([1.0, params.max_speed], dtype=jnp.float32)
        return spaces.Box(low, high, (2,), jnp.float32)
