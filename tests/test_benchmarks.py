"""Smoke run of the benchmark entry point (``python -m benchmarks --quick``) with the comparison
packages absent: it must say so, run obsjax's side, and write its JSON, markdown and plots."""

from __future__ import annotations

import functools
import json
import sys

import pytest

from benchmarks import run as bench

pytestmark = pytest.mark.slow  # end-to-end: trains and runs entry points


def test_benchmarks_quick_without_comparison_packages(tmp_path, monkeypatch, capsys):
    for name in ("torch", "stable_baselines3", "sb3_contrib", "gymnasium"):
        monkeypatch.setitem(sys.modules, name, None)  # `import name` now raises ImportError
    assert bench.main(["--quick", "--out", str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    assert "gymnasium is not installed" in printed
    assert "comparison packages missing: torch, stable_baselines3, sb3_contrib, gymnasium" in printed
    results = json.loads((tmp_path / "benchmarks.json").read_text())
    assert results["quick"] and results["stepping"]["gymnasium"] == {}
    rows = results["training"]["rows"]
    assert [(r["algo"], r["baseline"]) for r in rows] == [("trpo", None), ("ppo", None)]
    assert all(r["obsjax"]["env_steps_per_s"] > 0 and r["obsjax"]["compile_s"] > 0 for r in rows)
    assert results["limit"]["matmul_gflops"]["16384x64@64x64"] > 0
    assert all(0 < r["fraction"] for r in results["limit"]["rows"])
    assert results["goals"] == []  # nothing to compare against
    md = (tmp_path / "benchmarks.md").read_text()
    assert "### 1. Stepping (measured " in md and "### 5. Distance from the machine's limit" in md and "n/a" in md
    for name in ("stepping.png", "learning_curves.png"):
        assert (tmp_path / "figures" / name).stat().st_size > 5_000


def test_stepping_flags_are_checked_before_anything_runs(tmp_path, capsys):
    for bad in (["--sizes", "0"], ["--envs", "Acrobot-v1"]):
        with pytest.raises(SystemExit):
            bench.main(["--sections", "stepping", "--out", str(tmp_path), *bad])
    assert "--sizes must be positive" in capsys.readouterr().err and not any(tmp_path.iterdir())


@pytest.mark.parametrize("n", [2, 4, 3, 10, 70_000])
def test_random_actions_are_uniform(n):
    """The random policy's integers (packed log2(n) bits each, multiply-shift for other n, randint past
    2^16) are uniform on [0, n)."""
    import jax
    import numpy as np
    from scipy import stats

    from benchmarks.random_policy import uniform_ints

    draws = np.asarray(uniform_ints(jax.random.PRNGKey(0), (5000, 3), n))
    assert draws.shape == (5000, 3) and draws.min() >= 0 and draws.max() <= n - 1
    if n > 1000:  # too many values to see each: the mean and spread of a uniform on [0, n)
        assert abs(draws.mean() / (n - 1) - 0.5) < 0.01 and abs(draws.std() / n - 12**-0.5) < 0.01
        return
    assert draws.min() == 0 and draws.max() == n - 1
    counts = np.bincount(draws.ravel(), minlength=n)
    assert stats.chisquare(counts).pvalue > 1e-3
    flat = draws.ravel()
    assert abs(np.corrcoef(flat[:-1], flat[1:])[0, 1]) < 0.05  # neighbours in a word are independent


def test_the_memory_goals_say_which_periodic_points_a_learned_family_does_not_beat():
    from benchmarks.memory import goals

    def point(family, ret, frac, kappa=0.0, schedule=None):
        return {"family": family, "kappa": kappa, "schedule": schedule, "task_return_mean": ret,
                "observation_fraction": frac}  # fmt: skip

    clock = [point("periodic+age", 499.0, 0.5, schedule=2), point("periodic+age", 490.0, 0.25, schedule=4)]
    learned = [
        point("learned+age", 499.5, 0.45, 0.0),
        point("learned+age", 485.0, 0.14, 0.01),
        point("learned+age", 487.0, 0.14, 0.01),
    ]  # fmt: skip (one setting, two seeds: mean 486)
    lines = goals(clock + learned, "CartPole-v1")
    assert "- >= 480 at <= 15%: learned+age best 486.0 at 14.0% (kappa 0.01): met" in lines
    # the clock point not beaten, with the learned point nearest to beating it and the gap in standard
    # errors of the difference (the clock's one seed has none; the learned pair's mean has 1.0)
    assert (
        "- learned+age beats periodic+age at every fraction: 1 of 2: missed (not beaten: k = 4 (490.0 at 25.0%; "
        "best learned at or below it 486.0 at 14.0% (kappa 0.01), 4.0 behind: 4.0 standard errors))"
    ) in lines
    learned.append(point("learned+age", 491.0, 0.2, 0.005))
    assert any(x.endswith("at every fraction: 2 of 2: met") for x in goals(clock + learned, "CartPole-v1"))


def test_a_clock_priors_family_is_checked_against_the_clock_of_its_memory_alone_and_together():
    from benchmarks.memory import goals

    def point(family, ret, frac, kappa=0.0, schedule=None):
        return {"family": family, "kappa": kappa, "schedule": schedule, "task_return_mean": ret,
                "observation_fraction": frac}  # fmt: skip

    clock = [point("periodic+age", 499.0, 0.5, schedule=2), point("periodic+age", 490.0, 0.25, schedule=4)]
    plain = [point("learned+age", 499.5, 0.45, 1.0)]
    prior = [point("learned+age+clock-prior4", 491.0, 0.25, 2.0)]
    lines = goals(clock + plain + prior, "CartPole-v1")
    assert any(x.startswith("- learned+age beats periodic+age at every fraction: 1 of 2: missed") for x in lines)
    assert any(
        x.startswith("- learned+age+clock-prior4 beats periodic+age at every fraction: 1 of 2: missed") for x in lines
    )
    assert (
        "- every learned family with this memory (learned+age, learned+age+clock-prior4) together beats "
        "periodic+age at every fraction: 2 of 2: met"
    ) in lines


def test_two_train_runs_of_one_kappa_are_two_settings_not_averaged():
    """Train runs' points each name their run: two runs of one family and kappa (another warmup,
    say) are checked apart, where averaged together they would not beat the clock."""
    from benchmarks.memory import goals

    def point(run, family, ret, frac, kappa=16.0, schedule=None):
        return {"run": run, "family": family, "kappa": kappa, "schedule": schedule, "task_return_mean": ret,
                "observation_fraction": frac}  # fmt: skip

    points = [
        point("clock", "periodic+age", 480.0, 0.05, 0.0, 20),
        point("ramped", "learned+age", 490.0, 0.045),
        point("ramped", "learned+age", 492.0, 0.045),
        point("unramped", "learned+age", 100.0, 0.04),
        point("unramped", "learned+age", 120.0, 0.04),
    ]
    assert any(x.endswith("at every fraction: 1 of 1: met") for x in goals(points, "CartPole-v1"))
    points[1]["task_return_mean"] = 450.0  # the ramped run's mean 471 is now short: the margin names the run
    missed = next(x for x in goals(points, "CartPole-v1") if "at every fraction" in x)
    assert "best learned at or below it 471.0 at 4.5% (kappa 16, ramped), 9.0 behind: 0.4 standard errors" in missed


def test_the_clocked_decision_samples_every_kth_step_and_keeps_the_policys_control(tmp_path):
    """``memory.py clocked``: the learned policy's control with a clock's decision, read off the age
    feature, takes a sample exactly every k-th step; the control's distribution is the policy's
    own. Runs it cannot clock are refused, naming why, before a checkpoint is read."""
    import jax
    import numpy as np

    from benchmarks.memory import clocked, clocked_actor, main
    from obsjax import train as train_cli
    from obsjax.agents import TrainConfig
    from obsjax.experiment import build_trainer

    config = TrainConfig(env="CartPole-v1", scenario="B", features=("age", "flag", "last-action"), age_max=8)
    trainer = build_trainer(config.validate())
    env, policy = trainer.env, trainer.policy
    actor = trainer.init(jax.random.PRNGKey(0)).params["actor"]
    age = list(env.obs_names).index("age_x")
    shim = policy._replace(actor=clocked_actor(policy.actor, age, 8, 3))
    obs = jax.random.uniform(jax.random.PRNGKey(2), (64, len(env.obs_names)))
    (_, (own, _)), (_, (control, decision)) = policy.actor(actor, (), obs), shim.actor(actor, (), obs)
    np.testing.assert_array_equal(own, control)
    take = np.round(np.asarray(obs[:, age]) * 8) >= 2
    np.testing.assert_array_equal(np.argmax(np.asarray(decision), axis=-1), np.where(take, 0, 1))  # 1 = skip
    # a trained run, through the command: its own timing beside the clock's, each seed's point kept
    run, table = tmp_path / "run", tmp_path / "clocked.md"
    argv = ["--env", "CartPole-v1", "--scenario", "B", "--features", "age", "--age-max", "8", "--num-envs", "4",
            "--timesteps-per-batch", "64", "--vf-minibatch", "32", "--total-timesteps", "64", "--eval-episodes",
            "4", "--seeds", "2", "--out", str(run)]  # fmt: skip
    assert train_cli.main(argv) == 0
    assert main(["clocked", str(run), "--every", "3", "--episodes", "4", "--out", str(table)]) == 0
    rows = table.read_text().splitlines()
    assert rows[2].startswith("| run | its own | ") and rows[3].startswith("| run | a clock every 3 steps | ")
    assert "| 3 / 3 / 3 |" in rows[3]
    points = json.loads(table.with_suffix(".json").read_text())
    assert [(p["every"], p["seed"]) for p in points] == [(None, 0), (None, 1), (3, 0), (3, 1)]
    assert all(p["gap_percentiles"] == [3.0] * 5 for p in points[2:])  # every gap, shortest to longest
    refusals = [({"scenario": "A"}, "needs a Scenario B run"), ({}, r"--every must be in 1\.\.8 .*got \[9\]")]
    for i, (settings, message) in enumerate(refusals):
        folder = tmp_path / f"refused{i}"  # a config and no checkpoint: refused before one is looked for
        folder.mkdir()
        (folder / "config.json").write_text(json.dumps(config.replace(**settings).validate().to_dict()))
        with pytest.raises(SystemExit, match=message):
            clocked(folder, [3, 9], 10)


def _finished_run(root, name, returns_at, **settings):
    """A finished train run's folder as ``memory.py goals`` reads it: its config (CartPole with the
    age feature, ``settings`` on top) and an eval.json of one (return, fraction) per seed."""
    from obsjax.agents import TrainConfig

    folder = root / name
    folder.mkdir()
    config = TrainConfig(env="CartPole-v1", features=("age",), **settings).validate()
    (folder / "config.json").write_text(json.dumps(config.to_dict()))
    seeds = [{"task_return_mean": r, "observation_fraction": f} for r, f in returns_at]
    (folder / "eval.json").write_text(json.dumps({"seeds": seeds}))
    return folder


def test_the_memory_goals_take_the_sensors_trigger_as_a_schedule_and_refuse_other_scenarios(tmp_path):
    """A send-on-delta run is a fixed schedule's family (its delta in the k column, not checked as
    the clock); an A run is refused, naming the scenarios the goals take."""
    from benchmarks.memory import check_runs

    run = functools.partial(_finished_run, tmp_path)
    learned = run("learned", [(500.0, 0.045), (498.0, 0.047)], scenario="B", kappa=16.0)
    trigger = run("trigger", [(440.0, 0.060), (446.0, 0.070)], scenario="send-on-delta", kappa=0.0, schedule=2.0)
    check_runs([learned, trigger], tmp_path / "goals.md")
    written = (tmp_path / "goals.md").read_text()
    assert "| trigger | send-on-delta+age | - | 2 | 443.0 +- 3.0 | 6.50% |" in written
    assert "beats periodic" not in written  # no clock among the runs
    with pytest.raises(SystemExit, match="the goals of runs take B, timer, periodic and send-on-delta ones"):
        check_runs([run("a", [(480.0, 1.0)], scenario="A", kappa=0.2)])


def test_the_memory_goals_of_train_runs_name_each_run_by_its_family(tmp_path, capsys):
    """``goals RUN RUN ...``: each finished train run's seeds are points of the family the sweep
    would name (B: learned, periodic: its clock, each with the run's memory), checked as a sweep is."""
    from benchmarks.memory import check_runs, main

    run = functools.partial(_finished_run, tmp_path)

    learned = run("learned", [(500.0, 0.045), (498.0, 0.047)], scenario="B", kappa=16.0)
    clock = run("clock", [(452.0, 0.048), (144.0, 0.046)], scenario="periodic", kappa=0.0, schedule=21)
    beaten = run("clock_low", [(300.0, 0.040), (320.0, 0.040)], scenario="periodic", kappa=0.0, schedule=25)
    import matplotlib.axes

    labels: list[str] = []
    annotate = matplotlib.axes.Axes.annotate
    with pytest.MonkeyPatch.context() as patch:  # the clock's points labelled by their period
        patch.setattr(
            matplotlib.axes.Axes,
            "annotate",
            lambda ax, text, *a, **k: labels.append(text) or annotate(ax, text, *a, **k),
        )
        check_runs([learned, clock, beaten], tmp_path / "goals.md")
    assert sorted(labels) == ["16", "k=21", "k=25"], labels  # the learned point by its kappa
    written = (tmp_path / "goals.md").read_text()
    assert written == capsys.readouterr().out
    assert "| learned | learned+age | 16 | - | 499.0 +- 1.0 | 4.60% | 500.0 at 4.50%, 498.0 at 4.70% |" in written
    assert "| clock | periodic+age | - | 21 | 298.0 +- 154.0 | 4.70% |" in written
    assert (
        "beats periodic+age at every fraction: 1 of 2: missed (not beaten: k = 25 (310.0 at 4.0%; no learned point "
        "at or below its fraction))"
    ) in written
    assert "![the runs on the frontier](goals.png)" in written and (tmp_path / "goals.png").stat().st_size > 10_000
    # the points written beside the table stand in for run folders that are gone, beside new runs
    later = run("later", [(499.0, 0.039), (497.0, 0.038)], scenario="B", kappa=20.0)
    check_runs([tmp_path / "goals.json", later], tmp_path / "again.md")
    again = (tmp_path / "again.md").read_text()
    assert again.startswith("CartPole-v1, 4 runs:") and written.split("\n")[4] in again
    assert "| later | learned+age | 20 | - | 498.0 +- 1.0 | 3.85% |" in again and "2 of 2: met" in again
    with pytest.raises(SystemExit, match="clock given twice"):
        check_runs([tmp_path / "goals.json", clock])
    (tmp_path / "other.json").write_text(json.dumps({"seeds": []}))
    with pytest.raises(SystemExit, match="not the points of an earlier goals table"):
        check_runs([tmp_path / "other.json"])
    with pytest.raises(SystemExit, match="a A run"):
        check_runs([run("a", [(400.0, 1.0)], scenario="A")])
    assert main(["goals", str(learned), str(clock)]) == 0  # the command line: runs, not a sweep's folder
    assert "1 of 1: met" in capsys.readouterr().out


def test_pooled_runs_of_one_setting_are_one_mean_over_both_seed_sets(tmp_path, capsys):
    """``goals --pool``: runs that differ only in their seed set (``--seed``) are one setting, its
    mean and standard error over every seed; another kappa stays apart, and the same seed set twice
    is refused."""
    from benchmarks.memory import check_runs, main

    run = functools.partial(_finished_run, tmp_path)

    first = run("k16", [(500.0, 0.040), (498.0, 0.040)], scenario="B", kappa=16.0)
    second = run("k16_seed1", [(470.0, 0.040), (480.0, 0.040)], scenario="B", kappa=16.0, seed=1, chunk_updates=5)
    other = run("k20", [(300.0, 0.030), (310.0, 0.030)], scenario="B", kappa=20.0, seed=1)
    clock = run("clock", [(490.0, 0.040), (492.0, 0.040)], scenario="periodic", kappa=0.0, schedule=25)
    check_runs([first, second, other, clock])  # apart: the first seed set alone beats the clock
    apart = capsys.readouterr().out
    assert "CartPole-v1, 4 runs:" in apart and "1 of 1: met" in apart
    check_runs([first, second, other, clock], tmp_path / "pooled.md", pool=True)
    pooled = (tmp_path / "pooled.md").read_text()
    assert pooled.startswith("CartPole-v1, 3 runs:")
    row = "| k16 + k16_seed1 | learned+age | 16 | - | 487.0 +- 12.5 | 4.00% | 500.0 at 4.00%, 498.0 at 4.00%, 470.0"
    assert row in pooled
    assert "| k20 | learned+age | 20 | - |" in pooled
    # the four seeds' mean 487.0 (standard error 7.2) against the clock's 491.0 (1.0)
    assert "below it 487.0 at 4.0% (kappa 16, k16 + k16_seed1), 4.0 behind: 0.5 standard errors" in pooled
    # the pooled table's points, taken back, pool with a third seed set of the same setting
    third = run("k16_seed2", [(499.0, 0.040), (499.0, 0.040)], scenario="B", kappa=16.0, seed=2)
    check_runs([tmp_path / "pooled.json", third], pool=True)
    assert "| k16 + k16_seed1 + k16_seed2 | learned+age | 16 |" in capsys.readouterr().out
    again = run("k16_again", [(499.0, 0.040)], scenario="B", kappa=16.0, seed=1)
    with pytest.raises(SystemExit, match="runs k16_seed1 and k16_again have the same settings and the same seed set"):
        check_runs([first, second, again], pool=True)
    assert main(["goals", str(first), str(second), str(clock), "--pool"]) == 0
    assert "| k16 + k16_seed1 |" in capsys.readouterr().out
    (tmp_path / "sweep").mkdir()
    (tmp_path / "sweep" / "sweep.json").write_text("{}")
    with pytest.raises(SystemExit):
        main(["goals", str(tmp_path / "sweep"), "--pool"])
    assert "--pool is for train runs" in capsys.readouterr().err


def test_the_scenario_a_goal_needs_the_return_at_a_higher_mean_beta_than_the_papers_agent():
    from benchmarks.memory import goals_a

    def point(family, ret, betas, kappa):
        return {"family": family, "kappa": kappa, "task_return_mean": ret, "mean_beta_all": sum(betas) / len(betas)}

    paper = [point("learned", -164.0, [0.2, 0.3], 0.25), point("learned", -184.0, [0.4, 0.46], 1.0)]
    filtered = [point("learned+kalman", -150.0, [0.7, 0.8], 0.5), point("learned+kalman", -162.0, [0.9, 0.95], 1.0)]
    (line,) = goals_a(paper + filtered, "Pendulum-v0")
    assert line.endswith("learned+kalman -150.0 at mean beta 0.750 (kappa 0.5): met"), line
    assert "the paper's agent's highest (0.430, kappa 1)" in line
    (line,) = goals_a(paper + [point("learned+kalman", -150.0, [0.4, 0.42], 0.5)], "Pendulum-v0")
    assert line.endswith(": missed"), line  # cheaper than the paper's agent's 0.43? no: 0.41
    (line,) = goals_a(paper + filtered[1:], "Pendulum-v0")
    assert line.endswith("learned+kalman best -162.0 at mean beta 0.925: missed"), line


def test_the_random_rollout_keeps_the_observations_and_rewards_it_makes():
    """The stepping workload returns what the agent saw and its shaped reward on the last step, so
    the compiler cannot drop the work that makes them (it did: Scenario A's noise was dead code)."""
    import jax
    import numpy as np

    import obsjax
    from benchmarks.random_policy import make_random_rollout

    def last(Q, kappa):
        env, params = obsjax.make("MountainCarContinuous-v0", "A", Q=Q, kappa=kappa)
        return make_random_rollout(env, params, 64, 3, "batched")(jax.random.PRNGKey(0))

    exact, noisy, charged = last((0.0, 0.0), 0.0), last((0.5, 0.05), 0.0), last((0.5, 0.05), 5.0)
    assert np.isfinite(float(exact.last_obs_mean)) and float(exact.last_obs_mean) != float(noisy.last_obs_mean)
    assert float(charged.last_shaped_reward_mean) > float(noisy.last_shaped_reward_mean)  # A's bonus for noise


@pytest.mark.parametrize("mode", ["none", "A", "levels", "component-skip", "timer"])
def test_the_random_rollout_steps_every_observation_mode_of_cartpole(mode):
    """The stepping benchmark's workload runs every mode it times, batched (the quick run above
    covers the unwrapped env and B): the random actions drawn for each decision space, an empty
    one too, and a task return from the episodes that ended."""
    import jax
    import numpy as np

    import obsjax
    from benchmarks.random_policy import make_random_rollout

    env, params = obsjax.make("CartPole-v1", mode)
    stats = make_random_rollout(env, params, 64, 40, "batched")(jax.random.PRNGKey(0))
    assert int(stats.steps) == 64 * 40 and int(stats.episodes) > 0
    assert 0.0 < float(stats.sampled_fraction) <= 1.0 and np.isfinite(float(stats.last_obs_mean))


def test_the_ppo_profiles_products_are_the_networks_layers_in_order_counted_by_hand():
    """``benchmarks/ppo_profile.py``: the products it runs alone are the actor's and the critic's
    layers, in the order they apply, with backpropagation's products (none to the observations),
    and its FLOPs those of a hand-worked case."""
    import jax

    from benchmarks.ppo_profile import network_shapes, products_alone
    from obsjax.agents import TrainConfig
    from obsjax.experiment import build_trainer

    trainer = build_trainer(TrainConfig.create(env="CartPole-v1", scenario="none", algo="ppo"))
    params = jax.eval_shape(jax.vmap(trainer.policy.init), jax.random.split(jax.random.PRNGKey(0), 3))
    networks = network_shapes(params)
    assert networks == [[(4, 64), (64, 64), (64, 2)], [(4, 64), (64, 64), (64, 1)]]  # actor, critic

    run, flops = products_alone(networks[:1], seeds=2, rows=8, steps=3)
    # 2 seeds x 8 rows x 3 steps x 2 FLOPs a multiply-add: 3 products of each layer, but the first
    # layer's to its input
    assert flops == 2 * 3 * 2 * 8 * (3 * (4 * 64 + 64 * 64 + 64 * 2) - 4 * 64) == 1_265_664
    hlo = jax.jit(run).lower(jax.random.PRNGKey(0)).as_text()
    assert hlo.count("stablehlo.dot_general") == 3 * 3 - 1


def test_the_random_words_benchmarks_jax_random_side_has_every_function_the_stepping_calls():
    """``benchmarks/random_words.py`` swaps ``random_bits`` for ``jax.random`` in the batched stepping
    and the random policy: its stand-in must offer every ``random_bits`` function they call (it lacked
    ``packed_uniform`` once, and the benchmark failed on its first draw), with the shapes they ask."""
    import pathlib
    import re

    import jax

    from benchmarks import random_words

    root = pathlib.Path(__file__).resolve().parent.parent
    called = set()
    for path in ("obsjax/envs/batched.py", "benchmarks/random_policy.py"):
        called |= set(re.findall(r"random_bits\.(\w+)\(", (root / path).read_text()))
    assert called and called <= set(vars(random_words.JAX_RANDOM)), called - set(vars(random_words.JAX_RANDOM))
    key = jax.random.PRNGKey(0)
    assert random_words.JAX_RANDOM.packed_uniform(key, (3, 5), -1.0, 1.0).shape == (3, 5)
    assert random_words.JAX_RANDOM.packed_uniform(key, (5, 3), axis=-1).shape == (5, 3)


def test_table1_reference_evaluates_a_fixed_share_of_episodes_by_their_task_return():
    """The sb3 side's evaluation (``benchmarks/table1_reference.py``) with a stand-in for a model:
    a fixed action. Every env plays its share of the episodes, beta is the one applied, and the
    task return is the env's, apart from the shaping (Pendulum A: + kappa_A x mean beta a step)."""
    import numpy as np

    from benchmarks.table1_reference import sb3_evaluate

    class Fixed:
        def predict(self, obs, deterministic=False):
            return np.tile(np.float32([0.5, 0.25, 0.75]), (len(obs), 1)), None  # torque, beta per sensor

    row = sb3_evaluate(Fixed(), "Pendulum-v0", "A", 7, "stochastic", seed=0, num_envs=3)
    assert row["episodes"] == 7  # shares 3, 2, 2: not a whole number of rounds
    assert row["mean_beta"] == pytest.approx({"theta": 0.25, "theta_dot": 0.75})  # by sensor, as obsjax names them
    assert row["shaped_return_mean"] - row["task_return_mean"] == pytest.approx(200 * 1.0 * 0.5, rel=1e-4)
    assert -1700 < row["task_return_mean"] < -100  # a pendulum pushed one way, not balanced


def test_versus_rejax_rounds_give_each_sides_fastest_run_and_each_rounds_own_ratio():
    """``benchmarks/versus_rejax.py`` times the sides in rounds: each side's env-steps/s comes from
    its fastest run of any round, and a round's ratio (obsjax over rejax) from the two runs of that
    round alone, so a round where the host was slow for one side shows in that round only."""
    from benchmarks.versus_rejax import markdown, merge_rounds, round_ratios

    steps = 1000
    rejax = [
        {"devices": 1, "1": {"compile_s": 5.0, "runs_s": [2.0], "final_return": 10.0},
         "16": {"compile_s": 6.0, "runs_s": [20.0], "final_return": 11.0}},
        {"devices": 1, "1": {"compile_s": 5.5, "runs_s": [1.0], "final_return": 10.0},
         "16": {"compile_s": 6.5, "runs_s": [40.0], "final_return": 11.0}},
    ]  # fmt: skip
    obsjax = [{"1": [1.0], "16": [10.0]}, {"1": [1.0], "16": [10.0]}]
    merged = merge_rounds(rejax, steps)
    assert merged["1"]["env_steps_per_s"] == 1000 / 1.0 and merged["16"]["env_steps_per_s"] == 16 * 1000 / 20.0
    assert merged["1"]["runs_s"] == [2.0, 1.0] and merged["1"]["compile_s"] == 5.0 and merged["devices"] == 1
    assert round_ratios(obsjax, rejax) == {"1": [2.0, 1.0], "16": [2.0, 4.0]}
    side = {n: {"compile_s": 1.0, "env_steps_per_s": int(n) * steps / 1.0 if n == "1" else 16 * steps / 10.0,
                "final_return": 0.0} for n in ("1", "16")}  # fmt: skip
    row = {"env": "CartPole-v1", "rejax": merged, "obsjax": side, "round_ratios": round_ratios(obsjax, rejax)}
    table = markdown({"seeds": 16, "settings": {}, "steps": steps, "machine": "m", "rows": [row]})
    assert "| CartPole-v1 | obsjax / rejax | | 1.00x (rounds 2.00, 1.00) | 2.00x (rounds 2.00, 4.00) | | |" in table
