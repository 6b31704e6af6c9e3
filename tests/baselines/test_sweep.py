"""Sweeps on Ray Tune: a tiny local matrix (two trials), an interrupted sweep restored, a tiny
search, the sweep file checks, and the message when Ray is missing.

The Ray tests share one local Ray instance (1 CPU, so that trials run one after the other) started
by a module fixture: Ray takes seconds to start, and `run_sweep` uses an instance it finds running.
"""

from __future__ import annotations

import csv
import io
import json
import os
import signal
import sys
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")

from baselines import benchmark, cli, evaluate, sweep, tuners  # noqa: E402

TINY_PPO = {"n_steps": 32, "batch_size": 32, "n_epochs": 2}
EVALUATION = {"splits": {"test": 1, "paper": 1}, "iterations": 3, "seed": 1000, "every": 64, "episodes": 1,
              "split": "test"}


def _matrix(**overrides) -> sweep.SweepConfig:
    data = {"kind": "matrix", "name": "tiny", "algos": ["ppo"], "seeds": [0, 1], "rules": [], "total_timesteps": 128,
            "n_envs": 1, "checkpoint_freq": 64, "hyperparams": {"ppo": TINY_PPO}, "evaluation": EVALUATION}
    return sweep.SweepConfig.from_dict({**data, **overrides})


@pytest.fixture(scope="module")
def local_ray():
    ray = pytest.importorskip("ray")
    pytest.importorskip("ray.tune")
    sweep._init_ray(None, 1)
    yield ray
    ray.shutdown()


def _progress(out: Path, trial: str) -> list[dict[str, str]]:
    """The results a trial reported to Tune, in order (Tune's progress.csv in the trial's folder)."""
    with (out / "tune" / trial.replace("/", "_") / "progress.csv").open() as f:
        return list(csv.DictReader(f))


def test_the_shipped_sweep_files_load():
    assert sweep.load_config("matrix").kind == "matrix"
    search = sweep.load_config("ppo_search")
    assert search.kind == "search" and search.evaluation.split == "train" and "learning_rate" in search.space
    assert sweep.load_config("tiny").total_timesteps <= 256


@pytest.mark.parametrize("change, message", [
    ({"kind": "grid"}, "kind"),
    ({"rules": ["paper", "oracle"]}, "unknown rules"),
    ({"colour": "blue"}, "unknown sweep keys"),
    ({"evaluation": {**EVALUATION, "split": "train"}}, "evaluation.split"),
    ({"hyperparams": {"sac": {}}}, "keyed by algo"),
    ({"kind": "search", "space": {"gamma": {"normal": [0, 1]}}}, "space.gamma"),
    ({"kind": "search", "space": {"lr": {"loguniform": [0, 1]}}}, r"space.lr.loguniform .* low > 0"),
    ({"kind": "search", "space": {"lr": {"uniform": [1, float("nan")]}}}, "space.lr.uniform"),
    ({"kind": "search", "space": {"lr": {"loguniform": ["1e-3", "1e-5"]}}}, "space.lr.loguniform"),
    ({"kind": "search", "space": {"lr": {"uniform": ["a", "b"]}}}, "space.lr.uniform"),
    ({"kind": "search", "space": {"n": {"randint": [8, 2]}}}, "space.n.randint"),
    ({"kind": "search", "space": {"lr": {"choice": [1]}}, "num_samples": 2.5}, "num_samples must be an int >= 1"),
    ({"seeds": [0, True]}, r"seeds\[1\] must be an int >= 0"),
    ({"seed": -5}, "seed must be an int >= 0"),
    ({"resources": {"cpu": float("nan")}}, "finite amounts"),
    ({"algos": ["ppo", "nope"]}, r"algos\[1\] must be one of"),
    ({"env_id": "ODV-ZPathILCTrack-v0"}, "env_id must be ODV-ZPathILC-v0"),
    ({"seeds": 3}, "seeds must be a list of seeds"),
    ({"algos": "ppo"}, "algos must be a list of algorithm names"),
    ({"kind": "search", "space": [{"lr": {"choice": [1]}}]}, "space must be a mapping of ranges"),
    ({"evaluation": "abc"}, "evaluation must be a mapping"),
    ({"total_timesteps": True}, "total_timesteps must be an int >= 1 or absent"),
])
def test_bad_sweep_files_say_what_is_wrong(change, message):
    with pytest.raises(sweep.SweepError, match=message):
        _matrix(**change)


