"""A run that starts from another run's networks (``--init-from``), its decision held or not (``--freeze-decision``)."""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from obsjax import runs
from obsjax import sweep as sweep_cli
from obsjax import train as cli
from obsjax.agents.acting import policy_actor
from obsjax.agents.policy import frozen_decision
from obsjax.experiment import build_trainer
from tests.test_train_cli import TINY

# the smoke run's settings (tests/test_train_cli.py), so its programs come from the session's compilation cache
SOURCE = [*TINY, "--scenario", "B", "--total-timesteps", "256", "--seeds", "2", "--chunk-updates", "3"]
SOURCE += ["--features", "last-action", "age"]


def _leaves_equal(a, b) -> bool:
    return all(np.array_equal(x, y) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True))


def _obs_dim(trainer) -> int:
    return trainer.env.observation_space(trainer.hyper.env_params).shape[0]


def _untrained_run(folder, **changes):
    """A folder that looks like a run of ``SOURCE``'s settings to the checks, which read only its
    config.json (its checkpoint is not read)."""
    folder.mkdir()
    config = cli.resolve_config(cli.build_parser().parse_args(SOURCE)).replace(**changes)
    (folder / runs.CONFIG).write_text(json.dumps(config.to_dict()))
    (folder / runs.CHECKPOINT).write_bytes(b"not read")
    return folder


def _run_with_other_networks(folder, *args):
    """A run folder of ``SOURCE``'s settings (and ``args``) whose networks are not a fresh run's: its
    fresh state with every parameter changed (a run that trained, as far as starting from it goes),
    saved as ``train`` saves a checkpoint, at update 0."""
    config = cli.resolve_config(cli.build_parser().parse_args([*SOURCE, *args]))
    trainer = build_trainer(config)
    state = runs.initial_states(trainer)
    state = state.replace(params=jax.tree.map(lambda x: 1.5 * x + 0.01, state.params))
    folder.mkdir()
    runs.write_config(folder, config, trainer)
    runs.save_checkpoint(folder / runs.CHECKPOINT, state, runs.checkpoint_meta(config, 0))
    return folder


def _started_from(source, out, capsys, *flags):
    """Train ``SOURCE``'s settings into ``out`` from the run ``source`` (with ``flags``): the source
    and the trained run (each ``load_run``'s triple), a fresh state of the run's, and the state it
    started from."""
    assert cli.main([*SOURCE, "--init-from", str(source), *flags, "--out", str(out)]) == 0
    assert f"started from the networks of {source}" in capsys.readouterr().out
    config, trainer, state = runs.load_run(out)
    fresh_state = runs.initial_states(trainer)
    return runs.load_run(source), (config, trainer, state), fresh_state, runs.warm_started(fresh_state, config)


@pytest.mark.slow
def test_a_run_started_from_another_keeps_its_decision_held_and_trains_its_control(tmp_path, capsys):
    source = _run_with_other_networks(tmp_path / "source")
    (_, src_trainer, src_state), (config, trainer, state), fresh_state, start = _started_from(
        source, tmp_path / "held", capsys, "--freeze-decision", "mode"
    )
    # it started from the source's networks, the actor as both copies, and the budget counted from 0
    assert _leaves_equal(start.params["actor"]["live"], src_state.params["actor"])
    assert _leaves_equal(start.params["actor"]["decision"], src_state.params["actor"])
    assert _leaves_equal(start.params["critic"], src_state.params["critic"])
    assert int(np.asarray(state.update)[0]) == config.num_updates  # its own budget, counted from 0
    # trained: the control's copy and the critic moved, the decision's copy is the source's to the bit
    assert not _leaves_equal(state.params["actor"]["live"], src_state.params["actor"])
    assert not _leaves_equal(state.params["critic"], src_state.params["critic"])
    assert _leaves_equal(state.params["actor"]["decision"], src_state.params["actor"])
    # so the run's decision is the source's on any observation, and its control is not
    obs = jax.random.normal(jax.random.PRNGKey(3), (2, 16, _obs_dim(trainer)))
    held = jax.vmap(lambda p, o: trainer.policy.actor(p, (), o)[1])(state.params["actor"], obs)
    learned = jax.vmap(lambda p, o: src_trainer.policy.actor(p, (), o)[1])(src_state.params["actor"], obs)
    assert _leaves_equal(held[1], learned[1]) and not _leaves_equal(held[0], learned[0])
    # with init_parts decision only the held copy comes from the source: the control and critic are fresh
    alone = runs.warm_started(fresh_state, config.replace(init_parts="decision"))
    assert _leaves_equal(alone.params["actor"]["decision"], src_state.params["actor"])
    assert _leaves_equal(alone.params["actor"]["live"], fresh_state.params["actor"]["live"])
    assert _leaves_equal(alone.params["critic"], fresh_state.params["critic"])
    assert not _leaves_equal(alone.params["critic"], src_state.params["critic"])
    # and a run held from a fresh start keeps a fresh policy's decision
    fresh = trainer.policy.init(jax.random.PRNGKey(0))
    assert _leaves_equal(fresh["actor"]["live"], fresh["actor"]["decision"])
    # without holding, a run starts from the source's networks as they are
    plain = runs.read_run_config(source).replace(init_from=str(source))
    start = runs.warm_started(runs.initial_states(build_trainer(plain)), plain)
    assert _leaves_equal(start.params, src_state.params)


