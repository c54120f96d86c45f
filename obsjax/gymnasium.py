"""obsjax environments for gymnasium and stable-baselines users: ``make`` and ``make_vec``.

``make(env_id, scenario=None, flatten=False, **overrides)`` is any obsjax env (``obsjax.make``'s
arguments), wrapped or not, as a ``gymnasium.Env``; ``make_vec(..., num_envs=N)`` is N of them as
a ``gymnasium.vector.VectorEnv`` whose batch steps in one jitted, vmapped call (NumPy in and out).

- The action is gymnasium's ``Tuple((control, decision))``. With ``flatten=True`` it is one space,
  as stable-baselines takes it and as the paper's agent had it (hill-a stable-baselines 2):
  ``MultiDiscrete`` when every part is discrete (CartPole in B: ``[2, 2]``), else one ``Box``: a
  Box part keeps its bounds; a discrete decision with k choices is a dimension in [0, k - 1]
  rounded to the nearest (B's bit: skip when >= 0.5); a two-way discrete control (CartPole's
  push) a dimension in [-1, 1] whose sign picks it (>= 0: action 1). An action outside the space
  is an error naming the space, never clipped.
- ``info`` carries, for a wrapped env, ``task_reward``, ``obs_cost``, ``true_obs``, ``beta`` and
  ``sampled`` as the JAX env gives them (NumPy arrays).
- Seeding: ``reset(seed=s)`` starts the env's key at ``jax.random.PRNGKey(s)``; each step splits
  it. Without a seed the key comes from ``np_random``.
- The single env does not reset by itself: an episode's end is ``terminated`` or ``truncated`` (a
  time limit), and the next ``reset()`` starts another. The vector env resets a finished env in
  the same step (gymnasium's ``AutoresetMode.SAME_STEP``): the returned observation is the new
  episode's, and ``info["final_obs"]`` (with its mask ``info["_final_obs"]``) holds the last one.

gymnasium comes with gymnax; stable-baselines is not a dependency.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import jax
import numpy as np
from gymnasium import spaces as gspaces
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space
from gymnax.environments import spaces

from obsjax import envs
from obsjax.observation.presets import wrap
from obsjax.observation.scenarios import SCENARIOS
from obsjax.observation.spaces import MultiBinary

INFO_KEYS = ("task_reward", "obs_cost", "true_obs", "beta", "sampled")


def to_gymnasium_space(space) -> gspaces.Space:
    """A gymnax (or obsjax) space as gymnasium's."""
    if isinstance(space, spaces.Tuple):
        return gspaces.Tuple([to_gymnasium_space(s) for s in space.spaces])
    if isinstance(space, MultiBinary):
        return gspaces.MultiBinary(space.n)
    if isinstance(space, spaces.Discrete):
        return gspaces.Discrete(int(space.n))
    if isinstance(space, spaces.Box):
        shape = tuple(space.shape)
        low = np.broadcast_to(np.asarray(space.low, np.float32), shape)
        high = np.broadcast_to(np.asarray(space.high, np.float32), shape)
        return gspaces.Box(low, high, shape, np.float32)
    raise ValueError(f"no gymnasium space for {space!r}")


class _Flat:
    """The paper agent's single action space for a (control, decision) pair, and its mapping back."""

    def __init__(self, control: gspaces.Space, decision: gspaces.Space):
        self.parts = (control, decision)
        discrete = all(isinstance(p, (gspaces.Discrete, gspaces.MultiBinary)) or _empty(p) for p in self.parts)
        self.kind = "multidiscrete" if discrete else "box"
        if self.kind == "multidiscrete":
            self.space: gspaces.Space = gspaces.MultiDiscrete(np.concatenate([_choices(p) for p in self.parts]))
        else:
            lows, highs = zip(*(_box_range(p, role) for p, role in zip(self.parts, ("control", "decision"))))
            low, high = np.concatenate(lows).astype(np.float32), np.concatenate(highs).astype(np.float32)
            self.space = gspaces.Box(low, high, low.shape, np.float32)
        self.sizes = [
            len(_choices(p)) if self.kind == "multidiscrete" else _box_range(p, "")[0].size for p in self.parts
        ]

    def unflatten(self, action) -> tuple:
        """The (control, decision) pair of a flattened action (or of a batch of them, on the last axis)."""
        a = np.asarray(action)
        out, start = [], 0
        for part, size, role in zip(self.parts, self.sizes, ("control", "decision")):
            piece = a[..., start : start + size]
            start += size
            out.append(
                _from_multidiscrete(part, piece) if self.kind == "multidiscrete" else _from_box(part, piece, role)
            )
        return tuple(out)


