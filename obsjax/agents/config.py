"""Training configuration: one frozen dataclass, the single source of defaults and help text.

``TrainConfig`` describes a training run: the environment and observation scenario (by name), the
batch layout and budget, the discounting, and ``algo_config``, the chosen algorithm's own
``Config`` (``agents/trpo.py``, ``agents/ppo.py``; looked up in ``agents/registry.py``). Its flat
form (``to_dict``, ``from_dict``, config files, command-line flags) lists the algorithm's settings
beside the others, so ``config.replace(max_kl=1e-3)`` and ``--max-kl 1e-3`` both reach
``config.algo_config.max_kl``.

Static settings (sizes, loop counts, names) shape the compiled program. The coefficients a sweep
varies (gamma, lambda, the algorithm's traced settings, and the env's kappa and Q) are copied into
``Hyper``, a pytree of traced leaves, so ``jax.vmap`` over a grid of them trains the whole grid in
one compiled call.

Defaults are the paper's Table 3 (TRPO, hill-a stable-baselines semantics) with its 1024-step batch
from one environment. ``PRESETS["large-batch"]`` spreads a bigger batch over thousands of envs;
``PRESETS["sparse-reward"]`` is the paper's settings with the networks' inputs scaled to [-1, 1],
a longer horizon and more entropy (for Mountain Car's distant goal); ``PRESETS["sparse-reward-warmup"]``
adds more entropy still and a kappa that ramps up from 0; ``PRESETS["ar1-exploration"]`` is the
paper's settings with the control's exploration noise correlated in time (AR(1)), which finds
Mountain Car's goal on every seed of every cell measured.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from typing import Any

import jax.numpy as jnp
from flax import struct

from obsjax.agents.algorithm import check_settings, setting, traced
from obsjax.agents.networks import check_weight_init
from obsjax.agents.policy import (
    HEADS,
    INPUT_SCALINGS,
    NETWORKS,
    check_ar1_parts,
    check_clock_prior,
    check_exploration,
    check_freeze_decision,
)
from obsjax.agents.registry import ALGORITHMS, ALGOS, SETTING_OWNER, get_algorithm
from obsjax.envs import ENV_IDS
from obsjax.envs.batched import check_stepping
from obsjax.observation.memory import FEATURES, check_features
from obsjax.observation.noise import NOISE_MODELS
from obsjax.observation.presets import get_preset
from obsjax.observation.scenarios import SCENARIOS, get_scenario
from obsjax.observation.wrapper import FILLS

# what a run started from another (``init_from``) takes from it: its actor and critic; only its
# actor as the held decision's copy (``freeze_decision``), the control and the critic fresh; or its
# control and critic, the decision fresh (``runs.grown``: the source may be a fixed schedule's run)
INIT_PARTS = ("all", "decision", "control")
# names of PPO settings before each algorithm owned its config: still read from old config files
RENAMED = {
    "ppo_lr": "lr",
    "ppo_epochs": "epochs",
    "ppo_minibatch": "minibatch",
    "ppo_ent_coef": "ent_coef",
    "ppo_vf_coef": "vf_coef",
}
# values renamed since: still read from old config files (input scaling's paper choice was "none")
RENAMED_VALUES = {"input_scaling": {"none": "raw"}}


@dataclass(frozen=True)
class TrainConfig:
    env: str = setting("CartPole-v1", "environment id")
    scenario: str = setting("B", "observation scenario")
    algo: str = setting("trpo", "training algorithm")
    total_timesteps: int = setting(1_000_000, "env-steps per seed (rounded down to whole batches)", low=1)
    num_envs: int = setting(1, "parallel environments per seed (the paper: 1)", low=1)
    timesteps_per_batch: int = setting(1024, "env-steps per update, over all envs (Table 3: 1024)", low=1)
    seeds: int = setting(1, "independent seeds, trained together in one vmapped call", low=1)
    seed: int = setting(0, "base seed; seed i uses fold_in(PRNGKey(seed), i)")
    kappa: float | None = setting(None, "observation cost weight (default: the paper's Table 2 value)", low=0)
    kappa_warmup: int = setting(
        0,
        "env-steps over which training's kappa ramps linearly from 0 to its value, so that observing is "
        "free while the task is first learned (beyond the paper; 0: the full kappa from the start, the "
        "paper's). Evaluation always charges the full kappa",
        low=0,
    )
    Q: tuple[float, ...] | None = setting(None, "noise scale per sensor (default: the paper's, A.2)")
    schedule: float | None = setting(
        None,
        "fixed schedules only: skip probability (random-skip), period k (periodic), beta (fixed-beta), "
        "threshold delta in units of each sensor's Q (send-on-delta)",
    )
    timer_max: int = setting(10, "timer scenario only: the longest delay K the agent may choose, in steps", low=1)
    max_gap: int | None = setting(
        None, "send-on-delta only: a sample on the K-th step after the last at the latest (default: no bound)", low=1
    )
    mask_unread: bool = setting(
        False,
        "timer scenario only: leave the decisions the env did not read (while the countdown runs) out of the "
        "policy's log-prob, entropy and KL (default false: every step's decision counts; measured on CartPole "
        "with memory features, 5 seeds x 1M env-steps, the two give the same return and rate)",
    )
    noise: str = setting("uniform", "noise model of noisy readings: uniform (the paper) or gaussian")
    sensor_preset: str = setting(
        "default", "what the agent's sensors read (Pendulum: angle, the default, or components: cos, sin, theta_dot)"
    )
    features: tuple[str, ...] = setting(
        (),
        "memory features appended to the observation (beyond the paper): any of age (steps since each "
        "sensor's last fresh reading, scaled by --age-max), flag (fresh or held), last-action, control-sum (the "
        "controls taken since each sensor's last fresh reading, summed, over --age-max)",
    )
    age_max: int = setting(10, "memory feature age: the steps at which the scaled age reads 1", low=1)
    fill: str = setting(
        "hold",
        "what the agent is shown: hold (a skipped sensor's last acquired reading, the paper), predict (that "
        "reading advanced by the env's own dynamics with the controls since) or kalman (an extended Kalman "
        "filter's estimate from every reading, weighed by its noise); beyond the paper",
    )
    hidden: tuple[int, ...] = setting((64, 64), "hidden layer sizes of the actor and of the critic")
    policy: str = setting(
        "mlp",
        "network: mlp (the paper's) or gru (beyond the paper: a recurrent actor, its state read by the critic)",
    )
    gru_size: int = setting(64, "policy gru only: units of the actor's GRU cell", low=1)
    policy_head: str = setting(
        "paper",
        "action distribution: paper (one Box Gaussian with discrete parts rounded, or MultiDiscrete, as the "
        "paper's stable-baselines agent) or factored (Bernoulli skip bit, categorical level, Gaussian beta)",
    )
    weight_init: str = setting(
        "orthogonal",
        "how the networks' kernels start: orthogonal (stable-baselines', the paper's) or lecun (flax's default "
        "lecun_normal, as rejax's networks; beyond the paper)",
    )
    input_scaling: str = setting(
        "raw",
        "what the networks read: raw (the observation as given, the paper) or bounds (each component with "
        "finite bounds mapped to [-1, 1]; beyond the paper)",
    )
    exploration: str = setting(
        "white",
        "how the Gaussian action parts explore: white (a fresh draw every step, the paper), gsde (generalized "
        "state-dependent exploration, stable-baselines3's use_sde: noise that is a function of the state through "
        "a random matrix drawn at each episode's start, so it is correlated in time; mlp policy only; beyond the "
        "paper) or ar1 (white noise's distribution at every step, consecutive draws correlated by --ar1-rho: an "
        "Ornstein-Uhlenbeck process; mlp policy only; beyond the paper)",
    )
    sde_sample_freq: int = setting(
        0, "exploration gsde only: draw the exploration matrix again every N steps (0: once an episode)", low=0
    )
    sde_log_std_init: float = setting(
        0.0,
        "exploration gsde only: the initial log std of the exploration matrix's entries (stable-baselines3's "
        "log_std_init default)",
    )
    ar1_rho: float = setting(
        0.95,
        "exploration ar1 only: the correlation of consecutive steps' noise, in [0, 1) (0: white noise's draws; "
        "the noise forgets in about 1 / (1 - rho) steps)",
        low=0,
        high=1,
    )
    ar1_parts: str = setting(
        "control",
        "exploration ar1 only: which Gaussian action parts are correlated in time: control (the decision's draws "
        "stay white) or all (a Box decision's too)",
    )
    init_from: str | None = setting(
        None,
        "a run folder whose trained actor and critic this run starts from, seed i from its seed i (the same "
        "seeds, env, observation and networks; beyond the paper); the value optimiser, the envs and the counters "
        "start fresh, and the budget counts from 0",
    )
    init_parts: str = setting(
        "all",
        "init_from only: what comes from that run: all (the actor and the critic), decision (only the held "
        "decision's copy of its actor, with --freeze-decision; the control and the critic start fresh, so a "
        "control learns from scratch under a learned timing) or control (its control and critic, the decision "
        "fresh and learning: the run may be of a fixed schedule, periodic or random-skip, whose networks read "
        "no previous decision and write none; a learned timing then starts from a clock's control)",
    )
    freeze_decision: str = setting(
        "off",
        "off (the decision trains), or hold the observation decision at the policy the run starts with (mlp "
        "policy, white exploration; beyond the paper): its distribution comes from a frozen copy of the starting "
        "actor and only the control trains, the decision drawn from it (sampled) or its mode at every step "
        "(mode, the decision a deterministic evaluation takes); with --init-from, a learned timing is kept while "
        "the control learns under it",
    )
    clock_prior: int = setting(
        0,
        "scenario B with the age feature: a periodic schedule's timing added to the skip decision's logit, a "
        "sample every K steps while the network's own logit is small (it starts so), which the network then "
        "learns to change state by state (0: none, the paper; K <= --age-max; beyond the paper)",
        low=0,
    )
    clock_prior_slope: float = setting(
        4.0,
        "clock_prior only: the prior's logit per step of age: -slope * (age - (K - 1.5)), so the steps next to "
        "the clock's are taken with probability sigmoid(slope / 2) (0.88 at 4)",
    )
    stepping: str = setting(
        "per-env",
        "how the rollout's envs draw their random numbers: per-env (a key per env per step, gymnax's way) or "
        "batched (one key per step for the batch, reset states drawn only as often as needed: the same "
        "distributions, other draws; stepping alone is 2-4x faster at thousands of envs, training measured no faster)",
    )
    gamma: float = setting(0.98, "discount factor (Table 3: 0.98)", low=0, high=1)
    lam: float = setting(0.9, "GAE lambda (Table 3: 0.9)", low=0, high=1)
    truncation_as_termination: bool = setting(
        False, "treat time-limit truncation as termination, as stable-baselines did (default: bootstrap)"
    )
    chunk_updates: int = setting(
        10, "updates per compiled chunk (progress, metrics and checkpoints between chunks)", low=1
    )
    eval_episodes: int = setting(1000, "evaluation episodes after training (the paper: 1000)", low=1)
    # the chosen algorithm's settings (``get_algorithm(algo).Config``); None means its defaults
    algo_config: Any = None

    def __post_init__(self):
        if isinstance(self.features, (tuple, list)):  # one spelling of a set of features: FEATURES order
            order = {f: i for i, f in enumerate(FEATURES)}
            object.__setattr__(self, "features", tuple(sorted(self.features, key=lambda f: order.get(f, len(order)))))
        if self.algo_config is None and self.algo in ALGORITHMS:
            object.__setattr__(self, "algo_config", get_algorithm(self.algo).Config())

    # ---------------------------------------------------------------- derived
    @property
    def num_steps(self) -> int:
        """Steps per environment per update."""
        return self.timesteps_per_batch // self.num_envs

    @property
    def num_updates(self) -> int:
        return self.total_timesteps // self.timesteps_per_batch

    def __getattr__(self, name: str) -> Any:
        # the algorithm's settings read as the config's own: config.max_kl is config.algo_config.max_kl
        if name in SETTING_OWNER and name != "algo_config":
            algo_config = self.__dict__.get("algo_config")
            if algo_config is not None and hasattr(algo_config, name):
                return getattr(algo_config, name)
            raise AttributeError(
                f"{name!r} is a setting of {SETTING_OWNER[name]}, and this config's algo is "
                f"{self.__dict__.get('algo')!r}"
            )
        raise AttributeError(name)

    def validate(self) -> TrainConfig:
        """Raise ``ValueError`` naming the valid choices on any bad setting. Returns self."""

        if self.env not in ENV_IDS:
            raise ValueError(f"unknown env {self.env!r}; valid: {', '.join(ENV_IDS)}")
        if self.scenario not in SCENARIOS:
            raise ValueError(f"unknown scenario {self.scenario!r}; valid: {', '.join(SCENARIOS)}")
        algorithm = get_algorithm(self.algo)
        if not isinstance(self.algo_config, algorithm.Config):
            raise ValueError(f"algo_config must be a {self.algo} config, got {type(self.algo_config).__name__}")
        if self.noise not in NOISE_MODELS:
            raise ValueError(f"unknown noise {self.noise!r}; valid: {', '.join(NOISE_MODELS)}")
        get_preset(self.env, self.sensor_preset)  # raises naming the env's valid sensor presets
        if self.fill not in FILLS:
            raise ValueError(f"unknown fill {self.fill!r}; valid: {', '.join(FILLS)}")
        if self.policy not in NETWORKS:
            raise ValueError(f"unknown policy {self.policy!r}; valid: {', '.join(NETWORKS)}")
        check_exploration(self.exploration, self.policy)
        check_freeze_decision(self.freeze_decision, self.policy, self.exploration)
        check_clock_prior(self.clock_prior, self.clock_prior_slope, self.policy, self.exploration)
        if self.clock_prior:
            scenario = get_scenario(self.scenario)
            one_bit = scenario.decision_family == "bernoulli" and scenario.decision_shape(1) == ()
            if not one_bit or "age" not in self.features:
                raise ValueError(
                    f"clock_prior adds to one skip bit's logit and reads the age feature: give a scenario whose "
                    f"decision is one skip bit (B) and features with age (got scenario {self.scenario!r}, "
                    f"features {list(self.features)})"
                )
        if self.clock_prior > self.age_max:
            raise ValueError(
                f"clock_prior {self.clock_prior} needs an age feature that counts that far: age_max >= "
                f"{self.clock_prior}, got {self.age_max}"
            )
        if self.init_parts not in INIT_PARTS:
            raise ValueError(f"unknown init_parts {self.init_parts!r}; valid: {', '.join(INIT_PARTS)}")
        if self.init_parts == "decision" and (self.freeze_decision == "off" or self.init_from is None):
            raise ValueError(
                "init_parts decision takes a run to start from and a held decision: give init_from and "
                "freeze_decision sampled or mode"
            )
        if self.init_parts == "control" and (self.freeze_decision != "off" or self.init_from is None):
            raise ValueError(
                "init_parts control takes a run to start from and a decision that learns: give init_from and "
                "leave freeze_decision off"
            )
        check_ar1_parts(self.ar1_parts)
        if self.policy_head not in HEADS:
            raise ValueError(f"unknown policy_head {self.policy_head!r}; valid: {', '.join(HEADS)}")
        check_stepping(self.stepping)
        check_weight_init(self.weight_init)
        if self.input_scaling not in INPUT_SCALINGS:
            raise ValueError(f"unknown input_scaling {self.input_scaling!r}; valid: {', '.join(INPUT_SCALINGS)}")
        check_settings(self)
        check_settings(self.algo_config)
        if self.timesteps_per_batch % self.num_envs:
            raise ValueError(
                f"timesteps_per_batch ({self.timesteps_per_batch}) must be divisible by num_envs ({self.num_envs})"
            )
        if self.total_timesteps < self.timesteps_per_batch:
            raise ValueError(
                f"total_timesteps ({self.total_timesteps}) must be at least one batch ({self.timesteps_per_batch})"
            )
        algorithm.check(self.algo_config, self.timesteps_per_batch)
        if not self.hidden or any(h < 1 for h in self.hidden):
            raise ValueError(f"hidden sizes must be positive, got {self.hidden}")
        check_features(self.features, self.age_max)  # raises naming the valid features
        seq_len = getattr(self.algo_config, "seq_len", None)
        if self.policy == "gru" and seq_len is not None and self.num_steps % seq_len:
            raise ValueError(
                f"seq_len ({seq_len}) must divide the steps per env in a batch ({self.num_steps}): a recurrent "
                "policy's minibatches are whole segments"
            )
        if self.schedule is not None:
            get_scenario(self.scenario, self.schedule)  # raises on a non-schedule scenario or a bad value
        return self

    def replace(self, **changes: Any) -> TrainConfig:
        """A copy with some fields changed; the algorithm's settings may be given by name too.

        Changing ``algo`` starts from the new algorithm's defaults."""
        own = {f.name for f in dataclasses.fields(self)}
        unknown = set(changes) - own - set(SETTING_OWNER)
        if unknown:
            valid = sorted(own | set(SETTING_OWNER))
            raise ValueError(f"unknown config fields {sorted(unknown)}; valid: {valid}")
        algo = changes.get("algo", self.algo)
        algo_config = changes.get("algo_config")
        if algo_config is None:
            algo_config = self.algo_config if algo == self.algo else None
        settings = {k: v for k, v in changes.items() if k not in own}
        foreign = sorted(k for k in settings if SETTING_OWNER[k] != algo)
        if foreign:
            owners = ", ".join(f"{k} ({SETTING_OWNER[k]})" for k in foreign)
            raise ValueError(f"settings of another algorithm: {owners}; this config's algo is {algo!r}")
        if algo in ALGORITHMS:
            algo_config = (algo_config if algo_config is not None else get_algorithm(algo).Config()).replace(**settings)
        fields = {k: v for k, v in changes.items() if k in own and k != "algo_config"}
        return dataclasses.replace(self, **fields, algo_config=algo_config)

    def to_dict(self) -> dict[str, Any]:
        """The flat form: every field, and the algorithm's settings in place of ``algo_config``."""
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "algo_config"}
        d.update({f.name: getattr(self.algo_config, f.name) for f in dataclasses.fields(self.algo_config)})
        return d

    @classmethod
    def create(cls, **settings: Any) -> TrainConfig:
        """A config from any fields and the algorithm's settings by name (as rejax's ``create``):
        ``TrainConfig.create(algo="ppo", lr=1e-3)``."""
        return cls().replace(**settings)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TrainConfig:
        """From the flat form. Settings of another algorithm are accepted only at their defaults (so
        config files written before each algorithm owned its config still load); old PPO names
        (``ppo_lr``, ...) and old values (``RENAMED_VALUES``) are read as the new ones."""
        d = {RENAMED.get(k, k): v for k, v in d.items()}
        d = {k: RENAMED_VALUES.get(k, {}).get(v, v) if isinstance(v, str) else v for k, v in d.items()}
        algo = d.get("algo", cls.algo)
        if algo in ALGORITHMS:
            for k in [k for k in d if k in SETTING_OWNER and SETTING_OWNER[k] != algo]:
                other = ALGORITHMS[SETTING_OWNER[k]].Config()
                if d[k] == getattr(other, k):
                    del d[k]
        for key in ("Q", "hidden", "features"):
            if isinstance(d.get(key), list):
                d[key] = tuple(d[key])
        return cls().replace(**d)

    @classmethod
    def from_json(cls, path) -> TrainConfig:
        with open(path) as f:
            return cls.from_dict(json.load(f))


