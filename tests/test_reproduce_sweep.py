"""Smoke runs of python -m obsjax.reproduce --quick and python -m obsjax.sweep with tiny budgets,
and the pieces they rest on (the Pareto frontier, the baselines' matched settings)."""

from __future__ import annotations

import json
import shutil
import struct

import numpy as np
import pytest

from obsjax import frontier, reproduce, sweep
from obsjax.runs import RunFolderError, read_metrics
from tests.test_train_cli import _events


def _png_size(path):
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", head[16:24])


@pytest.mark.slow
def test_reproduce_quick_writes_table_figures_json_and_resumes(tmp_path, capsys):
    out = tmp_path / "repro"
    args = [
        "--out",
        str(out),
        "--quick",
        "--cells",
        "CartPole-v1:B",
        "--seeds",
        "2",
        "--total-timesteps",
        "1024",
        "--episodes",
        "6",
        "--seed",
        "3",
        "--beyond-paper",  # none: the memory preset trains CartPole B too; its plan has a test of its own
    ]
    assert reproduce.main(args) == 0
    result = json.loads((out / "results.json").read_text())
    assert result["meta"]["seed"] == 3  # another set of seeds: each cell trains from base seed 3
    assert json.loads((out / "cells" / "CartPole-v1_B" / "config.json").read_text())["seed"] == 3
    (cell,) = result["cells"]
    assert cell["env"] == "CartPole-v1" and cell["scenario"] == "B" and cell["paper"] == 472
    assert cell["policy_head"] == "paper"  # Table 1: the paper agent's MultiDiscrete; the factored head beside it
    (other,) = result["other_runs"]
    assert other["policy_head"] == "factored" and (out / "cells" / "CartPole-v1_B_factored" / "eval.json").exists()
    for name in ("CartPole-v1_B", "CartPole-v1_B_factored"):  # each cell's learning curves
        assert (out / "cells" / name / "figures" / "learning_curves.png").stat().st_size > 10_000
    assert cell["task_return_per_seed"] != other["task_return_per_seed"]
    assert cell["task_return_median"] == pytest.approx(sum(cell["task_return_per_seed"]) / 2)  # two seeds
    assert len(cell["task_return_per_seed"]) == 2 and cell["episodes"] == 6
    assert 0 < cell["observation_fraction"] < 1
    md = (out / "results.md").read_text()
    assert "| CartPole-v1 |" in md and "472" in md and f"fraction {cell['observation_fraction']:.2f}" in md
    assert "| CartPole-v1 | Scenario B (skip) | factored |" in md
    figures = sorted(p.name for p in (out / "figures").glob("*.png"))
    assert figures == ["fig08_CartPole-v1_B_1d.png", "fig10_CartPole-v1_B_2d.png"]
    assert sorted(p.name for p in (out / "figures" / "true").glob("*.png")) == figures
    for name in figures:
        assert "figures/" + name in md
        w, h = _png_size(out / "figures" / name)
        assert w >= 400 and h >= 300 and (out / "figures" / name).stat().st_size > 10_000
    capsys.readouterr()
    # a rerun skips the finished cell and writes the same numbers, drawing none of its figures again
    drawn = [out / "cells" / "CartPole-v1_B" / "figures" / n for n in ("learning_curves.png", "observed_1d.png")]
    stamps = [f.stat().st_mtime_ns for f in drawn]
    assert reproduce.main(args) == 0
    assert "finished earlier: skipped" in capsys.readouterr().out
    assert [f.stat().st_mtime_ns for f in drawn] == stamps
    assert json.loads((out / "results.json").read_text())["cells"] == result["cells"]
    # other settings into the same folder are refused, not mixed in
    assert reproduce.main([*args, "--episodes", "7"]) == 2
    # a corrupt cell is named in one line, never a traceback
    capsys.readouterr()
    ckpt = out / "cells" / "CartPole-v1_B" / "checkpoint.msgpack"
    ckpt.write_bytes(ckpt.read_bytes()[:100])
    assert reproduce.main(args) == 2
    err = capsys.readouterr().err
    assert "checkpoint.msgpack: corrupt or incomplete" in err and "Traceback" not in err


