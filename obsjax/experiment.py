"""Experiment setup: the environment and trainer a ``TrainConfig`` names, with the paper's presets.

``TrainConfig`` names its environment and scenario; this module, above both ``observation/`` and
``agents/``, turns those names into objects: ``build_env(config)`` wraps the env id in
``CostlyObservation`` with the paper's Q and kappa (``observation.PRESETS``) unless the config
sets them, and ``build_trainer(config)`` hands that env to ``agents.make_trainer``.
"""

from __future__ import annotations

from typing import Any

from obsjax.agents.config import TrainConfig
from obsjax.agents.trainer import Trainer, make_trainer
from obsjax.observation.presets import wrap
from obsjax.observation.scenarios import get_scenario


def build_env(config: TrainConfig):
    """The wrapped environment of ``config``: its env id and scenario (with the config's noise model
    and schedule), the paper's presets unless ``kappa`` or ``Q`` are set, with the config's memory
    features if any (``observation.memory``). Returns ``(env, params)``."""
    scenario = get_scenario(
        config.scenario, config.schedule, noise=config.noise, timer_max=config.timer_max, max_gap=config.max_gap
    )
    overrides: dict[str, Any] = {"fill": config.fill}
    if config.kappa is not None:
        overrides["kappa"] = config.kappa
    if config.Q is not None:
        overrides["Q"] = config.Q
    return wrap(
        config.env,
        scenario,
        sensor_preset=config.sensor_preset,
        features=config.features,
        age_max=config.age_max,
        **overrides,
    )


def check_buildable(config: TrainConfig) -> TrainConfig:
    """Raise ``ValueError`` on what only the env and the policy can check (Q's length, a schedule
    the env cannot run, an exploration the action space cannot take); compiles nothing. Returns
    ``config``."""
    build_trainer(config)
    return config


def build_trainer(config: TrainConfig) -> Trainer:
    """``agents.make_trainer`` on the environment ``config`` names (validated first)."""
    config.validate()
    env, env_params = build_env(config)
    return make_trainer(config, env, env_params)
