"""Learned tuners: a training smoke run, seeding, resume, evaluation, and the quick benchmark."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from baselines import benchmark, cli, evaluate, train, tuners  # noqa: E402

TINY = {"n_steps": 32, "batch_size": 32, "n_epochs": 2}


def _tiny_config(out, seed=0, total=64, algo="ppo", **kwargs):
    hyperparams = train.load_hyperparams(algo, "ODV-ZPathILC-v0")
    if algo == "ppo":
        hyperparams.update(TINY)
    else:
        hyperparams.update({"learning_starts": 16, "batch_size": 16, "buffer_size": 1000})
    return train.TrainConfig(algo=algo, total_timesteps=total, seed=seed, n_envs=1, out=str(out), vec_env="dummy",
                             eval_freq=10_000, n_eval_episodes=1, checkpoint_freq=32, hyperparams=hyperparams,
                             **kwargs)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    out = tmp_path_factory.mktemp("ppo")
    summary = train.train(_tiny_config(out), progress_bar=False)
    return out, summary


def test_training_writes_model_statistics_config_and_checkpoints(trained):
    out, summary = trained
    assert summary["num_timesteps"] == 64
    for name in ("policy.json", "policy.pt", "vecnormalize.json", "config.json", "summary.json",
                 "checkpoints/64/training.json", "checkpoints/64/policy.pt"):
        assert (out / name).exists(), name
    assert not list(out.rglob("*.zip")) and not list(out.rglob("*.pkl"))  # nothing pickle-based
    config = json.loads((out / "config.json").read_text())
    assert config["seed"] == 0 and config["algo"] == "ppo" and config["hyperparams"]["n_steps"] == 32
    assert any((out / "tb").iterdir())


def test_a_trained_model_loads_and_evaluates(trained):
    out, _ = trained
    tuner = tuners.make_tuner(str(out))
    assert tuner.name == "rl-ppo"
    episodes = evaluate.evaluate(tuner, "test", 1, seed=5, iterations=3)
    assert len(episodes[0].sigma) == 4 and np.all(np.isfinite(episodes[0].sigma))


def _first_actions(out):
    tuner = tuners.PolicyTuner.load(out)
    episode = evaluate.run_episode(tuner, "paper", 0, seed=3, iterations=3)
    return [s["gamma"] for s in episode.settings]


def test_same_seed_same_first_actions(tmp_path, trained):
    out, _ = trained
    again = tmp_path / "again"
    train.train(_tiny_config(again), progress_bar=False)
    assert _first_actions(out) == _first_actions(again)


def test_resume_continues_the_step_count(tmp_path):
    out = tmp_path / "run"
    train.train(_tiny_config(out, total=64), progress_bar=False)
    assert train.latest_checkpoint(out)["num_timesteps"] == 64
    summary = train.train(_tiny_config(out, total=128), resume=True, progress_bar=False)
    assert summary["resumed_from"] == 64
    assert summary["num_timesteps"] == 128 and summary["steps_this_run"] == 64


def test_an_interrupted_run_resumes_from_its_last_checkpoint(tmp_path, monkeypatch):
    out = tmp_path / "run"
    config = _tiny_config(out, total=256)
    real_learn = None

    def interrupting_learn(self, total_timesteps, callback=None, **kwargs):
        # Learn 96 steps (checkpoints at 32, 64, 96), then the user presses Ctrl-C.
        real_learn(self, 96, callback=callback, **kwargs)
        raise KeyboardInterrupt

    from stable_baselines3 import PPO

    real_learn = PPO.learn
    monkeypatch.setattr(PPO, "learn", interrupting_learn)
    with pytest.raises(KeyboardInterrupt):
        train.train(config, progress_bar=False)
    monkeypatch.undo()
    assert train.latest_checkpoint(out)["num_timesteps"] == 96
    summary = train.train(_tiny_config(out, total=256), resume=True, progress_bar=False)
    assert summary["resumed_from"] == 96 and summary["num_timesteps"] == 256


def test_sac_trains_and_saves_its_replay_buffer(tmp_path):
    out = tmp_path / "sac"
    train.train(_tiny_config(out, total=48, algo="sac"), progress_bar=False)
    latest = train.latest_checkpoint(out)
    assert latest["num_timesteps"] == 48 and (out / "checkpoints" / "48" / latest["replay_buffer"]).exists()


def test_the_single_split_benchmark_takes_a_trained_policy(tmp_path, trained, capsys):
    # the v1 benchmark (another plant, or a policy of ODV-ZPathILC-v0 as here) with the rules alone
    out, _ = trained
    policies = tmp_path / "policies"
    (policies / "ppo").mkdir(parents=True)
    (policies / "ppo" / "seed0").symlink_to(out, target_is_directory=True)
    config = benchmark.BenchmarkConfig(test_scenarios=1, paper_episodes=1, iterations=2, best_constant_episodes=1,
                                       best_constant_cache=None, policies=policies, algos=("ppo",))
    document = benchmark.run_benchmark(config)
    assert {("test", "rl-ppo"), ("paper", "rl-ppo")} <= {(r["split"], r["tuner"]) for r in document["rows"]}


def test_quick_track_benchmark_has_every_row_and_the_protocols_keys(tmp_path, capsys):
    from baselines.benchmark_tracks import POLICIES_DIR

    if not (POLICIES_DIR / "ppo-shared" / "seed0" / "policy.json").exists():
        pytest.skip("no shipped v2 policy yet")
    code = cli.main(["benchmark", "--quick", "--tracks", "short,shift", "--scenarios", "2", "--max-seeds", "1",
                     "--workers", "1", "--out", str(tmp_path / "bench"), "--json"])
    assert code == 0
    document = json.loads(capsys.readouterr().out)
    names = {(r["track"], r["tuner"]) for r in document["rows"]}
    for track in ("short", "shift"):
        for tuner in ("pi-only", "paper", "constant", "per-axis", "two-phase", "geometric", "sa", "adaptive",
                      "rl-ppo-shared", "rl-ppo-per-axis"):
            assert (track, tuner) in names
    for row in document["rows"]:
        assert set(row) >= {"track", "tuner", "split", "iqm", "mean", "prob_improvement", "diverged_share",
                            "final_sigma", "auc", "iterations_to_half"}  # v2's keys and the v1 rows' that stay
        assert set(row["final_sigma"]) >= {"mean", "ci95"} and set(row["iterations_to_half"]) >= {"mean", "ci95"}
        assert row["kind"] != "learned" or row["tuner"].startswith("rl-")
        assert set(row["iqm"]) == {"value", "ci95"} and set(row["mean"]) == {"value", "ci95"}
    assert {c["track"] for c in document["comparisons"]} == {"short", "shift"}
    for name in ("benchmark.md", "benchmark.csv", "episodes.csv", "performance_profiles.png",
                 "probability_of_improvement.png", "learning_curves.png", "schedules_per_seed.png"):
        assert (tmp_path / "bench" / name).stat().st_size > 0
    header = (tmp_path / "bench" / "episodes.csv").read_text().splitlines()[0]
    assert header.startswith("tuner,training_seed,track,split,scenario,group,reset_seed,iteration,sigma_x_m")


def test_evaluate_cli_prints_json(capsys):
    assert cli.main(["evaluate", "--tuner", "constant:0.5,0.295", "--split", "paper", "--episodes", "1",
                     "--iterations", "2", "--json"]) == 0
    document = json.loads(capsys.readouterr().out)
    assert document["tuner"] == "constant:0.5,0.295" and len(document["episodes"][0]["sigma"]) == 3


def test_bad_tuner_specs_get_clear_errors():
    with pytest.raises(ValueError, match="unknown tuner 'fancy'"):
        tuners.make_tuner("fancy")
    with pytest.raises(ValueError, match="constant:GAMMA,T_L"):
        tuners.make_tuner("constant:0.5")
    with pytest.raises(ValueError, match="finite GAMMA >= 0"):
        tuners.make_tuner("constant:nan,0.2")


@pytest.mark.benchmark
def test_the_shipped_benchmark_document_has_every_track_and_tuner():
    from pathlib import Path

    document = json.loads((Path(__file__).resolve().parents[2] / "docs" / "benchmark" / "benchmark.json").read_text())
    rows = {(r["track"], r["tuner"]): r for r in document["rows"]}
    for track in ("short", "long", "shift", "stress"):
        for tuner in ("pi-only", "paper", "constant", "oracle", "norm-optimal", "rl-ppo-shared", "rl-ppo-per-axis"):
            assert (track, tuner) in rows
    assert {r["seeds"] for r in document["rows"] if r["kind"] == "learned"} == {5}
    learned = {r["tuner"] for r in document["rows"] if r["kind"] == "learned"}
    assert len(document["comparisons"]) == 4 * len(learned) and all("p_holm" in c for c in document["comparisons"])


def test_the_readme_and_the_guide_show_the_shipped_benchmark_and_its_verdicts_follow_from_it():
    from pathlib import Path

    from baselines import benchmark_report, stats

    root = Path(__file__).resolve().parents[2]
    document = json.loads((root / "docs" / "benchmark" / "benchmark.json").read_text())
    table = benchmark_report.headline(document)
    assert (root / "docs" / "benchmark" / "headline.md").read_text() == table
    for page in ("README.md", "docs/tuning.md"):
        assert table.strip() in (root / page).read_text(), f"{page}'s table is not the shipped benchmark's"
    for c in document["comparisons"]:  # the verdicts are the rule's, on the numbers shipped with them
        assert c["verdict"] == stats.verdict(c["mean_difference"], c["p_holm"], c["ci90"]), c["track"]


def test_train_cli_prints_only_json_on_stdout(tmp_path, capsys):
    code = cli.main(["train", "--algo", "ppo", "--total-timesteps", "64", "--n-envs", "1", "--vec-env", "dummy",
                     "--eval-freq", "100000", "--out", str(tmp_path / "run"), "--json"])
    assert code == 0
    summary = json.loads(capsys.readouterr().out)  # the progress bar went to stderr
    assert summary["num_timesteps"] >= 64 and (tmp_path / "run" / "policy.json").exists()