@pytest.mark.parametrize("text, message", [("kind: matrix\nname: [1\n", "not a readable YAML sweep file"),
                                           ("- 1\n- 2\n", "a sweep file is a mapping"),
                                           ("kind: grid\nname: x\n", "kind must be")])
def test_a_bad_sweep_file_is_named(tmp_path, text, message):
    path = tmp_path / "bad.yml"
    path.write_text(text)
    with pytest.raises(sweep.SweepError, match=message) as caught:
        sweep.load_config(path)
    assert str(path) in str(caught.value)


def test_without_ray_sweep_says_how_to_install_it(monkeypatch, capsys):
    # A None entry in sys.modules makes `import ray` raise ImportError, as when it is not installed.
    for name in [m for m in sys.modules if m == "ray" or m.startswith("ray.")] + ["ray"]:
        monkeypatch.setitem(sys.modules, name, None)
    assert cli.main(["sweep", "tiny", "--out", "unused"]) == 2
    assert 'pip install ".[ray]"' in capsys.readouterr().err


def test_a_tiny_matrix_sweep_gives_the_benchmarks_rows(local_ray, tmp_path, capsys):
    config_file = tmp_path / "tiny.yml"
    config_file.write_text(json.dumps(_matrix().to_dict()))  # JSON is YAML
    out = tmp_path / "sweep"
    assert cli.main(["sweep", str(config_file), "--out", str(out), "--json"]) == 0
    document = json.loads(capsys.readouterr().out)  # stdout holds the result alone (Tune's progress: stderr)
    assert document["complete"] and [t["status"] for t in document["trials"]] == ["finished", "finished"]
    rows = {(r["split"], r["tuner"]): r for r in document["rows"]}
    assert set(rows) == {("test", "rl-ppo"), ("paper", "rl-ppo")}
    for row in rows.values():
        assert set(row) >= {"tuner", "split", "final_sigma", "auc", "iterations_to_half", "diverged_share"}
        assert set(row["final_sigma"]) >= {"mean", "ci95"} and row["seeds"] == 2 and row["episodes"] == 2
    # Row by row the benchmark's: its row builder on the same models, scenarios and noise.
    runs = [out / "runs" / "ppo" / f"seed{k}" for k in (0, 1)]
    for split in ("test", "paper"):
        per_seed = [evaluate.evaluate(tuners.PolicyTuner.load(run, "rl-ppo"), split, 1, 1000, 3) for run in runs]
        assert json.dumps(benchmark.result_row("rl-ppo", split, per_seed, 3)) == json.dumps(rows[(split, "rl-ppo")])
    lines = (out / "sweep.csv").read_text().splitlines()
    assert lines[0] == benchmark.csv_text({"rows": []}).strip() and len(lines) == 3
    assert "| test | rl-ppo |" in (out / "sweep.md").read_text()
    # Each trial reported evaluations while it trained (at 64 and 128 steps), then its final one.
    for trial in ("rl-ppo/seed0", "rl-ppo/seed1"):
        reports = _progress(out, trial)
        assert [(r["timesteps_total"], r["final"]) for r in reports] == [("64", "0"), ("128", "0"), ("128", "1")]
        assert all(0 < float(r["auc"]) < 2 for r in reports)


class InterruptAfterFirstTrial:
    """A Ray Tune callback that presses Ctrl-C (SIGINT to the driver) once the first trial has finished."""

    def __new__(cls, marker: Path):
        from ray import tune

        class Interrupt(tune.Callback):
            def on_trial_complete(self, iteration, trials, trial, **info):
                # Once only: Tune restores its callbacks with the experiment.
                if not marker.exists():
                    marker.touch()
                    os.kill(os.getpid(), signal.SIGINT)

        return Interrupt()