def test_reproduction_trains_beyond_paper_presets_only_in_their_envs_cells():
    from obsjax.reproduction import cell_config, cell_name, plan_runs

    cells = [("CartPole-v1", "B"), ("MountainCarContinuous-v0", "A"), ("MountainCarContinuousVertical-v0", "A")]
    runs = plan_runs(cells, ("paper", "factored"), ("sparse-reward",))
    assert runs == [
        (("CartPole-v1", "B"), "paper", "paper"),
        (("MountainCarContinuous-v0", "A"), "paper", "paper"),
        (("MountainCarContinuousVertical-v0", "A"), "paper", "paper"),
        (("CartPole-v1", "B"), "factored", "paper"),  # A's Gaussian beta is the same under both heads
        (("MountainCarContinuous-v0", "A"), "paper", "sparse-reward"),
        (("MountainCarContinuousVertical-v0", "A"), "paper", "sparse-reward"),
    ]
    assert plan_runs(cells, ("paper",)) == runs[:3]
    tuned = cell_config("MountainCarContinuous-v0", "A", 2, 2048, 5, preset="sparse-reward")
    assert (tuned.input_scaling, tuned.gamma, tuned.lam, tuned.entcoeff) == ("bounds", 0.999, 0.99, 0.03)
    assert tuned.replace(input_scaling="raw", gamma=0.98, lam=0.9, entcoeff=0.01118) == cell_config(
        "MountainCarContinuous-v0", "A", 2, 2048, 5
    )  # nothing else changed
    warmup = cell_config("MountainCarContinuous-v0", "A", 2, 2048, 5, preset="sparse-reward-warmup")
    assert warmup == tuned.replace(entcoeff=0.06, kappa_warmup=100_000)  # sparse-reward, and only these two
    ar1 = cell_config("MountainCarContinuous-v0", "A", 2, 2048, 5, preset="ar1-exploration")
    assert ar1 == cell_config("MountainCarContinuous-v0", "A", 2, 2048, 5).replace(
        exploration="ar1", ar1_rho=0.95, ar1_parts="control"
    )  # the paper's settings, and only the exploration changed
    assert (
        cell_name("MountainCarContinuous-v0", "A", "paper", "sparse-reward")
        == "MountainCarContinuous-v0_A_sparse-reward"
    )
    with pytest.raises(ValueError, match="valid: sparse-reward"):
        plan_runs(cells, ("paper",), ("normalised",))


def test_a_beyond_paper_preset_that_names_cells_trains_only_those_cells():
    """``memory`` names CartPole B and ``kalman-fill`` CartPole A and Pendulum A: not their envs' other cells."""
    from obsjax.reproduction import cell_config, plan_runs, preset_trains

    cells = [("CartPole-v1", s) for s in ("none", "A", "B")] + [("Pendulum-v0", s) for s in ("A", "B")]
    runs = plan_runs(cells, ("paper",), ("memory", "kalman-fill"))
    assert runs[len(cells) :] == [
        (("CartPole-v1", "B"), "paper", "memory"),
        (("CartPole-v1", "A"), "paper", "kalman-fill"),
        (("Pendulum-v0", "A"), "paper", "kalman-fill"),
    ]
    assert preset_trains("sparse-reward", "MountainCarContinuous-v0", "B")  # an env names all its cells
    assert not preset_trains("memory", "CartPole-v1", "A")
    paper = cell_config("CartPole-v1", "B", 2, 2048, 5)
    assert cell_config("CartPole-v1", "B", 2, 2048, 5, preset="memory") == paper.replace(
        features=("age", "flag", "last-action"), entcoeff=0.0, gamma=0.999
    )  # and nothing else
    assert cell_config("CartPole-v1", "A", 2, 2048, 5, preset="kalman-fill") == cell_config(
        "CartPole-v1", "A", 2, 2048, 5
    ).replace(fill="kalman")


