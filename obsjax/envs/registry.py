"""Environment ids: the one place that maps an id to an environment (``create``).

``obsjax.make`` is the public way to get one, plain or wrapped in a scenario."""

from __future__ import annotations

from collections.abc import Callable

from gymnax.environments import environment

from obsjax.envs.cartpole import CartPole
from obsjax.envs.mountain_car import MountainCarContinuous, MountainCarVertical
from obsjax.envs.pendulum import Pendulum

_FACTORIES: dict[str, Callable[[], environment.Environment]] = {
    "CartPole-v1": CartPole,
    "Pendulum-v1": lambda: Pendulum("v1"),
    "Pendulum-v0": lambda: Pendulum("v0"),
    "MountainCarContinuous-v0": MountainCarContinuous,
    "MountainCarContinuousVertical-v0": MountainCarVertical,
}

ENV_IDS: tuple[str, ...] = tuple(_FACTORIES)


def check_env_id(env_id: str) -> str:
    """Return ``env_id`` if it is registered, else raise ``ValueError`` naming the valid ids."""
    if env_id not in _FACTORIES:
        raise ValueError(f"unknown env id {env_id!r}; valid ids: {', '.join(ENV_IDS)}")
    return env_id


def create(env_id: str):
    """Return ``(env, default_params)`` for a registered obsjax environment."""
    env = _FACTORIES[check_env_id(env_id)]()
    return env, env.default_params
