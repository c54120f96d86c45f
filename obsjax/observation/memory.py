"""Memory features: what the agent is told about the age of what it sees (beyond the paper).

The paper's agent sees only the held observation. It cannot tell a fresh reading from a stale
one, so its skip probability is constant while a reading is held and its gaps are geometric.
``MemoryFeatures`` wraps a ``CostlyObservation`` and appends to every observation what related
work feeds its agents (ACNO-MDP's time-since-observed counter and previous action, Bellinger et
al.'s observed flag):

- ``age``: per sensor, the steps since its last fresh reading, scaled to [0, 1] as
  ``min(age, age_max) / age_max`` (0 on a fresh reading; ``age_max`` steps or more read 1);
- ``flag``: per sensor, 1 if this step's reading is fresh, 0 if it is held;
- ``last-action``: the previous step's action, control then decision: a ``Discrete(k)`` part
  one-hot (k = 2: the value itself, one number), a ``Box`` part clipped to its bounds and scaled
  to [-1, 1], a ``MultiBinary`` part as its bits.
- ``control-sum``: per sensor, the controls taken since its last fresh reading, summed: what moved
  the state away from the held reading (dead reckoning without a model). Each control is encoded
  centred, a ``Discrete(2)`` push as -1 or +1 (``2a - 1``), a ``Discrete(k)`` as one-hot, a ``Box``
  scaled to [-1, 1]; the sum is divided by ``age_max`` and clipped to [-1, 1]. 0 on a fresh
  reading (the reading already shows the control that led to it).

At an episode's start the observation is exact and free (see ``wrapper``): age 0, flag 1, and
the previous action and the control sums all zeros. The features come after the observation, in
the order of ``FEATURES``, and are declared in ``observation_space`` (a Box with bounds) and named in
``obs_names``; ``info["memory"]`` holds them too, while ``info["true_obs"]``, the sensors and
everything evaluation and the figures read stay the wrapped env's own (``sensors.read`` reads
the observation part; ``obs_dim`` is the wrapped env's observation size).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from gymnax.environments import environment, spaces

from obsjax.observation.sensors import Sensors
from obsjax.observation.spaces import MultiBinary
from obsjax.observation.wrapper import CostlyObservation

FEATURES = ("age", "flag", "last-action", "control-sum")
AGE_MAX = 10  # steps: the scaled age reads 1 from here on
_AGE_CAP = 2**30  # the stored count saturates here rather than overflow int32


@struct.dataclass
class MemoryState:
    inner: Any  # the wrapped CostlyObservation's state
    age: jax.Array  # (n,) int32: steps since each sensor's last fresh reading
    last_action: jax.Array  # (m,) float32: the previous action, encoded (zeros at an episode's start)


@struct.dataclass
class ControlSumState(MemoryState):
    """``MemoryState`` with the ``control-sum`` feature's running sums (its own class, so that the
    state, and so every checkpoint, of a run without that feature is what it always was)."""

    control_sum: jax.Array  # (n, c) float32: each sensor's centred controls summed since its last fresh reading


def check_features(features: Sequence[str], age_max: int = AGE_MAX) -> tuple[str, ...]:
    """``features`` as a tuple in ``FEATURES`` order, or ``ValueError`` naming the valid choices."""
    if isinstance(features, str):
        features = (features,)
    features = tuple(features)
    unknown = [f for f in features if f not in FEATURES]
    if unknown:
        raise ValueError(f"unknown memory features {unknown}; valid: {', '.join(FEATURES)}")
    if len(set(features)) != len(features):
        raise ValueError(f"memory features repeated: {list(features)}")
    if int(age_max) != age_max or age_max < 1:
        raise ValueError(f"age_max must be an integer >= 1, got {age_max}")
    return tuple(f for f in FEATURES if f in features)


def _encoder(space: spaces.Space, name: str):
    """``(size, encode, names)`` for one action part: encode(a) -> (size,) float32 in [-1, 1]."""
    if isinstance(space, spaces.Discrete):
        k = int(space.n)
        if k == 2:
            return 1, lambda a: jnp.clip(jnp.asarray(a, jnp.float32), 0, 1).reshape(1), (name,)
        return k, lambda a: jax.nn.one_hot(a, k, dtype=jnp.float32), tuple(f"{name}={i}" for i in range(k))
    if isinstance(space, MultiBinary):
        names = tuple(f"{name}{i}" for i in range(space.n))
        return space.n, lambda a: jnp.clip(jnp.asarray(a, jnp.float32), 0, 1), names
    if isinstance(space, spaces.Box):
        size = int(np.prod(space.shape))
        lo = np.broadcast_to(np.asarray(space.low, np.float32), space.shape).reshape(-1)
        hi = np.broadcast_to(np.asarray(space.high, np.float32), space.shape).reshape(-1)
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise ValueError(f"last-action needs a bounded Box for {name}, got bounds {lo} .. {hi}")
        mid, half = (hi + lo) / 2, np.maximum((hi - lo) / 2, 1e-12)

        def encode(a):
            a = jnp.clip(jnp.asarray(a, jnp.float32).reshape(-1), lo, hi)
            return (a - mid) / half

        return size, encode, tuple(f"{name}{i}" for i in range(size)) if size != 1 else (name,)
    raise ValueError(f"last-action cannot encode a {type(space).__name__} action part ({name})")


def _centred_encoder(space: spaces.Space):
    """``(size, encode)`` of a control for ``control-sum``: a ``Discrete(2)`` as ``2a - 1``, a
    ``Discrete(k)`` one-hot, a bounded ``Box`` scaled to [-1, 1] (``_encoder``'s)."""
    if isinstance(space, spaces.Discrete) and int(space.n) == 2:
        return 1, lambda a: (2.0 * jnp.clip(jnp.asarray(a, jnp.float32), 0, 1) - 1.0).reshape(1)
    if isinstance(space, (spaces.Discrete, spaces.Box)):
        size, encode, _ = _encoder(space, "control")
        return size, encode
    raise ValueError(f"control-sum cannot sum a {type(space).__name__} control")


class MemoryFeatures(environment.Environment):
    """``env`` (a ``CostlyObservation``) with memory features appended to every observation.

    Args:
        env: the costly-observation environment; any scenario.
        features: any of ``FEATURES`` (``age``, ``flag``, ``last-action``).
        age_max: the age, in steps, at which the scaled age reads 1.

    Params are the wrapped env's (``ObsParams``); every attribute this class does not define
    (``scenario``, ``sensors``, ``n``, ``make_params``, ``decision_family``, ...) is the wrapped
    env's. Raises ``ValueError`` on an unknown feature, an ``age_max`` < 1, or an env that is not a
    ``CostlyObservation``.
    """

    def __init__(self, env: CostlyObservation, features: Sequence[str] = ("age",), age_max: int = AGE_MAX):
        super().__init__()
        if not isinstance(env, CostlyObservation):
            raise ValueError(f"MemoryFeatures wraps a CostlyObservation, got {type(env).__name__}")
        self.features = check_features(features, age_max)
        if not self.features:
            raise ValueError(f"MemoryFeatures needs at least one feature; valid: {', '.join(FEATURES)}")
        self.age_max = int(age_max)
        self._env = env
        parts = [
            _encoder(env.control_space(), "prev_control"),
            _encoder(env.decision_space(), "prev_decision"),
        ]
        self._encoders = [p[1] for p in parts]
        self._action_size = sum(p[0] for p in parts)
        self._sum_size, self._encode_sum = 0, None
        if "control-sum" in self.features:
            self._sum_size, self._encode_sum = _centred_encoder(env.control_space())
        inner_names = getattr(env.unwrapped, "obs_names", tuple(f"o{i}" for i in range(env.obs_dim)))
        names = list(inner_names)
        low, high = [], []
        sensors = env.sensors.names
        if "age" in self.features:
            names += [f"age_{s}" for s in sensors]
            low += [0.0] * len(sensors)
            high += [1.0] * len(sensors)
        if "flag" in self.features:
            names += [f"fresh_{s}" for s in sensors]
            low += [0.0] * len(sensors)
            high += [1.0] * len(sensors)
        if "last-action" in self.features:
            for p in parts:
                names += list(p[2])
            low += [-1.0] * self._action_size
            high += [1.0] * self._action_size
        if "control-sum" in self.features:
            per = [""] if self._sum_size == 1 else [f"_{i}" for i in range(self._sum_size)]
            names += [f"control_sum_{s}{i}" for s in sensors for i in per]
            low += [-1.0] * (len(sensors) * self._sum_size)
            high += [1.0] * (len(sensors) * self._sum_size)
        self.obs_names = tuple(names)
        self.feature_names = self.obs_names[len(inner_names) :]
        self._feature_low, self._feature_high = np.asarray(low, np.float32), np.asarray(high, np.float32)

    def __getattr__(self, name: str):
        # only called for what this class lacks: the wrapped env's scenario, sensors, n, make_params, ...
        if name.startswith("__") or name == "_env":
            raise AttributeError(name)
        return getattr(self._env, name)

    # ------------------------------------------------------------------ features
    def _encode_action(self, action) -> jax.Array:
        control, decision = action
        return jnp.concatenate([enc(a) for enc, a in zip(self._encoders, (control, decision))])

    def _features(self, age: jax.Array, fresh: jax.Array, last_action: jax.Array, control_sum=None) -> jax.Array:
        parts = []
        if "age" in self.features:
            parts.append(jnp.minimum(age, self.age_max).astype(jnp.float32) / self.age_max)
        if "flag" in self.features:
            parts.append(fresh.astype(jnp.float32))
        if "last-action" in self.features:
            parts.append(last_action)
        if "control-sum" in self.features:
            parts.append(jnp.clip(control_sum / self.age_max, -1.0, 1.0).reshape(-1))
        return jnp.concatenate(parts)

    def _observe(self, obs: jax.Array, features: jax.Array) -> jax.Array:
        return jnp.concatenate([obs, features.astype(obs.dtype)])

    # ------------------------------------------------------------------ dynamics
    @staticmethod
    def _state(inner, age: jax.Array, last_action: jax.Array, control_sum: jax.Array | None) -> MemoryState:
        """The wrapper's state: a ``ControlSumState`` where the control-sum feature keeps sums."""
        if control_sum is None:
            return MemoryState(inner=inner, age=age, last_action=last_action)
        return ControlSumState(inner=inner, age=age, last_action=last_action, control_sum=control_sum)

    def step_env(self, key, state: MemoryState, action, params):
        obs, inner, reward, terminated, info = self._env.step_env(key, state.inner, action, params)
        fresh = jnp.asarray(info["sampled"], bool)
        age = jnp.where(fresh, 0, jnp.minimum(state.age + 1, _AGE_CAP)).astype(jnp.int32)
        last_action = self._encode_action(action)
        control_sum = None
        if self._encode_sum is not None:  # the control-sum feature
            assert isinstance(state, ControlSumState)  # reset_env made it so
            pushed = state.control_sum + self._encode_sum(action[0])[None, :]
            control_sum = jnp.where(fresh[:, None], 0.0, pushed)
        features = self._features(age, fresh, last_action, control_sum)
        info = {**info, "memory": features}
        return self._observe(obs, features), self._state(inner, age, last_action, control_sum), reward, terminated, info

    def reset_env(self, key, params):
        obs, inner = self._env.reset_env(key, params)
        n = self._env.n
        age = jnp.zeros(n, jnp.int32)
        last_action = jnp.zeros(self._action_size, jnp.float32)
        control_sum = jnp.zeros((n, self._sum_size), jnp.float32) if self._encode_sum is not None else None
        features = self._features(age, jnp.ones(n, bool), last_action, control_sum)
        return self._observe(obs, features), self._state(inner, age, last_action, control_sum)

    def is_truncated(self, state: MemoryState, params) -> jax.Array:
        return self._env.is_truncated(state.inner, params)

    def is_terminated(self, state: MemoryState, params) -> jax.Array:
        return self._env.is_terminated(state.inner, params)

    # ------------------------------------------------------------------ spaces
    @property
    def default_params(self):
        return self._env.default_params

    @property
    def name(self) -> str:
        return f"{self._env.name}+{'+'.join(self.features)}"

    @property
    def num_actions(self) -> int:
        return self._env.num_actions

    @property
    def unwrapped(self) -> environment.Environment:
        return self._env.unwrapped

    @property
    def sensors(self) -> Sensors:
        """The wrapped env's sensors, reading only the observation part (not the features)."""
        inner, d = self._env.sensors, self._env.obs_dim
        return inner._replace(read=lambda obs: inner.read(obs[..., :d]))

    @property
    def costly(self) -> CostlyObservation:
        """The wrapped ``CostlyObservation``."""
        return self._env

    def action_space(self, params=None) -> spaces.Tuple:
        return self._env.action_space(params)

    def observation_space(self, params=None) -> spaces.Box:
        inner = self._env.observation_space(params)
        low = np.concatenate([np.broadcast_to(np.asarray(inner.low, np.float32), inner.shape), self._feature_low])
        high = np.concatenate([np.broadcast_to(np.asarray(inner.high, np.float32), inner.shape), self._feature_high])
        return spaces.Box(jnp.asarray(low), jnp.asarray(high), (len(self.obs_names),), jnp.float32)

    def state_space(self, params=None) -> spaces.Space:
        return self._env.state_space(params)