def test_reproduce_rejects_unknown_cells_before_writing(tmp_path):
    with pytest.raises(SystemExit):
        reproduce.main(["--out", str(tmp_path / "x"), "--cells", "CartPole-v1:C"])
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("value, message", [("0", "whole number >= 1"), ("9", "already started")])
def test_reproduce_refuses_cpu_devices_it_cannot_have_before_writing(tmp_path, capsys, value, message):
    """``--cpu-devices``: a bad value, or (in this process, whose JAX backend has started) a count it
    does not have, stops the command before anything is written."""
    import jax

    # the backend started (here, or by a test before in this process: with one device, or two if
    # that test asked for them), with a count other than 9
    assert jax.local_device_count() < 9
    with pytest.raises(SystemExit):
        reproduce.main(["--out", str(tmp_path / "x"), "--quick", "--cpu-devices", value])
    assert message in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


@pytest.mark.slow
def test_sweep_trains_grid_and_baselines_and_plots_frontier(tmp_path, capsys):
    out = tmp_path / "sweep"
    args = [
        "--env",
        "CartPole-v1",
        "--scenario",
        "B",
        "--kappas",
        "0",
        "0.04",
        "--seeds",
        "2",
        "--total-timesteps",
        "1024",
        "--episodes",
        "6",
        "--baselines",
        "random-skip",
        "--features",
        "age",
        "--age-max",
        "7",
        "--preset",
        "sparse-reward",
        "--set",
        "kappa_warmup=512",
        "--set",
        "hidden=32,32",
        "--out",
        str(out),
    ]
    assert sweep.main([*args, "--tensorboard"]) == 0  # (periodic trains the same way; see test_observation)
    result = json.loads((out / "sweep.json").read_text())
    points = result["points"]
    families = [p["family"] for p in points]
    assert families.count("learned") == families.count("learned+age") == 4  # 2 kappas x 2 seeds, one call each
    assert set(families) == {"learned", "learned+age", "random-skip+age"}  # the baseline sees the same age
    told = {"random-skip+age": (["age"], 7), "learned+age": (["age"], 7), "learned": ([], 10)}  # --age-max: memory's
    for family, (features, age_max) in told.items():
        trained = json.loads((out / family / "grid.json").read_text())["config"]
        assert (trained["features"], trained["age_max"]) == (features, age_max)
    for family in ("learned", "learned+age", "random-skip+age"):  # --preset: every family trains with it
        trained = json.loads((out / family / "grid.json").read_text())["config"]
        assert (trained["input_scaling"], trained["gamma"], trained["entcoeff"]) == ("bounds", 0.999, 0.03)
        assert (trained["kappa_warmup"], trained["hidden"]) == (512, [32, 32])  # and --set
    learned = [p for p in points if p["family"] in ("learned", "learned+age")]
    assert sorted({p["kappa"] for p in learned}) == [0.0, 0.04]
    # the random-skip baseline is set to both learned families' rates (the mean over seeds of each kappa)
    groups = frontier._group([p for p in learned if p["family"] == "learned"], "observation_fraction")
    groups += frontier._group([p for p in learned if p["family"] == "learned+age"], "observation_fraction")
    assert sorted({p["schedule"] for p in points if p["family"] == "random-skip+age"}) == sorted(
        {round(1 - g["observation_fraction"], 3) for g in groups}
    )
    w, h = _png_size(out / "frontier.png")
    assert w >= 600 and h >= 400
    # each family: a metrics.csv row per agent (its setting and seed named), learning curves, event files
    rows = read_metrics(out / "learned" / "metrics.csv")
    assert sorted((float(r["kappa"]), int(r["seed"]), int(r["agent"])) for r in rows) == [
        (0.0, 0, 0), (0.0, 1, 1), (0.04, 0, 2), (0.04, 1, 3)
    ]  # fmt: skip
    baseline = read_metrics(out / "random-skip+age" / "metrics.csv")
    assert {float(r["schedule"]) for r in baseline} == {
        p["schedule"] for p in points if p["family"] == "random-skip+age"
    }
    for family in ("learned", "learned+age", "random-skip+age"):
        assert (out / family / "figures" / "learning_curves.png").stat().st_size > 10_000
    events = _events(out / "learned" / "tensorboard")
    for r in rows:
        tag = f"kappa{float(r['kappa']):g}_seed{r['seed']}"
        assert events[(f"obs_fraction/{tag}", int(r["env_steps"]))] == pytest.approx(float(r["obs_fraction"]))
    at_004 = [float(r["obs_fraction"]) for r in rows if float(r["kappa"]) == 0.04]
    assert events[("obs_fraction/kappa0.04_mean", int(rows[0]["env_steps"]))] == pytest.approx(np.mean(at_004))
    md = (out / "sweep.md").read_text()
    assert "| learned | 0.04 |" in md and "| learned+age | 0.04 |" in md
    capsys.readouterr()
    assert sweep.main(args) == 0
    assert capsys.readouterr().out.count("finished earlier: skipped") == 3
    # another evaluation mode would relabel the points (and the baselines match them as evaluated): refused
    before = (out / "sweep.json").read_text()
    assert sweep.main([*args, "--mode", "deterministic"]) == 2
    assert "was evaluated with --mode stochastic --episodes 6" in capsys.readouterr().err
    assert (out / "sweep.json").read_text() == before
    # a corrupt family checkpoint is named in one line
    (out / "learned" / "checkpoint.msgpack").write_bytes(b"garbage")
    assert sweep.main(args) == 2
    err = capsys.readouterr().err
    assert "checkpoint.msgpack: corrupt or incomplete" in err and "Traceback" not in err