CLOCK = ["--scenario", "periodic", "--schedule", "5", "--kappa", "0"]


@pytest.mark.slow
def test_a_learned_timing_starts_from_a_clocks_control_and_a_fresh_decision(tmp_path, capsys):
    """``--init-parts control`` from a fixed schedule's run: its networks read one input fewer (no
    previous decision) and write no decision. The run starts with the clock's control and critic, to
    rounding, on any observation (the new input ignored), and a fresh run's decision outputs; then it
    trains, its decision too."""
    source = _run_with_other_networks(tmp_path / "clock", *CLOCK)
    (_, src_trainer, src_state), (config, trainer, state), fresh_state, start = _started_from(
        source, tmp_path / "learned", capsys, "--init-parts", "control"
    )
    assert _obs_dim(trainer) == _obs_dim(src_trainer) + 1  # the previous decision, last
    obs = jax.random.normal(jax.random.PRNGKey(3), (2, 16, _obs_dim(trainer)))

    def outputs(trainer, params, obs):
        actor = jax.vmap(lambda p, o: trainer.policy.actor(p, (), o)[1])(params["actor"], obs)
        return actor, jax.vmap(trainer.policy.critic)(params["critic"], obs)

    (control, decision), value = outputs(trainer, start.params, obs)
    (clock_control, _), clock_value = outputs(src_trainer, src_state.params, obs[..., :-1])
    np.testing.assert_allclose(control, clock_control, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(value, clock_value, rtol=1e-5, atol=1e-6)
    dense = start.params["actor"]["net"]["params"]
    last = max(dense)  # the output layer: the control's columns the clock's, the decision's a fresh run's
    fresh_last = fresh_state.params["actor"]["net"]["params"][last]
    k = src_state.params["actor"]["net"]["params"][last]["kernel"].shape[-1]
    assert _leaves_equal(dense[last]["kernel"][..., k:], fresh_last["kernel"][..., k:])
    assert _leaves_equal(dense[last]["kernel"][..., :k], src_state.params["actor"]["net"]["params"][last]["kernel"])
    assert np.all(np.asarray(dense["Dense_0"]["kernel"][:, -1, :]) == 0)  # the previous decision: ignored
    assert np.asarray(decision).shape[-1] > 0
    # it trained: the decision's outputs moved from where they started
    trained_last = state.params["actor"]["net"]["params"][last]
    assert not _leaves_equal(trained_last["kernel"][..., k:], fresh_last["kernel"][..., k:])
    # a run of a learned scenario starts its control from another scenario's only if that one has no decision
    other = _untrained_run(tmp_path / "levels", scenario="levels")
    with pytest.raises(runs.RunFolderError, match=r"init_parts control takes a run of this scenario or of a fixed"):
        runs.check_init_from(config.replace(init_from=str(other)))
    # and only where every array fits: a wider source is refused by name
    wide = jax.tree.map(lambda x: np.concatenate([x, x], axis=-1), src_state.params)
    with pytest.raises(runs.RunFolderError, match="does not fit in this config's"):
        runs.grown(fresh_state.params, wide, source)


@pytest.mark.parametrize("how", ["sampled", "mode"])
def test_the_held_decision_has_no_gradient_and_is_drawn_as_asked(how):
    """The decision's copy gets a zero gradient from any loss of the distribution (so TRPO's and
    Adam's steps leave it), the control's copy a nonzero one. Held at its mode, every step's
    decision is the mode, in training's stochastic acting too; held as sampled, it is drawn."""
    trainer = build_trainer(runs.TrainConfig.create(scenario="B", features=("age", "last-action")))
    policy = frozen_decision(trainer.policy, how)
    params = jax.jit(policy.init)(jax.random.PRNGKey(1))  # each piece jitted: no eager op compiles alone
    params["actor"]["decision"] = jax.jit(lambda d: jax.tree.map(lambda x: x * 50.0, d))(params["actor"]["decision"])
    obs = jnp.asarray(np.random.default_rng(2).standard_normal((64, _obs_dim(trainer))), jnp.float32)
    act = policy_actor(policy, params["actor"], "stochastic")
    keys = jax.random.split(jax.random.PRNGKey(4), 64)
    _, _, (action, _) = jax.jit(jax.vmap(act, in_axes=(None, 0, 0)))((), obs, keys)
    modes = jax.jit(lambda actor, o: policy.dist.mode(policy.actor(actor, (), o)[1]))(params["actor"], obs)
    same = np.asarray(action[1]) == np.asarray(modes[1])
    assert same.all() if how == "mode" else not same.all()
    assert not np.array_equal(action[0], modes[0])  # the control is drawn in both

    def loss(actor):
        dist = policy.actor(actor, (), obs)[1]
        return jnp.sum(policy.dist.entropy(dist)) + jnp.sum(jax.tree.leaves(dist)[-1] ** 2)

    grad = jax.jit(jax.grad(loss))(params["actor"])
    assert all(np.all(np.asarray(g) == 0) for g in jax.tree.leaves(grad["decision"]))
    assert any(np.any(np.asarray(g) != 0) for g in jax.tree.leaves(grad["live"]))


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--freeze-decision", "yes"], "(choose from 'off', 'sampled', 'mode')"),
        (["--init-from", "NOWHERE"], "not a run folder"),
        (["--init-from", "SOURCE", "--features", "age"], "features ('age', 'last-action') there, ('age',) here"),
        (["--init-from", "SOURCE", "--seeds", "3"], "seeds 2 there, 3 here"),
        (["--freeze-decision", "mode", "--policy", "gru"], "freeze_decision is for the mlp policy"),
        (["--freeze-decision", "sampled", "--exploration", "ar1"], "valid with it: --policy mlp --exploration white"),
        (["--init-from", "SOURCE", "--init-parts", "decision"], "init_parts decision takes a run to start from and a"),
        (["--init-parts", "some"], "(choose from 'all', 'decision', 'control')"),
        (["--init-parts", "control"], "init_parts control takes a run to start from and a decision that learns"),
        (["--init-from", "SOURCE", "--init-parts", "control", "--freeze-decision", "mode"], "freeze_decision off"),
    ],
)
def test_bad_starting_points_are_refused_before_anything_is_written(tmp_path, capsys, extra, message):
    source, out = _untrained_run(tmp_path / "source"), tmp_path / "refused"
    extra = [str(source) if e == "SOURCE" else str(tmp_path / e) if e == "NOWHERE" else e for e in extra]
    with pytest.raises(SystemExit) as raised:
        cli.main([*SOURCE, *extra, "--out", str(out)])
    assert raised.value.code == 2 and message in capsys.readouterr().err
    assert not out.exists()


def test_a_run_cannot_start_from_its_own_folder_nor_thaw_a_held_decision(tmp_path):
    source = _untrained_run(tmp_path / "source")
    config = runs.read_run_config(source)
    runs.check_init_from(config.replace(init_from=str(source)))  # this folder is a good start
    with pytest.raises(runs.RunFolderError, match="this run's own folder"):
        runs.check_init_from(config.replace(init_from=str(source)), source)
    held = _untrained_run(tmp_path / "held", freeze_decision="mode")
    with pytest.raises(runs.RunFolderError, match="start from it with freeze_decision sampled or mode"):
        runs.check_init_from(config.replace(init_from=str(held)))


def test_the_sweep_refuses_the_train_options():
    config = runs.TrainConfig()
    for name in ("init_from", "freeze_decision"):
        with pytest.raises(ValueError, match=f"--set {name}: a python -m obsjax.train option"):
            sweep_cli.parse_settings([f"{name}=x"], config)
