"""The costly-observation layer: noise models, observation scenarios, costs, and the wrapper."""

from obsjax.observation import costs, memory, noise, scenarios, sensors
from obsjax.observation.costs import CostModel, additive, awgn_power, inaccuracy_bonus
from obsjax.observation.memory import FEATURES, MemoryFeatures, MemoryState
from obsjax.observation.noise import NoiseModel, gaussian, uniform
from obsjax.observation.presets import PRESETS, Preset
from obsjax.observation.scenarios import (
    LEARNED,
    SCENARIOS,
    SCHEDULES,
    Acquisition,
    Scenario,
    component_skip,
    continuous,
    fixed_beta,
    levels,
    none,
    periodic,
    random_skip,
    send_on_delta,
    skip,
)
from obsjax.observation.sensors import Sensors, identity, pendulum_angle
from obsjax.observation.spaces import MultiBinary
from obsjax.observation.wrapper import CostlyObservation, ObsParams, ObsState

__all__ = [
    "LEARNED",
    "PRESETS",
    "SCENARIOS",
    "SCHEDULES",
    "Acquisition",
    "CostModel",
    "CostlyObservation",
    "FEATURES",
    "MemoryFeatures",
    "MemoryState",
    "MultiBinary",
    "NoiseModel",
    "ObsParams",
    "ObsState",
    "Preset",
    "Scenario",
    "Sensors",
    "additive",
    "awgn_power",
    "component_skip",
    "continuous",
    "fixed_beta",
    "costs",
    "gaussian",
    "identity",
    "inaccuracy_bonus",
    "levels",
    "memory",
    "noise",
    "none",
    "pendulum_angle",
    "periodic",
    "random_skip",
    "send_on_delta",
    "scenarios",
    "sensors",
    "skip",
    "uniform",
]
