"""Pendulum-v1 and Pendulum-v0 as pure gymnax-API environments.

Both follow gymnasium's ``PendulumEnv`` (g = 10, m = l = 1, dt = 0.05, max speed 8, max torque 2,
200 steps) and give the same reward

    r_t = -(angle_normalize(theta)^2 + 0.1 theta_dot^2 + 0.001 u^2).

They differ in one line (openai/gym issue #2156):

- v1 (gymnasium) clips the new angular velocity, then integrates theta with the clipped value;
- v0 (gym <= 0.21, the paper's version) integrates theta with the *unclipped* angular velocity
  and clips it afterwards.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct
from gymnax.environments import environment, spaces

from obsjax.envs.batched import Uniforms, drawn


@struct.dataclass
class EnvState(environment.EnvState):
    theta: jax.Array
    theta_dot: jax.Array
    last_u: jax.Array
    time: int


@struct.dataclass
class EnvParams(environment.EnvParams):
    max_speed: float = 8.0
    max_torque: float = 2.0
    dt: float = 0.05
    g: float = 10.0
    m: float = 1.0
    l: float = 1.0  # noqa: E741 (gymnasium's name)
    max_steps_in_episode: int = 200


def angle_normalize(x: jax.Array) -> jax.Array:
    """Wrap an angle to [-pi, pi), as gymnasium does."""
    return ((x + jnp.pi) % (2 * jnp.pi)) - jnp.pi


class Pendulum(environment.Environment[EnvState, EnvParams]):
    """Pendulum. Observation ``[cos(theta), sin(theta), theta_dot]``; action a torque of shape (1,)."""

    obs_names = ("cos_theta", "sin_theta", "theta_dot")
    step_uses_key = False  # step_env draws nothing (envs.batched gives it no key of its own)
    reset_draws = 2  # reset_env also takes 2 U[-1, 1) numbers drawn ahead (envs.batched.Uniforms) for its key

    def __init__(self, version: str = "v1"):
        super().__init__()
        if version not in ("v0", "v1"):
            raise ValueError(f"Pendulum version must be one of ['v0', 'v1'], got {version!r}")
        self.version = version

    @property
    def default_params(self) -> EnvParams:
        return EnvParams()

    def step_env(self, key, state: EnvState, action, params: EnvParams):
        del key
        action = jnp.asarray(action, dtype=jnp.float32)
        if action.shape not in ((), (1,)):
            raise ValueError(f"Pendulum expects a torque of shape (1,), got shape {action.shape}")
        u = jnp.clip(action.reshape(()), -params.max_torque, params.max_torque)
        th, thdot = state.theta, state.theta_dot
        reward = -(angle_normalize(th) ** 2 + 0.1 * thdot**2 + 0.001 * u**2)
        newthdot = (
            thdot + (3 * params.g / (2 * params.l) * jnp.sin(th) + 3.0 / (params.m * params.l**2) * u) * params.dt
        )
        if self.version == "v1":
            newthdot = jnp.clip(newthdot, -params.max_speed, params.max_speed)
            newth = th + newthdot * params.dt
        else:
            newth = th + newthdot * params.dt
            newthdot = jnp.clip(newthdot, -params.max_speed, params.max_speed)
        new_state = EnvState(theta=newth, theta_dot=newthdot, last_u=u, time=state.time + 1)
        terminated = jnp.asarray(False)
        info = {"invalid_action": ~jnp.isfinite(action.reshape(()))}  # a non-finite torque, flagged
        return self.get_obs(new_state), new_state, reward.astype(jnp.float32), terminated, info

    def reset_env(self, key, params: EnvParams):
        high = jnp.array([jnp.pi, 1.0])
        if isinstance(key, Uniforms):  # numbers drawn ahead by the batched stepping: the same distribution
            init = high * drawn(key, (2,))
        else:
            init = jax.random.uniform(key, shape=(2,), minval=-high, maxval=high)
        state = EnvState(theta=init[0], theta_dot=init[1], last_u=jnp.zeros((), jnp.float32), time=0)
        return self.get_obs(state), state

    def get_obs(self, state: EnvState, params=None, key=None) -> jax.Array:
        return jnp.stack([jnp.cos(state.theta), jnp.sin(state.theta), state.theta_dot]).astype(jnp.float32)

    def state_from_obs(self, obs: jax.Array, params: EnvParams | None = None) -> EnvState:
        """The state an observation shows (theta = atan2(sin, cos); ``last_u`` and ``time`` 0): for the predict fill."""
        return EnvState(theta=jnp.arctan2(obs[1], obs[0]), theta_dot=obs[2], last_u=jnp.zeros(()), time=0)

    def is_terminated(self, state: EnvState, params: EnvParams) -> jax.Array:
        return jnp.asarray(False)

    @property
    def name(self) -> str:
        return f"Pendulum-{self.version}"

    @property
    def num_actions(self) -> int:
        return 1

    def action_space(self, params: EnvParams | None = None) -> spaces.Box:
        params = self.default_params if params is None else params
        return spaces.Box(-params.max_torque, params.max_torque, (1,), jnp.float32)

    def observation_space(self, params: EnvParams) -> spaces.Box:
        high = jnp.array([1.0, 1.0, params.max_speed], dtype=jnp.float32)
        return spaces.Box(-high, high, (3,), jnp.float32)

    def state_space(self, params: EnvParams) -> spaces.Dict:
        return spaces.Dict(
            {
                "theta": spaces.Box(-jnp.finfo(jnp.float32).max, jnp.finfo(jnp.float32).max, (), jnp.float32),
                "theta_dot": spaces.Box(-params.max_speed, params.max_speed, (), jnp.float32),
                "last_u": spaces.Box(-params.max_torque, params.max_torque, (), jnp.float32),
                "time": spaces.Discrete(params.max_steps_in_episode),
            }
        )
