"""The costly-observation layer: noise models, observation scenarios, costs, and the wrapper."""

from obsjax.observation import costs, noise, scenarios, sensors
from obsjax.observation.costs import CostModel, additive, awgn_power, inaccuracy_bonus
from obsjax.observation.noise import NoiseModel, gaussian, uniform
from obsjax.observation.presets import PRESETS, Preset
from obsjax.observation.scenarios import (
    SCENARIOS,
    Acquisition,
    Scenario,
    component_skip,
    continuous,
    levels,
    none,
    skip,
)
from obsjax.observation.sensors import Sensors, identity, pendulum_angle
from obsjax.observation.spaces import MultiBinary
from obsjax.observation.wrapper import CostlyObservation, ObsParams, ObsState

__all__ = [
    "PRESETS",
    "SCENARIOS",
    "Acquisition",
    "CostModel",
    "CostlyObservation",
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
    "costs",
    "gaussian",
    "identity",
    "inaccuracy_bonus",
    "levels",
    "noise",
    "none",
    "pendulum_angle",
    "scenarios",
    "sensors",
    "skip",
    "uniform",
]