@pytest.fixture(scope="module")
def _trained_family(tmp_path_factory):
    """One family trained and evaluated (4 episodes, stochastic) into a sweep folder, for the tests
    that evaluate it again; each test works on its own copy."""
    from obsjax.agents import TrainConfig

    config = TrainConfig.create(env="CartPole-v1", scenario="B", seeds=2, total_timesteps=1024, chunk_updates=1)
    family = frontier.Family("learned", config.validate(), [{"kappa": 0.04, "schedule": None}])
    folder = tmp_path_factory.mktemp("family")
    points = frontier.run_family(family, folder, 4, "stochastic", log=lambda s: None)
    return config, family, folder, points


def _copy_of(trained, tmp_path):
    config, family, folder, points = trained
    shutil.copytree(folder, tmp_path, dirs_exist_ok=True)
    return config, family, points


@pytest.mark.slow
def test_a_family_evaluated_otherwise_is_evaluated_again_not_relabelled(tmp_path, _trained_family):
    _, family, first = _copy_of(_trained_family, tmp_path)
    lines: list[str] = []
    again = frontier.run_family(family, tmp_path, 5, "deterministic", log=lines.append)
    assert any("evaluating again" in line for line in lines)
    assert {p["policy_mode"] for p in again} == {"deterministic"} and {p["episodes"] for p in again} == {5}
    assert {p["policy_mode"] for p in first} == {"stochastic"}


def test_a_finished_sweep_folder_is_evaluated_again_in_another_mode_without_writing(tmp_path, _trained_family):
    config, family, points = _copy_of(_trained_family, tmp_path)
    again_run = frontier.run_family(family, tmp_path, 4, "stochastic", log=lambda s: None)
    assert again_run == points  # a finished family is read back, not trained or evaluated again
    files = {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file() and p.suffix != ".lock"}
    again = frontier.evaluate_folder(tmp_path, 4, "stochastic", log=lambda s: None)
    assert again == {"learned": points}  # the same agents, keys and episodes: the same points
    other = frontier.evaluate_folder(tmp_path, 4, "deterministic-control", log=lambda s: None)["learned"]
    assert {p["policy_mode"] for p in other} == {"deterministic-control"} and len(other) == len(points)
    assert {p: p.read_bytes() for p in files} == files  # nothing in the folder was written
    with pytest.raises(RunFolderError, match="not a sweep folder"):
        frontier.evaluate_folder(tmp_path / "learned", 4, "stochastic")
    longer = frontier.Family("learned", config.replace(total_timesteps=2048).validate(), family.settings)
    (tmp_path / "learned" / "grid.json").write_text(json.dumps(longer.describe()))
    with pytest.raises(RunFolderError, match="not trained to its last update"):
        frontier.evaluate_folder(tmp_path, 4, "stochastic")