PRESETS: dict[str, dict[str, Any]] = {
    # The paper: 1024 env-steps per update from one environment, its agent's action parametrisation.
    "paper": {"num_envs": 1, "timesteps_per_batch": 1024, "policy_head": "paper"},
    # Thousands of envs (beyond the paper): 2048 x 16 = 32768 env-steps per update, 32 times the
    # paper's. Minibatches grow with the batch, and the value function / PPO take fewer epochs
    # (3 and 4), since each epoch already sees 32 times the data: an update is ~24 optimiser steps.
    # Each algorithm's settings are listed under its name.
    "large-batch": {
        "num_envs": 2048,
        "timesteps_per_batch": 32768,
        "trpo": {"vf_minibatch": 4096, "vf_iters": 3},
        "ppo": {"minibatch": 4096, "epochs": 4},
    },
    # For a sparse, distant reward such as Mountain Car's (beyond the paper): Table 3 with four
    # changes, each measured (docs/reproduction.md, "Mountain Car"). The networks read each
    # observation component scaled from its bounds to [-1, 1]: Mountain Car's velocity (|v| <= 0.07)
    # otherwise reaches a network initialised for unit inputs ~15 times weaker than its position,
    # and most seeds never learn to pump. A longer horizon, gamma 0.999 and GAE lambda 0.99 (Table 3:
    # 0.98, 0.9): the goal's reward is ~100 steps away, and Scenarios A and B charge every step
    # before it. And more entropy, 0.03 (Table 3: 0.01118), so fewer seeds stop pushing before they
    # have found the goal.
    "sparse-reward": {"input_scaling": "bounds", "gamma": 0.999, "lam": 0.99, "entcoeff": 0.03},
    # ``sparse-reward`` with two more changes, each measured on 32 seeds x 2 seed sets per Mountain Car
    # cell (docs/reproduction.md, "Mountain Car"): twice its entropy, 0.06, since a seed that fails
    # there has never reached the goal while its action's std shrank (the action cost pulls it down);
    # and kappa ramped from 0 over the first 100k env-steps (``kappa_warmup``), since a B seed that
    # fails learned to skip before it learned to pump, and then never sees the velocity it must
    # pump with. In the original task (kappa 0) the warmup changes nothing.
    "sparse-reward-warmup": {
        "input_scaling": "bounds",
        "gamma": 0.999,
        "lam": 0.99,
        "entcoeff": 0.06,
        "kappa_warmup": 100_000,
    },
    # The paper's settings (Table 3) with one change, measured on 32 seeds x 3 seed sets per Mountain
    # Car cell (docs/reproduction.md, "Mountain Car"): the control's Gaussian noise is AR(1) in time,
    # each step's draw 0.95 times the last plus fresh noise (``exploration="ar1"``; every step's
    # marginal, and so every log-prob, is white noise's). A seed that fails with white noise never
    # reaches the goal while its pushes, drawn afresh each step, cancel out; noise that keeps pushing
    # one way for ~20 steps pumps the car by chance. The decision's draws stay white.
    "ar1-exploration": {"exploration": "ar1", "ar1_rho": 0.95, "ar1_parts": "control"},
    # An agent that knows how old its reading is, for Scenario B (beyond the paper; issue 11,
    # docs/reproduction.md, "CartPole A and B"): the memory features age, fresh/held flag and the
    # previous action, no entropy term and a longer horizon, gamma 0.999 (Table 3: 0.01118, 0.99),
    # since a skip's cost is paid now and the pole it drops falls tens of steps later. On CartPole B
    # it passes the paper's 472 on every seed, with a third of the paper agent's samples or fewer.
    "memory": {"features": ("age", "flag", "last-action"), "entcoeff": 0.0, "gamma": 0.999},
    # An agent that filters its noisy readings, for Scenario A (beyond the paper; issue 11): shown
    # an extended Kalman filter's estimate on the env's known dynamics, each reading weighed by its
    # noise level, instead of the last reading alone. Table 3 otherwise.
    "kalman-fill": {"fill": "kalman"},
}


def apply_preset(config: TrainConfig, name: str) -> TrainConfig:
    """``config`` with the preset ``name`` (and that preset's settings for its algorithm)."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; valid: {', '.join(PRESETS)}")
    preset = PRESETS[name]
    common = {k: v for k, v in preset.items() if k not in ALGORITHMS}
    return config.replace(**common, **preset.get(config.algo, {}))


@struct.dataclass
class Hyper:
    """The traced coefficients of a run; vmap over any of them to train a grid in one call."""

    gamma: jnp.ndarray
    lam: jnp.ndarray
    algo: Any  # the algorithm's Config with its traced settings as arrays
    env_params: Any  # the wrapped env's ObsParams: kappa, Q, ...


def hyper_from_config(config: TrainConfig, env_params) -> Hyper:
    return Hyper(
        gamma=jnp.asarray(config.gamma, jnp.float32),
        lam=jnp.asarray(config.lam, jnp.float32),
        algo=traced(config.algo_config),
        env_params=env_params,
    )


__all__ = ["ALGOS", "PRESETS", "Hyper", "TrainConfig", "apply_preset", "hyper_from_config"]