def _empty(space) -> bool:
    return isinstance(space, gspaces.Box) and space.shape == (0,)


def _choices(space) -> np.ndarray:
    if isinstance(space, gspaces.Discrete):
        return np.array([space.n])
    if isinstance(space, gspaces.MultiBinary):
        return np.full(int(np.prod(space.shape)), 2)
    return np.zeros(0, int)  # no decision


def _box_range(space, role: str) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(space, gspaces.Box):
        return space.low.reshape(-1), space.high.reshape(-1)
    if isinstance(space, gspaces.Discrete):
        if role == "control" and space.n == 2:
            return np.array([-1.0]), np.array([1.0])  # the sign picks the action
        return np.array([0.0]), np.array([int(space.n) - 1.0])
    n = int(np.prod(space.shape))  # MultiBinary: a dimension in [0, 1] per bit
    return np.zeros(n), np.ones(n)


def _from_multidiscrete(space, piece: np.ndarray):
    if isinstance(space, gspaces.Discrete):
        return piece[..., 0].astype(np.int64)
    if isinstance(space, gspaces.MultiBinary):
        return piece.astype(np.int8)
    return np.zeros(piece.shape[:-1] + (0,), np.float32)


def _from_box(space, piece: np.ndarray, role: str):
    if isinstance(space, gspaces.Box):
        return piece.astype(np.float32)
    if isinstance(space, gspaces.Discrete):
        if role == "control" and space.n == 2:
            return (piece[..., 0] >= 0.0).astype(np.int64)
        return np.floor(piece[..., 0] + 0.5).astype(np.int64)  # the nearest choice, halves up (B: skip if >= 0.5)
    return np.floor(piece + 0.5).astype(np.int8)


def _to_jax(space, action):
    """A gymnasium action (or a batch of them; checked against ``space`` already) as the JAX env takes it."""
    if isinstance(space, gspaces.Tuple):
        return tuple(_to_jax(s, a) for s, a in zip(space.spaces, action))
    if isinstance(space, (gspaces.Discrete, gspaces.MultiBinary)):
        return np.asarray(action, np.int32)  # (NumPy: the jitted step takes it without a dispatch of its own)
    return np.asarray(action, np.float32)


def _check(space: gspaces.Space, action, what: str) -> None:
    try:
        ok = space.contains(action if not isinstance(space, gspaces.Tuple) else tuple(action))
    except (TypeError, ValueError, IndexError):
        ok = False
    if not ok:
        raise ValueError(f"{what} {action!r} is outside the action space {space}")


def _reset_key(key, seed: int | None, np_random):
    """The env's key at a reset: ``PRNGKey(seed)`` when seeded, else the key it has, else one from ``np_random``."""
    if seed is not None:
        return jax.random.PRNGKey(seed)
    if key is None:
        return jax.random.PRNGKey(int(np_random.integers(2**31)))
    return key


def _numpy_info(info: dict) -> dict:
    return {key: np.asarray(info[key]) for key in INFO_KEYS if key in info}


_JITTED: dict = {}  # (env_id, scenario, overrides) -> the env and its jitted step and reset, shared by instances


def _build(env_id: str, scenario, overrides: dict):
    if scenario is None:
        if overrides:
            valid = ", ".join(SCENARIOS)
            raise ValueError(f"overrides {sorted(overrides)} need a scenario; valid scenarios: {valid}")
        env, params = envs.create(env_id)
    else:
        env, params = wrap(env_id, scenario, **overrides)  # what obsjax.make does

    def step(key, state, action, params):
        key, k = jax.random.split(key)
        obs, state, reward, terminated, info = env.step_env(k, state, action, params)
        return key, (obs, state, reward, terminated, env.is_truncated(state, params), info)

    return env, params, jax.jit(step), jax.jit(env.reset_env)


def _jitted(env_id: str, scenario, overrides: dict):
    """One env and one compiled step per setting: a SyncVectorEnv of 1024 copies compiles once."""
    try:
        key = (env_id, scenario, tuple(sorted(overrides.items())))
        hash(key)
    except TypeError:  # an unhashable override (an array of Q): no sharing
        return _build(env_id, scenario, overrides)
    if key not in _JITTED:
        _JITTED[key] = _build(env_id, scenario, overrides)
    return _JITTED[key]