def test_an_interrupted_sweep_resumes_without_repeating_finished_trials(local_ray, tmp_path):
    out = tmp_path / "sweep"
    config = _matrix(rules=["paper"], seeds=[0])  # two trials: the paper's rule, then PPO seed 0
    first = sweep.run_sweep(config, out, callbacks=[InterruptAfterFirstTrial(tmp_path / "interrupted")])
    assert not first["complete"] and first["unfinished"] == ["rl-ppo/seed0"]
    assert [(r["split"], r["tuner"]) for r in first["rows"]] == [("test", "paper"), ("paper", "paper")]
    episodes_file = out / "runs" / "rules" / "paper" / "episodes.json"
    stamp, reports = episodes_file.stat().st_mtime_ns, _progress(out, "paper")

    with pytest.raises(sweep.SweepError, match="--resume"):
        sweep.run_sweep(config, out)  # a fresh sweep will not overwrite one that is there
    with pytest.raises(sweep.SweepError, match="other settings"):
        sweep.run_sweep(_matrix(rules=["paper"], seeds=[0], total_timesteps=64), out, resume=True)

    second = sweep.run_sweep(config, out, resume=True)
    assert second["complete"] and {t["trial"] for t in second["trials"]} == {"paper", "rl-ppo/seed0"}
    assert episodes_file.stat().st_mtime_ns == stamp and _progress(out, "paper") == reports  # not run again
    assert {(r["split"], r["tuner"]) for r in second["rows"]} == {(s, t) for s in ("test", "paper")
                                                                 for t in ("paper", "rl-ppo")}
    assert {(c["learned"], c["rule"]) for c in second["comparisons"]} == {("rl-ppo", "paper")}
    assert json.loads((out / "runs" / "ppo" / "seed0" / "summary.json").read_text())["num_timesteps"] == 128


def test_a_tiny_search_reports_each_samples_hyperparameters(local_ray, tmp_path):
    pytest.importorskip("optuna")
    config = sweep.SweepConfig.from_dict({
        "kind": "search", "name": "search", "algo": "ppo", "num_samples": 2, "total_timesteps": 64, "n_envs": 1,
        "checkpoint_freq": 64, "hyperparams": TINY_PPO, "evaluation": {**EVALUATION, "every": 32},
        "space": {"learning_rate": {"loguniform": ["1e-5", "1e-3"]}, "n_epochs": {"choice": [1, 2]}}})
    document = sweep.run_sweep(config, tmp_path / "search")
    assert document["complete"] and len(document["trials"]) == 2
    test_rows = [r for r in document["rows"] if r["split"] == "test"]
    assert len(test_rows) == 2 and all(r["tuner"].startswith("rl-ppo-") and r["seeds"] == 1 for r in test_rows)
    assert [r["auc"]["mean"] for r in test_rows] == sorted(r["auc"]["mean"] for r in test_rows)  # best first
    for row in test_rows:
        assert 1e-5 <= row["params"]["learning_rate"] <= 1e-3 and row["params"]["n_epochs"] in (1, 2)
    assert document["best"]["auc"] == test_rows[0]["auc"]["mean"]
    assert "| trial | status | learning_rate | n_epochs | auc |" in sweep.markdown(document)
    assert io.StringIO((tmp_path / "search" / "sweep.csv").read_text()).readline().startswith("split,tuner")


@pytest.mark.parametrize("data, message", [
    ({"kind": "search", "name": "s", "algo": "ppo", "space": {"learning_rat": {"loguniform": [1e-5, 1e-3]}}},
     r"PPO takes no hyperparameter learning_rat \(hyperparameters from sweep 's': the zoo YAML, `hyperparams` and "
     r"`space`\)"),
    ({"kind": "matrix", "name": "m", "algos": ["ppo", "sac"], "hyperparams": {"sac": {"n_step": 8}}},
     r"SAC takes no hyperparameter n_step"),
    ({"kind": "matrix", "name": "m", "algos": ["ppo"], "hyperparams": {"ppo": {"policy_kwargs": "dict(a=b)"}}},
     r"policy_kwargs must be a literal"),
])
def test_a_hyperparameter_the_algorithm_does_not_take_stops_the_sweep_before_ray_starts(monkeypatch, data, message):
    ray = pytest.importorskip("ray")
    monkeypatch.setattr(sweep, "_init_ray", lambda *a: pytest.fail("Ray started"))
    monkeypatch.setattr(ray, "is_initialized", lambda: False)
    config = sweep.SweepConfig.from_dict(data)  # the file itself is fine: the names are checked against SB3
    with pytest.raises(sweep.SweepError, match=message):
        sweep.run_sweep(config, "unused")


def test_the_shipped_sweeps_name_only_hyperparameters_their_algorithms_take():
    for name in ("matrix", "ppo_search", "tiny"):
        sweep.load_config(name).check_hyperparams()
