"""Probe environments with analytically known answers (in the style of rejax's probe envs).

- ``SignProbe``: each step shows o in {-1, +1} (fresh, random); action 1 pays 1 if o > 0, action
  0 pays 1 if o < 0. Ten steps an episode. The optimal policy reads the sign: return 10.
- ``HoldProbe`` (hybrid action): the same sign task with a continuous control a in [-1, 1],
  paying a * o. In Scenario B with kappa = 0.3 a fresh sample is worth 1 - 0 > 0.3, so the
  optimal policy samples every step (``StaticProbe`` is the twin whose sign never changes within
  an episode, where a sample is worth nothing and the optimal policy skips).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct
from gymnax.environments import environment, spaces


@struct.dataclass
class State(environment.EnvState):
    sign: jax.Array
    time: int


@struct.dataclass
class Params(environment.EnvParams):
    max_steps_in_episode: int = 10


class _SignBase(environment.Environment):
    obs_names = ("sign",)
    resample = True
    continuous = False

    @property
    def default_params(self):
        return Params()

    def _draw(self, key):
        return jnp.where(jax.random.bernoulli(key), 1.0, -1.0).astype(jnp.float32)

    def step_env(self, key, state, action, params):
        if self.continuous:
            reward = jnp.clip(jnp.asarray(action).reshape(()), -1, 1) * state.sign
        else:
            reward = jnp.where((action == 1) == (state.sign > 0), 1.0, 0.0)
        sign = jnp.where(self.resample, self._draw(key), state.sign)
        new = State(sign=sign, time=state.time + 1)
        return self.get_obs(new), new, reward.astype(jnp.float32), jnp.asarray(False), {}

    def reset_env(self, key, params):
        state = State(sign=self._draw(key), time=0)
        return self.get_obs(state), state

    def get_obs(self, state, params=None, key=None):
        return state.sign[None]

    def is_terminated(self, state, params):
        return jnp.asarray(False)

    def action_space(self, params=None):
        return spaces.Box(-1.0, 1.0, (1,), jnp.float32) if self.continuous else spaces.Discrete(2)

    def observation_space(self, params):
        return spaces.Box(-1.0, 1.0, (1,), jnp.float32)

    @property
    def name(self):
        return type(self).__name__


class SignProbe(_SignBase):
    pass


class HoldProbe(_SignBase):
    continuous = True


class StaticProbe(_SignBase):
    continuous = True
    resample = False


@struct.dataclass
class CueParams(environment.EnvParams):
    max_steps_in_episode: int = 3


class CueProbe(environment.Environment):
    """A task only memory solves: the first observation shows a cue in {-1, +1}, every later one 0;
    the last of the episode's 3 steps pays 1 if the action (1: +, 0: -) matches the cue. Without
    memory the last step's observation says nothing of the cue, so any memoryless policy is right
    half the time (return 0.5); with memory, 1."""

    obs_names = ("cue",)

    @property
    def default_params(self):
        return CueParams()

    def step_env(self, key, state, action, params):
        new = State(sign=state.sign, time=state.time + 1)
        last = new.time >= params.max_steps_in_episode
        reward = jnp.where(last & ((action == 1) == (state.sign > 0)), 1.0, 0.0).astype(jnp.float32)
        return jnp.zeros(1, jnp.float32), new, reward, jnp.asarray(False), {}

    def reset_env(self, key, params):
        state = State(sign=jnp.where(jax.random.bernoulli(key), 1.0, -1.0).astype(jnp.float32), time=0)
        return state.sign[None], state

    def is_terminated(self, state, params):
        return jnp.asarray(False)

    def action_space(self, params=None):
        return spaces.Discrete(2)

    def observation_space(self, params):
        return spaces.Box(-1.0, 1.0, (1,), jnp.float32)

    @property
    def name(self):
        return "CueProbe"
