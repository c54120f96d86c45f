"""Agents: factored policies, rollouts, GAE, TRPO and PPO, and ``make_train``."""

from obsjax.agents.config import ALGOS, PRESETS, Hyper, TrainConfig, hyper_from_config
from obsjax.agents.trainer import Metrics, Trainer, TrainState, make_train, make_trainer

__all__ = ["ALGOS", "PRESETS", "Hyper", "Metrics", "TrainConfig", "TrainState", "Trainer", "hyper_from_config", "make_train", "make_trainer"]
