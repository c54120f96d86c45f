"""The paper's settings for each environment: noise scales Q and cost weights kappa.

Q is set, as the paper does (A.2), as a fraction of "the full range of the associated
observation": Q_i = fraction_i * (high_i - low_i). kappa_A and kappa_B are Table 2's.

Where the paper is exact we copy it; where it is silent we choose, say so here and in the README,
and keep the choice a parameter (``CostlyObservation(..., Q=...)`` or ``make(..., Q=...)``):

- MountainCarContinuous-v0: ranges position [-1.2, 0.6], velocity [-0.07, 0.07], fraction 0.1,
  so Q = (0.18, 0.014), as Section 4.1 states. kappa_A = 5e-6, kappa_B = 0.5.
- MountainCarContinuousVertical-v0 (A.4): height [0.1, 1], velocity as above, fraction 0.1,
  Q = (0.09, 0.014). kappa_A = 5e-6. *Choice*: the paper runs only Scenario A here; kappa_B is
  taken from MountainCarContinuous (0.5).
- Pendulum-v0 / v1: *choice*: two sensors, angle theta and angular velocity, with the angle's
  noise applied before cos/sin (``sensors.pendulum_angle``), matching the paper's two Q values
  and its plots over angle and angular velocity. Ranges theta [-pi, pi], theta_dot [-8, 8],
  fractions (0.1, 0.2), so Q = (0.2 pi, 3.2). kappa_A = 1, kappa_B = 0.2.
- CartPole-v1: fraction 0.2 for all four components. *Choice*: the velocities have no finite
  range, and the position and angle bounds of gym's observation space are twice the termination
  thresholds. We use the range an episode can actually visit: x in [-2.4, 2.4] and theta in
  [-12 deg, 12 deg] (the termination thresholds), x_dot in [-2, 2] and theta_dot in [-3, 3] (the
  largest speeds a uniformly random policy reached in 300 gymnasium episodes were 1.98 and 3.07).
  So Q = (0.96, 0.8, 0.0838, 1.2). kappa_A = 0.2, kappa_B = 0.04.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from obsjax import envs
from obsjax.observation.memory import AGE_MAX, MemoryFeatures, check_features
from obsjax.observation.scenarios import Scenario, get_scenario
from obsjax.observation.sensors import Sensors, identity, pendulum_angle
from obsjax.observation.wrapper import CostlyObservation


@dataclass(frozen=True)
class Preset:
    env_id: str
    sensor_ranges: tuple[tuple[float, float], ...]
    q_fraction: tuple[float, ...]
    kappa_A: float
    kappa_B: float
    sensors: Callable[[], Sensors] | None = None  # None: one sensor per observation component

    @property
    def Q(self) -> np.ndarray:
        lo, hi = np.asarray(self.sensor_ranges, np.float64).T
        return (np.asarray(self.q_fraction) * (hi - lo)).astype(np.float32)

    def kappa(self, scenario: str | Scenario) -> float:
        """The paper's cost weight for ``scenario`` (a name or a ``Scenario``): the one its
        ``cost_weight`` declares (kappa_A for A and fixed-beta, kappa_B for the skip-type
        scenarios), 0 for a scenario without cost."""
        weight = get_scenario(scenario).cost_weight
        return 0.0 if weight is None else float(getattr(self, weight))


_TWELVE_DEG = 12 * 2 * math.pi / 360
_MC = ((-1.2, 0.6), (-0.07, 0.07))
_PENDULUM: dict[str, Any] = dict(
    sensor_ranges=((-math.pi, math.pi), (-8.0, 8.0)),
    q_fraction=(0.1, 0.2),
    kappa_A=1.0,
    kappa_B=0.2,
    sensors=pendulum_angle,
)

# Pendulum's other reading of A.2 ("Q^1 = 0.1 and Q^2 = 0.2 for Pendulum", as fractions of each
# observation's range): noise on each observed component, cos theta and sin theta (range 2, so
# Q = 0.2 each) and theta_dot (range 16, Q = 3.2); near upright about a third of the angle noise.
_PENDULUM_COMPONENTS: dict[str, Any] = dict(
    sensor_ranges=((-1.0, 1.0), (-1.0, 1.0), (-8.0, 8.0)),
    q_fraction=(0.1, 0.1, 0.2),
    kappa_A=1.0,
    kappa_B=0.2,
    sensors=lambda: identity(("cos_theta", "sin_theta", "theta_dot")),
)

PRESETS: dict[str, Preset] = {
    "MountainCarContinuous-v0": Preset("MountainCarContinuous-v0", _MC, (0.1, 0.1), 5e-6, 0.5),
    "MountainCarContinuousVertical-v0": Preset(
        "MountainCarContinuousVertical-v0", ((0.1, 1.0), _MC[1]), (0.1, 0.1), 5e-6, 0.5
    ),
    "Pendulum-v0": Preset("Pendulum-v0", **_PENDULUM),
    "Pendulum-v1": Preset("Pendulum-v1", **_PENDULUM),
    "CartPole-v1": Preset(
        "CartPole-v1",
        ((-2.4, 2.4), (-2.0, 2.0), (-_TWELVE_DEG, _TWELVE_DEG), (-3.0, 3.0)),
        (0.2, 0.2, 0.2, 0.2),
        0.2,
        0.04,
    ),
}


# named sensor readings beside each env's default (its ``PRESETS`` entry, named "default" here)
SENSOR_PRESETS: dict[str, dict[str, Preset]] = {
    env_id: {"default": PRESETS[env_id], "angle": PRESETS[env_id], "components": Preset(env_id, **_PENDULUM_COMPONENTS)}
    for env_id in ("Pendulum-v0", "Pendulum-v1")
}


def get_preset(env_id: str, sensors: str | None = None) -> Preset | None:
    """The paper's preset for ``env_id`` with the named sensor reading (None: the default one).

    Pendulum has two: ``angle`` (the default; two sensors, noise on the angle before cos/sin) and
    ``components`` (noise on cos theta, sin theta and theta_dot). Other envs have only the default."""
    if sensors is None or sensors == "default":
        return PRESETS.get(env_id)
    named = SENSOR_PRESETS.get(env_id, {})
    if sensors not in named:
        valid = ", ".join(named) if named else "default (this env has no other sensor preset)"
        raise ValueError(f"unknown sensor preset {sensors!r} for {env_id}; valid: {valid}")
    return named[sensors]


OVERRIDES = ("Q", "kappa", "lambda_", "sensors", "env_params", "fill")


def wrap(
    env_id: str,
    scenario: str | Scenario,
    sensor_preset: str | None = None,
    features: Sequence[str] = (),
    age_max: int = AGE_MAX,
    **overrides: Any,
):
    """``(env, params)``: ``env_id`` in ``scenario`` with the paper's preset for the env.

    ``sensor_preset`` names another of the env's sensor readings (``get_preset``). Any of ``Q``,
    ``kappa``, ``lambda_``, ``sensors``, ``env_params`` in ``overrides`` replaces the preset's value;
    ``fill`` (``wrapper.FILLS``: ``hold``, the default, ``predict`` or ``kalman``) is what the agent is shown.
    ``features`` (any of ``memory.FEATURES``: ``age``, ``flag``, ``last-action``, ``control-sum``) wraps the
    ``CostlyObservation`` in ``MemoryFeatures`` (beyond the paper; none by default).
    ``obsjax.make(env_id, scenario)`` is the public spelling.
    """
    features = check_features(features, age_max)  # before any env is built
    env, env_params = envs.create(env_id)
    scenario = get_scenario(scenario)
    unknown = set(overrides) - set(OVERRIDES)
    if unknown:
        raise ValueError(f"unknown overrides {sorted(unknown)}; valid: {sorted(OVERRIDES)}")
    preset = get_preset(env_id, sensor_preset)
    settings: dict[str, Any] = {"env_params": env_params}
    if preset is not None:
        settings.update(Q=preset.Q, kappa=preset.kappa(scenario), sensors=preset.sensors() if preset.sensors else None)
    settings.update(overrides)
    wrapped = CostlyObservation(env, scenario, **settings)
    if features:
        return MemoryFeatures(wrapped, features, age_max), wrapped.default_params
    return wrapped, wrapped.default_params
