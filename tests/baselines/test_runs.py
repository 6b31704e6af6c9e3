"""Runs never lose data: what `train` does with a folder that holds a run, or something else; resume
from the run's own config.json, falling back past an unreadable checkpoint; Ctrl-C with subprocess
environments; the temporary files of interrupted writes."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from baselines import cli, io, train  # noqa: E402

TINY_PPO = {"n_steps": 32, "batch_size": 32, "n_epochs": 1}
TINY_SAC = {"learning_starts": 16, "batch_size": 16, "buffer_size": 1000}


def _config(out: Path, total: int = 64, algo: str = "ppo", **kwargs) -> train.TrainConfig:
    hyperparams = {**train.load_hyperparams(algo, "ODV-ZPathILC-v0"), **(TINY_PPO if algo == "ppo" else TINY_SAC)}
    return train.TrainConfig(algo=algo, total_timesteps=total, n_envs=1, out=str(out), vec_env="dummy",
                             eval_freq=10_000, n_eval_episodes=1, checkpoint_freq=32, hyperparams=hyperparams,
                             **kwargs)


def _steps(out: Path) -> list[int]:
    return sorted(int(p.name) for p in train.checkpoint_folders(out))


def _snapshot(folder: Path) -> dict[str, int]:
    return {str(p.relative_to(folder)): p.stat().st_mtime_ns for p in sorted(folder.rglob("*"))}


def test_a_fresh_run_refuses_a_folder_that_holds_a_run_and_overwrite_replaces_it(tmp_path, capsys):
    out = tmp_path / "run"
    train.train(_config(out, total=128), progress_bar=False)
    assert _steps(out) == [96, 128]
    before = _snapshot(out)
    with pytest.raises(train.RunFolderError, match="--resume continues it, --overwrite replaces it"):
        train.train(_config(out, total=64), progress_bar=False)
    code = cli.main(["train", "--out", str(out), "--total-timesteps", "64", "--vec-env", "dummy", "--no-progress"])
    assert code == 2 and "--overwrite replaces it" in capsys.readouterr().err
    assert _snapshot(out) == before  # nothing touched
    # The loss: a shorter run into the same folder kept the old, later checkpoints, and the
    # keep-two pruning then deleted the new run's own. --overwrite starts from an empty folder.
    summary = train.train(_config(out, total=64), progress_bar=False, overwrite=True)
    assert summary["num_timesteps"] == 64 and _steps(out) == [32, 64]
    assert train.latest_checkpoint(out)["num_timesteps"] == 64
    assert not (out / "eval.json").exists() or all(e["num_timesteps"] <= 64 for e in json.loads(
        (out / "eval.json").read_text()))
    resumed = train.train(_config(out, total=96), resume=True, progress_bar=False)
    assert resumed["resumed_from"] == 64 and resumed["num_timesteps"] == 96


def test_a_folder_that_is_not_a_run_is_never_written_to(tmp_path, capsys):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "config.json").write_text('{"my": "settings"}')
    (mine / "summary.json").write_text('{"my": "notes"}')
    before = {p.name: p.read_text() for p in mine.iterdir()}
    for extra in ([], ["--overwrite"], ["--resume"]):
        code = cli.main(["train", "--out", str(mine), "--total-timesteps", "64", "--vec-env", "dummy",
                         "--no-progress", *extra])
        assert code == 2 and "holds no training run" in capsys.readouterr().err
    assert {p.name: p.read_text() for p in mine.iterdir()} == before
    empty = tmp_path / "empty"
    empty.mkdir()
    assert train.train(_config(empty, total=32), progress_bar=False)["num_timesteps"] == 32


def test_resume_reads_the_runs_algo_and_hyperparameters_and_refuses_contradictions(tmp_path, capsys):
    out = tmp_path / "sac"
    train.train(_config(out, total=32, algo="sac"), progress_bar=False)
    common = ["train", "--out", str(out), "--resume", "--vec-env", "dummy", "--no-progress"]
    # Without --algo sac (the issue: a TypeError deep in stable-baselines3).
    assert cli.main([*common, "--total-timesteps", "48", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["algo"] == "sac" and summary["resumed_from"] == 32 and summary["num_timesteps"] == 48
    stored = json.loads((out / "config.json").read_text())
    assert stored["hyperparams"]["buffer_size"] == 1000 and stored["total_timesteps"] == 48
    for flags, what in ((["--algo", "ppo"], "algo"), (["--seed", "3"], "seed"), (["--n-envs", "2"], "n_envs"),
                        (["--env", "ODV-ZPath-v0"], "env_id"),
                        (["--hyperparams", str(train.HYPERPARAMS_DIR / "sac.yml")], "hyperparameters")):
        assert cli.main([*common, *flags]) == 2
        err = capsys.readouterr().err
        assert what in err and "config.json" in err and len(err.strip().splitlines()) == 1, err
    assert cli.main([*common, "--algo", "sac", "--seed", "0"]) == 0  # agreeing flags are fine
    with pytest.raises(train.RunFolderError, match="algo"):
        train.train(_config(out, total=64, algo="ppo"), resume=True, progress_bar=False)


def test_resume_falls_back_past_an_unreadable_checkpoint_and_says_so(tmp_path, capsys):
    out = tmp_path / "run"
    train.train(_config(out, total=96, algo="sac"), progress_bar=False)
    assert _steps(out) == [64, 96]
    newest = out / "checkpoints" / "96"
    data = (newest / "training.pt").read_bytes()
    (newest / "training.pt").write_bytes(data[: len(data) // 2])  # a truncated write
    capsys.readouterr()
    summary = train.train(_config(out, total=128, algo="sac"), resume=True, progress_bar=False)
    err = capsys.readouterr().err
    assert "unreadable" in err and "resuming from the older checkpoint" in err and str(newest) in err
    assert summary["resumed_from"] == 64 and summary["num_timesteps"] == 128
    assert _steps(out) == [96, 128]  # the unreadable 96 was replaced by a new one
    for folder in train.checkpoint_folders(out):
        (folder / "policy.pt").write_bytes(b"not a torch file")
    with pytest.raises(train.RunFolderError, match="no readable checkpoint"):
        train.train(_config(out, total=160, algo="sac"), resume=True, progress_bar=False)


def test_a_resumed_sac_run_continues_with_its_replay_buffer_and_optimiser_state(tmp_path):
    import torch

    from baselines import policy_io, training_state

    out = tmp_path / "sac"
    train.train(_config(out, total=48, algo="sac"), progress_bar=False)
    state = training_state.read_training_state(train.checkpoint_folders(out)[0])
    config = _config(out, total=48, algo="sac").resolve()
    from stable_baselines3 import SAC

    policy, kwargs, _ = train.split_hyperparams(config.hyperparams)
    venv = train.make_vec_env(config.env_id, 1, 0, config.env_kwargs)
    model = SAC(policy, policy_io.wrap_with_normalizer(venv, state["normalizer"]), seed=0, **kwargs)
    training_state.restore_training_state(model, state)
    assert model.num_timesteps == 48 and model.replay_buffer.pos == 48
    assert float(model.log_ent_coef.detach()) == float(state["extra"]["variables"]["log_ent_coef"])
    assert model.actor.optimizer.state_dict()["state"], "the optimiser's moments came back"
    for name, tensor in model.policy.state_dict().items():
        assert torch.equal(tensor, state["policy"][name]), name
    venv.close()


def _dead_pid() -> int:
    pid = 4_000_000
    while True:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return pid
        except PermissionError:
            pass
        pid += 1


def test_temporary_files_of_interrupted_writes_are_removed_at_the_next_start(tmp_path, capsys):
    out = tmp_path / "run"
    train.train(_config(out, total=32), progress_bar=False)
    dead, alive = _dead_pid(), os.getpid()
    stale = [out / f".policy.pt.{dead}.abcd1234.partial.pt", out / "checkpoints" / f".64.{dead}.x1y2z3w4.partial",
             out / f".eval.json.{dead}.q9w8e7r6.partial.json"]
    stale[0].write_bytes(b"half")
    stale[1].mkdir()
    (stale[1] / "policy.pt").write_bytes(b"half")
    stale[2].write_text("[")
    live = out / f".summary.json.{alive}.abcdefgh.partial.json"  # a writer still at work: left alone
    live.write_text("{")
    users = out / ".my-notes"
    users.write_text("mine")
    capsys.readouterr()
    train.train(_config(out, total=64), resume=True, progress_bar=False)
    assert "removed 3 temporary file(s)" in capsys.readouterr().err
    assert not any(p.exists() for p in stale) and live.exists() and users.read_text() == "mine"
    # The writers name their temporary files so, and remove them when they fail.
    with pytest.raises(RuntimeError), io.atomic_path(tmp_path / "x.json") as tmp:
        assert io._TEMP_NAME.match(tmp.name) and tmp.name.startswith(f".x.json.{alive}.")
        raise RuntimeError
    assert list(tmp_path.glob(".x.json*")) == []


def test_ctrl_c_with_subprocess_envs_saves_a_checkpoint_and_exits_130_without_a_traceback(tmp_path):
    hyperparams = tmp_path / "ppo.yml"
    hyperparams.write_text(json.dumps({"ODV-ZPathILC-v0": {
        **{k: v for k, v in train.load_hyperparams("ppo", "ODV-ZPathILC-v0").items() if k != "n_timesteps"},
        "n_steps": 16, "batch_size": 32, "n_epochs": 1}}))
    out = tmp_path / "run"
    command = [sys.executable, "-m", "baselines", "train", "--out", str(out), "--hyperparams", str(hyperparams),
               "--n-envs", "2", "--vec-env", "subproc", "--total-timesteps", "100000", "--checkpoint-freq", "32",
               "--eval-freq", "100000", "--no-progress"]
    # A terminal's Ctrl-C signals the whole foreground process group: the trainer and its workers.
    # SIGINT at its default in the trainer: a shell's background job (`pytest ... &`) starts with it
    # ignored, and an ignored disposition is inherited, so the test would then measure nothing
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               start_new_session=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + 240  # generous: a loaded CI machine starts three processes
        while not train.checkpoint_folders(out):
            assert process.poll() is None, process.communicate()
            assert time.monotonic() < deadline, "no checkpoint within 240 s"
            time.sleep(0.2)
        os.killpg(process.pid, signal.SIGINT)
        _, err = process.communicate(timeout=180)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
    assert process.returncode == 130, err
    assert "Traceback" not in err and "Error" not in err, err
    assert "checkpoint saved, --resume continues" in err
    steps = train.latest_checkpoint(out)["num_timesteps"]
    assert steps >= 32
    code = cli.main(["train", "--out", str(out), "--resume", "--vec-env", "dummy", "--total-timesteps",
                     str(steps + 32), "--no-progress"])
    assert code == 0 and json.loads((out / "summary.json").read_text())["resumed_from"] == steps


def test_a_checkpoint_without_its_statistics_or_with_a_damaged_replay_buffer_is_not_resumed(tmp_path):
    out = tmp_path / "run"
    train.train(_config(out, total=96, algo="sac"), progress_bar=False)
    older, newest = train.checkpoint_folders(out)[::-1]
    (newest / "vecnormalize.json").unlink()  # fresh statistics would make it another run
    with np.load(older / "replay_buffer.npz") as data:
        arrays = {name: data[name] for name in data.files if name != "pos"}
    np.savez(older / "replay_buffer.npz", **arrays)
    with pytest.raises(train.RunFolderError, match="no readable checkpoint") as caught:
        train.train(_config(out, total=128, algo="sac"), resume=True, progress_bar=False)
    assert "vecnormalize.json, though the run normalises" in str(caught.value)
    assert "no scalar pos" in str(caught.value)


def test_a_resumed_run_keeps_its_best_policy_against_worse_evaluations(tmp_path):
    from dataclasses import replace

    out = tmp_path / "run"
    config = replace(_config(out, total=32, algo="sac"), eval_freq=16, checkpoint_freq=32)
    train.train(config, progress_bar=False)
    history = json.loads((out / "eval.json").read_text())
    history[-1]["best_mean_reward"] = 1e9  # as if the best so far were unbeatable
    (out / "eval.json").write_text(json.dumps(history))
    best = _snapshot(out / "best")
    train.train(replace(config, total_timesteps=64), resume=True, progress_bar=False)
    later = json.loads((out / "eval.json").read_text())[len(history):]
    assert later and all(e["best_mean_reward"] == 1e9 for e in later)
    assert _snapshot(out / "best") == best  # no worse evaluation replaced best/


def test_replacing_a_folder_never_leaves_a_mixed_one(tmp_path, monkeypatch):
    target = tmp_path / "best"
    with io.atomic_folder(target) as tmp:
        (tmp / "a.json").write_text("old")
        (tmp / "b.pt").write_text("old")
    real_replace, calls = os.replace, []

    def replace(src, dst):  # the new folder's rename fails after the old one was moved aside
        calls.append((src, dst))
        if len(calls) == 2:
            raise OSError("disk gone")
        real_replace(src, dst)

    monkeypatch.setattr(io.os, "replace", replace)
    with pytest.raises(OSError, match="disk gone"), io.atomic_folder(target) as tmp:
        (tmp / "a.json").write_text("new")
    assert {p.name: p.read_text() for p in target.iterdir()} == {"a.json": "old", "b.pt": "old"}
    monkeypatch.setattr(io.os, "replace", real_replace)
    with io.atomic_folder(target) as tmp:
        (tmp / "a.json").write_text("new")
    assert {p.name: p.read_text() for p in target.iterdir()} == {"a.json": "new"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["best"]  # nothing left beside it


def test_a_resumed_run_draws_fresh_episodes_and_resuming_twice_gives_the_same_run(tmp_path):
    import shutil

    from baselines import training_state

    out = tmp_path / "run"
    train.train(_config(out, total=32, algo="sac"), progress_bar=False)
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    buffers = []
    for folder in (out, copy):
        train.train(_config(folder, total=64, algo="sac"), resume=True, progress_bar=False)
        state = training_state.read_training_state(train.checkpoint_folders(folder)[0])
        buffers.append(state["replay"]["observations"])
    assert buffers[0].shape[0] == 64
    np.testing.assert_array_equal(buffers[0], buffers[1])  # the same checkpoint resumed twice
    assert not np.array_equal(buffers[0][32], buffers[0][0])  # not the run's first episode again


def test_an_unbeaten_minus_infinity_in_eval_json_reads_back_as_minus_infinity():
    # strict JSON writes EvalCallback's initial -inf (or a NaN mean) as null
    assert train._reward(None) == -np.inf and train._reward(float("nan")) != train._reward(None)
    assert train._reward(7.5) == 7.5 and train._reward(True) == -np.inf