class GymnasiumEnv(gymnasium.Env):
    """One obsjax env as a ``gymnasium.Env`` (see the module docs)."""

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, env_id: str, scenario=None, flatten: bool = False, **overrides: Any):
        self.jax_env, self.params, self._step, self._reset = _jitted(env_id, scenario, overrides)
        self.spec_id, self.scenario = env_id, scenario
        self.observation_space = to_gymnasium_space(self.jax_env.observation_space(self.params))
        native = to_gymnasium_space(self.jax_env.action_space(self.params))
        self.native_action_space = native
        self._flat = _Flat(*native.spaces) if flatten and isinstance(native, gspaces.Tuple) else None
        self.action_space = self._flat.space if self._flat is not None else native
        self._key: Any = None
        self._state: Any = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._key, k = jax.random.split(_reset_key(self._key, seed, self.np_random))
        obs, self._state = self._reset(k, self.params)
        return np.asarray(obs, np.float32), {}

    def jax_action(self, action):
        """``action`` (in ``action_space``) as the JAX env takes it; a clear error outside the space."""
        _check(self.action_space, action, "action")
        if self._flat is not None:
            action = self._flat.unflatten(action)
            _check(self.native_action_space, action, "action (mapped from the flattened form)")
        return _to_jax(self.native_action_space, action)

    def step(self, action):
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        jax_action = self.jax_action(action)
        self._key, out = self._step(self._key, self._state, jax_action, self.params)
        obs, self._state, reward, terminated, truncated, info = out
        return np.asarray(obs, np.float32), float(reward), bool(terminated), bool(truncated), _numpy_info(info)


class GymnasiumVectorEnv(gymnasium.vector.VectorEnv):
    """``num_envs`` obsjax envs as a ``gymnasium.vector.VectorEnv``, stepped by one jitted call."""

    metadata: dict[str, Any] = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(self, env_id: str, scenario=None, num_envs: int = 1, flatten: bool = False, **overrides: Any):
        if int(num_envs) != num_envs or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs}")
        self.single = GymnasiumEnv(env_id, scenario, flatten, **overrides)
        self.num_envs = int(num_envs)
        self.single_observation_space = self.single.observation_space
        self.single_action_space = self.single.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        env = self.single.jax_env
        self._step = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))  # gymnax's step: same-step auto-reset
        self._reset = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))
        self._key: Any = None
        self._state: Any = None

    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None):
        if isinstance(seed, (list, tuple)):
            seed = seed[0]
        super().reset(seed=seed)
        self._key, k = jax.random.split(_reset_key(self._key, seed, self.np_random))
        obs, self._state = self._reset(jax.random.split(k, self.num_envs), self.single.params)
        return np.asarray(obs, np.float32), {}

    def step(self, actions):
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        actions = self._batch_actions(actions)
        self._key, k = jax.random.split(self._key)
        out = self._step(jax.random.split(k, self.num_envs), self._state, actions, self.single.params)
        obs, self._state, reward, terminated, truncated, info = out
        done = np.asarray(terminated | truncated)
        infos = _numpy_info(info)
        infos["final_obs"] = np.asarray(info["final_observation"], np.float32)
        infos["_final_obs"] = done
        return np.asarray(obs, np.float32), np.asarray(reward), np.asarray(terminated), np.asarray(truncated), infos

    def _batch_actions(self, actions):
        """The batch of actions checked against the batched space, then mapped as arrays (no Python loop)."""
        _check(self.action_space, actions, "actions")
        flat = self.single._flat
        if flat is not None:
            actions = flat.unflatten(actions)
        return _to_jax(self.single.native_action_space, actions)


def make(env_id: str, scenario=None, flatten: bool = False, **overrides: Any) -> GymnasiumEnv:
    """``env_id`` (in ``scenario``, with ``obsjax.make``'s overrides) as a ``gymnasium.Env``."""
    return GymnasiumEnv(env_id, scenario, flatten, **overrides)


def make_vec(env_id: str, scenario=None, num_envs: int = 1, flatten: bool = False, **overrides: Any):
    """``num_envs`` of them as a ``gymnasium.vector.VectorEnv``, the batch stepped in one jitted call."""
    return GymnasiumVectorEnv(env_id, scenario, num_envs, flatten, **overrides)