def test_a_family_folder_written_before_a_setting_existed_reads_it_as_its_default(tmp_path):
    """A setting added to obsjax later is absent from an older folder's grid.json; that family was
    trained with the setting's default, so the folder is still its own (as a run's checkpoint)."""
    from obsjax.agents import TrainConfig

    config = TrainConfig.create(env="CartPole-v1", scenario="B", seeds=1, total_timesteps=1024).validate()
    family = frontier.Family("learned", config, [{"kappa": 0.04, "schedule": None}])
    folder = tmp_path / "learned"
    folder.mkdir()
    grid = json.loads(json.dumps(family.describe()))
    del grid["config"]["kappa_warmup"], grid["config"]["mask_unread"]  # as a folder from before they existed
    (folder / "grid.json").write_text(json.dumps(grid))
    family.check_folder(folder)
    later = frontier.Family("learned", config.replace(kappa_warmup=512).validate(), family.settings)
    with pytest.raises(ValueError, match="other settings") as refused:  # a non-default value is still another setting
        later.check_folder(folder)
    assert "kappa_warmup 512 (folder: 0)" in str(refused.value)  # it names what differs, and only that
    assert "mask_unread" not in str(refused.value) and "settings [" not in str(refused.value)
    (folder / "grid.json").unlink()  # a checkpoint whose record is gone is not taken for this family's
    with pytest.raises(ValueError, match=r"other settings \(no grid.json\)"):
        family.check_folder(folder)


def test_sweep_rejects_bad_input_before_writing(tmp_path):
    bad_inputs = (["--baselines", "fixed-beta"], ["--kappas", "-1"], ["--scenario", "levels"], ["--features", "clock"])
    memory = (["--policy", "lstm"], ["--fill", "kalmann"], ["--features", "age", "--age-max", "0"])
    memory += (["--set", "age_max=3"],)  # the sweep's own flag sets it
    memory += (["--memory-only"], ["--memory-only", "--age-max", "20"])  # no agent with memory to train
    for bad in (*bad_inputs, *memory):
        with pytest.raises(SystemExit):
            sweep.main(["--out", str(tmp_path / "x"), *bad])
    assert not (tmp_path / "x").exists()


def test_memory_only_trains_the_agent_with_memory_and_baselines_matched_to_it_alone(tmp_path, monkeypatch):
    """``paper_agent=False`` (``--memory-only``): no memoryless family, and the clock's schedules are
    those of the memory family's rates only. Training is replaced by made-up points (the families'
    own training is tested above), so what is checked is which families the sweep asks for."""
    from obsjax.agents import TrainConfig

    rates = {"learned": 0.5, "learned+age": 0.1}  # each family's observation fraction, every kappa and seed
    asked: list[tuple[str, list]] = []

    def made_up(family, out, episodes, mode, log=print, tensorboard=False):
        asked.append((family.name, [s["schedule"] for s in family.settings]))
        rate = rates.get(family.name, 0.3)
        return [
            {"family": family.name, "scenario": family.config.scenario, **setting, "seed": seed,
             "task_return_mean": 400.0, "task_return_std": 1.0, "observation_fraction": rate, "mean_beta_all": 0.0,
             "policy_mode": mode, "episodes": episodes}
            for setting in family.settings for seed in range(family.config.seeds)
        ]  # fmt: skip

    monkeypatch.setattr(frontier, "run_family", made_up)
    config = TrainConfig.create(env="CartPole-v1", scenario="B", seeds=2, total_timesteps=1024).validate()
    result = frontier.sweep(
        config, [0.04, 0.4], tmp_path / "only", ["random-skip"], 4, log=lambda s: None, memory={"features": ("age",)},
        paper_agent=False,
    )  # fmt: skip
    assert asked == [("learned+age", [None, None]), ("random-skip+age", [0.9])]  # matched to 10% alone
    assert {p["family"] for p in result["points"]} == {"learned+age", "random-skip+age"}
    assert result["meta"]["paper_agent"] is False
    assert (tmp_path / "only" / "frontier.png").stat().st_size > 10_000  # plotted without the paper's agent
    asked.clear()
    frontier.sweep(config, [0.04, 0.4], tmp_path / "both", ["random-skip"], 4, log=lambda s: None,
                   memory={"features": ("age",)})  # fmt: skip
    assert asked == [("learned", [None, None]), ("learned+age", [None, None]), ("random-skip+age", [0.5, 0.9])]
    with pytest.raises(ValueError, match="needs an agent with memory"):
        frontier.sweep(config, [0.04], tmp_path / "none", log=lambda s: None, paper_agent=False)
    assert not (tmp_path / "none").exists()


