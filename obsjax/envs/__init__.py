"""Pure-JAX classic-control environments on the gymnax 1.0 API, equal to gymnasium's."""

from obsjax.envs.cartpole import CartPole
from obsjax.envs.mountain_car import MountainCarContinuous, MountainCarVertical, height
from obsjax.envs.pendulum import Pendulum, angle_normalize
from obsjax.envs.registry import ENV_IDS, check_env_id, create

__all__ = [
    "ENV_IDS",
    "CartPole",
    "MountainCarContinuous",
    "MountainCarVertical",
    "Pendulum",
    "angle_normalize",
    "check_env_id",
    "create",
    "height",
]
