"""The algorithm registry: each algorithm's config declares its settings once (static or traced,
with a range), and the trainer, TrainConfig and the command line read everything from it."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import struct

from obsjax import runs
from obsjax import train as cli
from obsjax.agents import ALGORITHMS, Algorithm, TrainConfig, UpdateStats, make_trainer, register
from obsjax.agents.algorithm import is_traced, setting, traced
from obsjax.agents.registry import SETTING_OWNER, unregister
from obsjax.experiment import build_env
from tests import exact


@pytest.mark.parametrize("name", sorted(ALGORITHMS))
def test_traced_settings_are_leaves_and_static_ones_shape_the_program(name):
    config = ALGORITHMS[name].Config()
    fields = dataclasses.fields(config)
    leaves = jax.tree.leaves(traced(config))
    assert len(leaves) == sum(is_traced(f) for f in fields) > 0
    assert all(leaf.dtype == jnp.float32 for leaf in leaves)
    for f in fields:
        if not is_traced(f):
            assert isinstance(getattr(traced(config), f.name), (int, float, str)), f.name  # stays a Python value


@pytest.mark.parametrize("name", sorted(ALGORITHMS))
def test_flat_form_round_trips_and_names_its_algorithms_settings(name):
    config = TrainConfig.create(algo=name, seeds=3)
    flat = config.to_dict()
    assert "algo_config" not in flat
    assert {f.name for f in dataclasses.fields(ALGORITHMS[name].Config)} <= set(flat)
    assert TrainConfig.from_dict(flat) == config


def test_settings_route_to_the_algorithm_and_foreign_ones_are_refused():
    config = TrainConfig.create(max_kl=1e-3)
    assert config.algo_config.max_kl == 1e-3 and config.max_kl == 1e-3
    ppo = config.replace(algo="ppo", lr=1e-3)
    assert ppo.algo_config == ALGORITHMS["ppo"].Config(lr=1e-3)  # a new algo starts from its defaults
    with pytest.raises(ValueError, match=r"settings of another algorithm: lr \(ppo\)"):
        config.replace(lr=0.1)
    with pytest.raises(ValueError, match="unknown config fields"):
        config.replace(learning_rate=0.1)
    with pytest.raises(AttributeError, match="setting of ppo"):
        _ = config.lr


def test_old_config_files_still_load():
    old = {**TrainConfig().to_dict(), "ppo_lr": 3e-4, "ppo_epochs": 10, "clip_eps": 0.2}  # PPO fields at defaults
    assert TrainConfig.from_dict(old) == TrainConfig()
    assert TrainConfig.from_dict({"algo": "ppo", "ppo_lr": 1e-3}).algo_config.lr == 1e-3
    assert TrainConfig.from_dict({"input_scaling": "none"}).input_scaling == "raw"  # the paper's choice, renamed
    with pytest.raises(ValueError, match="another algorithm"):
        TrainConfig.from_dict({"clip_eps": 0.3})  # a PPO setting changed, in a TRPO config


def test_declared_ranges_are_checked_in_one_place():
    for bad, message in [
        (dict(max_kl=0.0), "max_kl must be > 0"),
        (dict(max_kl=float("nan")), "finite"),
        (dict(cg_iters=0), "cg_iters must be >= 1"),
        (dict(gamma=1.5), "gamma must be <= 1"),
        (dict(algo="ppo", lr=float("inf")), "lr must be finite"),
        (dict(kappa=-1.0), "kappa"),
    ]:
        with pytest.raises(ValueError, match=message):
            TrainConfig.create(**bad).validate()


def test_every_algorithm_setting_is_a_flag_and_a_foreign_flag_is_a_usage_error(capsys):
    parser = cli.build_parser()
    flags = {a.dest for a in parser._actions}
    assert set(SETTING_OWNER) <= flags
    args = parser.parse_args(["--lr", "0.1"])
    with pytest.raises(ValueError, match="--lr: settings of ppo, but --algo is trpo"):
        cli.resolve_config(args)
    assert cli.resolve_config(parser.parse_args(["--algo", "ppo", "--lr", "0.1"])).algo_config.lr == 0.1


# ---------------------------------------------------------------- a new algorithm is one module + one line


@struct.dataclass
class StandStillConfig:
    step_scale: float = setting(0.0, "STANDSTILL: how far parameters move", traced=True, low=0)
    sweeps: int = setting(1, "STANDSTILL: passes per update", low=1)


def _init(params, config):
    return ()


def _update(policy, params, opt_state, batch, key, config):
    params = jax.tree.map(lambda p: p * (1.0 + config.step_scale), params)
    zero = jnp.zeros(())
    return params, opt_state, UpdateStats(zero, zero, jnp.mean(batch.targets**2), jnp.asarray(True))


STANDSTILL = Algorithm("standstill", StandStillConfig, _init, _update)


def test_a_registered_algorithm_trains_and_gets_flags():
    register(STANDSTILL)
    try:
        config = TrainConfig.create(
            algo="standstill", scenario="none", num_envs=2, timesteps_per_batch=32, total_timesteps=64, sweeps=2
        ).validate()
        assert config.to_dict()["sweeps"] == 2
        # code from outside obsjax, which the program cache's key cannot see: never kept there
        assert runs.program_settings(config) is None and runs.program_settings(TrainConfig()) is not None
        env, params = build_env(config)
        trainer = make_trainer(config, env, params)
        state, metrics = exact.jit(trainer.train)(jax.random.PRNGKey(0))  # two programs, agreeing to the bit
        initial = exact.jit(trainer.init)(jax.random.PRNGKey(0))
        for a, b in zip(jax.tree.leaves(state.params), jax.tree.leaves(initial.params)):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))  # step_scale 0: it stood still
        assert metrics.update.tolist() == [1, 2]
        parser = cli.build_parser()
        args = parser.parse_args(["--algo", "standstill", "--sweeps", "3", "--scenario", "none"])
        assert cli.resolve_config(args).algo_config.sweeps == 3
        with pytest.raises(ValueError, match="already declared"):
            register(Algorithm("clash", StandStillConfig, _init, _update))
    finally:
        unregister("standstill")
    assert "standstill" not in ALGORITHMS and "sweeps" not in SETTING_OWNER