def test_the_memory_only_flag_reaches_the_sweep(tmp_path, monkeypatch):
    told = {}
    monkeypatch.setattr(sweep, "sweep", lambda *args, **kwargs: told.update(kwargs))
    out = str(tmp_path / "x")
    assert sweep.main(["--features", "age", "--memory-only", "--seeds", "1", "--out", out]) == 0
    assert told["paper_agent"] is False and told["memory"]["features"] == ("age",)
    assert sweep.main(["--features", "age", "--seeds", "1", "--out", out]) == 0
    assert told["paper_agent"] is True


def test_pareto_front_keeps_only_undominated_points():
    # B: less observation (lower x) is cheaper
    xs, ys = [0.2, 0.5, 0.6, 0.9, 1.0], [100, 300, 250, 400, 390]
    assert sorted(frontier.pareto(xs, ys, cheaper_is_higher_x=False)) == [0, 1, 3]
    # A: a higher beta is cheaper
    xs, ys = [0.1, 0.3, 0.5, 0.7], [480, 470, 475, 200]
    assert sorted(frontier.pareto(xs, ys, cheaper_is_higher_x=True)) == [0, 2, 3]


def test_points_of_two_runs_at_one_kappa_are_two_settings():
    """A sweep's seeds at one kappa are one setting; train runs' points that name their run (two
    runs at one kappa, with another warmup or start) are one setting each, as the goals check has them."""
    seeds = [
        {"family": "learned", "kappa": 1.0, "schedule": None, "observation_fraction": f, "mean_beta_all": 1 - f,
         "task_return_mean": r}
        for f, r in [(0.05, 480.0), (0.05, 490.0), (0.06, 500.0), (0.06, 498.0)]
    ]  # fmt: skip
    (one,) = frontier._group(seeds, "observation_fraction")
    assert one["seeds"] == 4 and one["return"] == pytest.approx(492.0)
    runs = [{**p, "run": "fresh" if i < 2 else "from_clock"} for i, p in enumerate(seeds)]
    groups = frontier._group(runs, "observation_fraction")
    assert [(g["seeds"], g["return"], g["x"]) for g in groups] == [(2, 485.0, 0.05), (2, 499.0, 0.06)]


def test_baseline_settings_match_the_learned_points():
    learned = [
        {"kappa": k, "schedule": None, "observation_fraction": f, "mean_beta_all": b, "task_return_mean": 1.0}
        for k, f, b in [(0.0, 1.0, 0.1), (0.0, 1.0, 0.3), (0.1, 0.25, 0.5), (0.1, 0.35, 0.7)]
    ]
    assert frontier.baseline_settings("random-skip", learned) == [
        {"kappa": 0.0, "schedule": 0.0},
        {"kappa": 0.0, "schedule": 0.7},
    ]
    assert [s["schedule"] for s in frontier.baseline_settings("periodic", learned)] == [1.0, 2.0, 3.0, 4.0]
    learned[2]["observation_fraction"] = learned[3]["observation_fraction"] = 0.1
    assert [s["schedule"] for s in frontier.baseline_settings("periodic", learned)] == [1.0, 2.0, 3.0, 4.0, 10.0]
    assert [s["schedule"] for s in frontier.baseline_settings("fixed-beta", learned)] == [0.2, 0.6]


