"""CartPole-v1 as a pure gymnax-API environment, equal to gymnasium's.

Dynamics (Euler integration, tau = 0.02), reward (1 on every step, the terminating step
included), termination (|x| > 2.4 or |theta| > 12 degrees) and truncation (500 steps) follow
``gymnasium.envs.classic_control.cartpole.CartPoleEnv`` behind ``TimeLimit(500)``.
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
    x: jax.Array
    x_dot: jax.Array
    theta: jax.Array
    theta_dot: jax.Array
    time: int


@struct.dataclass
class EnvParams(environment.EnvParams):
    gravity: float = 9.8
    masscart: float = 1.0
    masspole: float = 0.1
    length: float = 0.5  # half the pole's length
    force_mag: float = 10.0
    tau: float = 0.02
    theta_threshold_radians: float = 12 * 2 * 3.141592653589793 / 360
    x_threshold: float = 2.4
    max_steps_in_episode: int = 500


class CartPole(environment.Environment[EnvState, EnvParams]):
    """CartPole-v1. Observation ``[x, x_dot, theta, theta_dot]``; action 0 (push left) or 1 (right)."""

    obs_names = ("x", "x_dot", "theta", "theta_dot")
    step_uses_key = False  # step_env draws nothing (envs.batched gives it no key of its own)
    reset_draws = 4  # reset_env also takes 4 U[-1, 1) numbers drawn ahead (envs.batched.Uniforms) for its key
    reset_pool_divisor = 1  # batched stepping: every env's reset drawn, cheaper than a pool's gathers

    @property
    def default_params(self) -> EnvParams:
        return EnvParams()

    def step_env(self, key, state: EnvState, action, params: EnvParams):
        del key
        action = jnp.asarray(action)
        if action.shape != ():
            raise ValueError(f"CartPole expects a scalar action in {{0, 1}}, got shape {action.shape}")
        total_mass = params.masspole + params.masscart
        polemass_length = params.masspole * params.length
        force = jnp.where(action == 1, params.force_mag, -params.force_mag)
        costheta = jnp.cos(state.theta)
        sintheta = jnp.sin(state.theta)
        temp = (force + polemass_length * state.theta_dot**2 * sintheta) / total_mass
        thetaacc = (params.gravity * sintheta - costheta * temp) / (
            params.length * (4.0 / 3.0 - params.masspole * costheta**2 / total_mass)
        )
        xacc = temp - polemass_length * thetaacc * costheta / total_mass
        new_state = EnvState(
            x=state.x + params.tau * state.x_dot,
            x_dot=state.x_dot + params.tau * xacc,
            theta=state.theta + params.tau * state.theta_dot,
            theta_dot=state.theta_dot + params.tau * thetaacc,
            time=state.time + 1,
        )
        terminated = self.is_terminated(new_state, params)
        # gymnasium pays 1 on every step up to and including the one that terminates.
        reward = jnp.asarray(1.0, dtype=jnp.float32)
        # any action but 0 and 1 pushes left, as in gymnax; it is flagged, never silently taken
        return self.get_obs(new_state), new_state, reward, terminated, {"invalid_action": (action != 0) & (action != 1)}

    def reset_env(self, key, params: EnvParams):
        if isinstance(key, Uniforms):  # numbers drawn ahead by the batched stepping: the same distribution
            init = np.float32(0.05) * drawn(key, (4,))
        else:
            init = jax.random.uniform(key, minval=-0.05, maxval=0.05, shape=(4,))
        state = EnvState(x=init[0], x_dot=init[1], theta=init[2], theta_dot=init[3], time=0)
        return self.get_obs(state), state

    def get_obs(self, state: EnvState, params=None, key=None) -> jax.Array:
        return jnp.stack([state.x, state.x_dot, state.theta, state.theta_dot]).astype(jnp.float32)

    def state_from_obs(self, obs: jax.Array, params: EnvParams | None = None) -> EnvState:
        """The state an observation shows (the inverse of ``get_obs``; ``time`` 0): for the predict fill."""
        return EnvState(x=obs[0], x_dot=obs[1], theta=obs[2], theta_dot=obs[3], time=0)

    def is_terminated(self, state: EnvState, params: EnvParams) -> jax.Array:
        out_x = jnp.abs(state.x) > params.x_threshold
        out_theta = jnp.abs(state.theta) > params.theta_threshold_radians
        return jnp.logical_or(out_x, out_theta)

    @property
    def name(self) -> str:
        return "CartPole-v1"

    @property
    def num_actions(self) -> int:
        return 2

    def action_space(self, params: EnvParams | None = None) -> spaces.Discrete:
        return spaces.Discrete(2)

    def observation_space(self, params: EnvParams) -> spaces.Box:
        big = jnp.finfo(jnp.float32).max
        high = jnp.array([params.x_threshold * 2, big, params.theta_threshold_radians * 2, big])
        return spaces.Box(-high, high, (4,), dtype=jnp.float32)

    def state_space(self, params: EnvParams) -> spaces.Dict:
        obs = self.observation_space(params)
        return spaces.Dict(
            {
                **{n: spaces.Box(obs.low[i], obs.high[i], (), jnp.float32) for i, n in enumerate(self.obs_names)},
                "time": spaces.Discrete(params.max_steps_in_episode),
            }
        )
