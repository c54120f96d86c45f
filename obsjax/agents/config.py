"""Training configuration: one frozen dataclass, the single source of defaults and help text.

Static settings (sizes, loop counts, names) shape the compiled program. The coefficients a sweep
varies (gamma, lambda, max_kl, damping, entropy and learning rates, and the env's kappa and Q) are
copied into ``Hyper``, a pytree of traced leaves, so ``jax.vmap`` over a grid of them trains the
whole grid in one compiled call.

Defaults are the paper's Table 3 (TRPO, hill-a stable-baselines semantics) with its 1024-step batch
from one environment. ``PRESETS["large-batch"]`` spreads a bigger batch over thousands of envs.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from typing import Any

import jax.numpy as jnp
from flax import struct

ALGOS = ("trpo", "ppo")


def _f(default, help: str, **kw):
    return field(default=default, metadata={"help": help, **kw})


@dataclass(frozen=True)
class TrainConfig:
    env: str = _f("CartPole-v1", "environment id")
    scenario: str = _f("B", "observation scenario")
    algo: str = _f("trpo", "training algorithm")
    total_timesteps: int = _f(1_000_000, "env-steps per seed (rounded down to whole batches)")
    num_envs: int = _f(1, "parallel environments per seed (the paper: 1)")
    timesteps_per_batch: int = _f(1024, "env-steps per update, over all envs (Table 3: 1024)")
    seeds: int = _f(1, "independent seeds, trained together in one vmapped call")
    seed: int = _f(0, "base seed; seed i uses fold_in(PRNGKey(seed), i)")
    kappa: float | None = _f(None, "observation cost weight (default: the paper's Table 2 value)")
    Q: tuple[float, ...] | None = _f(None, "noise scale per sensor (default: the paper's, A.2)")
    schedule: float | None = _f(
        None, "fixed schedules only: skip probability (random-skip), period k (periodic), beta (fixed-beta)"
    )
    noise: str = _f("uniform", "Scenario A noise model: uniform (the paper) or gaussian")
    hidden: tuple[int, ...] = _f((64, 64), "hidden layer sizes of the actor and of the critic")
    gamma: float = _f(0.98, "discount factor (Table 3: 0.98)")
    lam: float = _f(0.9, "GAE lambda (Table 3: 0.9)")
    truncation_as_termination: bool = _f(
        False, "treat time-limit truncation as termination, as stable-baselines did (default: bootstrap)"
    )
    # TRPO (Table 3)
    max_kl: float = _f(0.000193, "TRPO: KL threshold (Table 3: 0.000193)")
    cg_damping: float = _f(2.35e-5, "TRPO: Fisher damping (Table 3: 2.35e-5)")
    cg_iters: int = _f(10, "TRPO: conjugate-gradient iterations")
    entcoeff: float = _f(0.01118, "TRPO: entropy weight (Table 3: 0.01118)")
    vf_iters: int = _f(10, "TRPO: value-function epochs per update (Table 3: 10)")
    vf_stepsize: float = _f(0.00428, "TRPO: value-function Adam step size (Table 3: 0.00428)")
    vf_minibatch: int = _f(128, "TRPO: value-function minibatch size (stable-baselines: 128)")
    fvp_subsample: int = _f(5, "TRPO: Fisher-vector products use every k-th sample (stable-baselines: 5)")
    linesearch_tries: int = _f(10, "TRPO: backtracking line-search tries (stable-baselines: 10)")
    # PPO (stable-baselines3 defaults)
    ppo_lr: float = _f(3e-4, "PPO: Adam learning rate")
    ppo_epochs: int = _f(10, "PPO: epochs per update")
    ppo_minibatch: int = _f(64, "PPO: minibatch size")
    clip_eps: float = _f(0.2, "PPO: clipping range")
    ppo_ent_coef: float = _f(0.0, "PPO: entropy coefficient")
    ppo_vf_coef: float = _f(0.5, "PPO: value-loss coefficient")
    max_grad_norm: float = _f(0.5, "PPO: global gradient-norm clip")
    # running
    chunk_updates: int = _f(10, "updates per compiled chunk (progress, metrics and checkpoints between chunks)")
    eval_episodes: int = _f(1000, "evaluation episodes after training (the paper: 1000)")

    # ---------------------------------------------------------------- derived
    @property
    def num_steps(self) -> int:
        """Steps per environment per update."""
        return self.timesteps_per_batch // self.num_envs

    @property
    def num_updates(self) -> int:
        return self.total_timesteps // self.timesteps_per_batch

    def validate(self) -> TrainConfig:
        """Raise ``ValueError`` naming the valid choices on any bad setting. Returns self."""
        from obsjax.envs import ENV_IDS
        from obsjax.observation import SCENARIOS
        from obsjax.observation.noise import NOISE_MODELS

        if self.env not in ENV_IDS:
            raise ValueError(f"unknown env {self.env!r}; valid: {', '.join(ENV_IDS)}")
        if self.scenario not in SCENARIOS:
            raise ValueError(f"unknown scenario {self.scenario!r}; valid: {', '.join(SCENARIOS)}")
        if self.algo not in ALGOS:
            raise ValueError(f"unknown algo {self.algo!r}; valid: {', '.join(ALGOS)}")
        if self.noise not in NOISE_MODELS:
            raise ValueError(f"unknown noise {self.noise!r}; valid: {', '.join(NOISE_MODELS)}")
        for name in ("total_timesteps", "num_envs", "timesteps_per_batch", "seeds", "cg_iters", "vf_iters",
                     "vf_minibatch", "fvp_subsample", "linesearch_tries", "ppo_epochs", "ppo_minibatch",
                     "chunk_updates", "eval_episodes"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.timesteps_per_batch % self.num_envs:
            raise ValueError(
                f"timesteps_per_batch ({self.timesteps_per_batch}) must be divisible by num_envs ({self.num_envs})"
            )
        if self.total_timesteps < self.timesteps_per_batch:
            raise ValueError(
                f"total_timesteps ({self.total_timesteps}) must be at least one batch ({self.timesteps_per_batch})"
            )
        minibatch = self.vf_minibatch if self.algo == "trpo" else self.ppo_minibatch
        if minibatch > self.timesteps_per_batch:
            raise ValueError(f"the minibatch ({minibatch}) is larger than the batch ({self.timesteps_per_batch})")
        if not self.hidden or any(h < 1 for h in self.hidden):
            raise ValueError(f"hidden sizes must be positive, got {self.hidden}")
        for name in ("gamma", "lam"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must lie in [0, 1], got {getattr(self, name)}")
        for name in ("max_kl", "vf_stepsize", "ppo_lr", "clip_eps"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        for name in ("cg_damping", "entcoeff", "ppo_ent_coef", "ppo_vf_coef", "max_grad_norm"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.kappa is not None and self.kappa < 0:
            raise ValueError(f"kappa must be >= 0, got {self.kappa}")
        if self.schedule is not None:
            from obsjax.observation.scenarios import get_scenario

            get_scenario(self.scenario, self.schedule)  # raises on a non-schedule scenario or a bad value
        return self

    def replace(self, **changes: Any) -> TrainConfig:
        unknown = set(changes) - {f.name for f in dataclasses.fields(self)}
        if unknown:
            raise ValueError(f"unknown config fields {sorted(unknown)}; valid: {sorted(f.name for f in dataclasses.fields(self))}")
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TrainConfig:
        d = dict(d)
        for key in ("Q", "hidden"):
            if d.get(key) is not None:
                d[key] = tuple(d[key])
        return cls().replace(**d)

    @classmethod
    def from_json(cls, path) -> TrainConfig:
        with open(path) as f:
            return cls.from_dict(json.load(f))


PRESETS: dict[str, dict[str, Any]] = {
    # The paper: 1024 env-steps per update from one environment.
    "paper": {"num_envs": 1, "timesteps_per_batch": 1024},
    # Thousands of envs (beyond the paper): 2048 x 16 = 32768 env-steps per update, 32 times the
    # paper's. Minibatches grow with the batch, and the value function / PPO take fewer epochs
    # (3 and 4), since each epoch already sees 32 times the data: an update is ~24 optimiser steps.
    "large-batch": {
        "num_envs": 2048,
        "timesteps_per_batch": 32768,
        "vf_minibatch": 4096,
        "vf_iters": 3,
        "ppo_minibatch": 4096,
        "ppo_epochs": 4,
    },
}


@struct.dataclass
class Hyper:
    """The traced coefficients of a run; vmap over any of them to train a grid in one call."""

    gamma: jnp.ndarray
    lam: jnp.ndarray
    max_kl: jnp.ndarray
    cg_damping: jnp.ndarray
    entcoeff: jnp.ndarray
    vf_stepsize: jnp.ndarray
    ppo_lr: jnp.ndarray
    clip_eps: jnp.ndarray
    ppo_ent_coef: jnp.ndarray
    ppo_vf_coef: jnp.ndarray
    env_params: Any  # the wrapped env's ObsParams: kappa, Q, ...


def hyper_from_config(config: TrainConfig, env_params) -> Hyper:
    f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    return Hyper(
        gamma=f32(config.gamma),
        lam=f32(config.lam),
        max_kl=f32(config.max_kl),
        cg_damping=f32(config.cg_damping),
        entcoeff=f32(config.entcoeff),
        vf_stepsize=f32(config.vf_stepsize),
        ppo_lr=f32(config.ppo_lr),
        clip_eps=f32(config.clip_eps),
        ppo_ent_coef=f32(config.ppo_ent_coef),
        ppo_vf_coef=f32(config.ppo_vf_coef),
        env_params=env_params,
    )