@pytest.mark.slow
def test_sweep_family_resumes_exactly_after_an_interruption(tmp_path, monkeypatch):
    import jax
    import numpy as np

    from obsjax.agents import TrainConfig

    config = TrainConfig(env="CartPole-v1", scenario="B", seeds=2, total_timesteps=2048, chunk_updates=1).validate()
    settings = [{"kappa": 0.0, "schedule": None}, {"kappa": 0.04, "schedule": None}]
    whole = frontier.train_family(frontier.Family("learned", config, settings), tmp_path / "whole", log=lambda s: None)

    real_save, calls = frontier.save_checkpoint, []

    def save_then_stop(path, state, meta=None):
        real_save(path, state, meta)
        calls.append(path)
        raise KeyboardInterrupt  # as if Ctrl-C came right after the first chunk's checkpoint

    monkeypatch.setattr(frontier, "save_checkpoint", save_then_stop)
    with pytest.raises(KeyboardInterrupt):
        frontier.train_family(frontier.Family("learned", config, settings), tmp_path / "cut", log=lambda s: None)
    monkeypatch.setattr(frontier, "save_checkpoint", real_save)
    assert len(calls) == 1
    lines = []
    resumed = frontier.train_family(frontier.Family("learned", config, settings), tmp_path / "cut", log=lines.append)
    assert int(np.asarray(resumed.update)[0]) == 2
    assert "[learned] resuming at update 1/2" in lines  # it continued; it did not start again
    assert [line for line in lines if "| task return" in line][0].startswith("[learned] update 2/2")
    for a, b in zip(jax.tree.leaves(whole), jax.tree.leaves(resumed)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # a family with other settings is refused in that folder
    with pytest.raises(ValueError, match=r"other settings \(settings \[\{'kappa'"):  # naming the points that differ
        frontier.train_family(frontier.Family("learned", config, settings[:1]), tmp_path / "cut", log=lambda s: None)


def test_table1_has_a_row_per_beyond_paper_preset():
    from obsjax.reproduction import table1_from_results

    def summary(env, scenario, mean, settings="paper"):
        return {"env": env, "scenario": scenario, "task_return_mean": mean, "task_return_std_over_seeds": 1.0,
                "task_return_median": mean, "mean_beta": {"position": 0.2, "velocity": 0.3},
                "observation_fraction": 0.5, "policy_head": "paper", "settings": settings}  # fmt: skip

    mc = "MountainCarContinuous-v0"
    results = {
        "meta": {"policy_heads": ["paper", "factored"]},
        "cells": [summary(mc, "none", 1.0), summary(mc, "A", 2.0)],
        "other_runs": [summary(mc, "A", 93.5, "sparse-reward"), {**summary(mc, "B", 5.0), "policy_head": "factored"}],
    }
    rows = table1_from_results(results)
    (paper_row,) = [r for r in rows if r.startswith(f"| {mc} |")]
    (beyond_row,) = [r for r in rows if r.startswith(f"| {mc} (sparse-reward, beyond the paper) |")]
    assert "median 2.0" in paper_row and "median 93.5" in beyond_row and "median 5.0" not in "".join(rows)
    assert beyond_row.split(" | ")[1] == "-"  # its original cell was not trained with the preset


def test_results_md_lists_a_presets_findings_only_where_a_finding_is_about_its_cells():
    from obsjax.reproduction import markdown

    record = {
        "cell": "Pendulum-v0 A",
        "claim": "Pendulum A wants low angle noise near upright",
        "holds": True,
        "why": "-",
    }
    meta = {"seeds": 2, "episodes": 5, "budget": {}, "machine": "m", "wall_s": 1.0, "policy_mode": "stochastic"}
    md = markdown({}, {}, meta,
                  findings_beyond={"memory": [], "kalman-fill": [record]})  # fmt: skip
    assert "runs with the `kalman-fill` preset" in md
    assert "runs with the `memory` preset" not in md  # no finding of the paper is about CartPole B
