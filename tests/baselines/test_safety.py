"""Models load without running code: crafted folders (pickled payloads in stable-baselines3's zip, in
vecnormalize.pkl, in policy.pt, a class smuggled into policy.json) are refused with a clear error
and their payload does not run; stable-baselines3 runs load only with --trust-pickle, and convert
to the safe format with identical actions; the shipped policies are in the safe format."""

from __future__ import annotations

import base64
import builtins
import io
import json
import pickle
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from baselines import benchmark, cli, policy_io, sb3_runs, tuners  # noqa: E402

SHIPPED = benchmark.POLICIES_DIR


class Payload:
    """Unpickling this creates `marker`: what an attacker's code would do, harmlessly."""

    def __init__(self, marker: Path) -> None:
        self.marker = str(marker)

    def __reduce__(self):
        return builtins.open, (self.marker, "w")


def crafted_sb3_run(folder: Path, marker: Path) -> Path:
    """A run folder as `odv-ilc train` used to write it, whose model.zip and vecnormalize.pkl both
    run the payload when stable-baselines3 (or pickle) loads them."""
    folder.mkdir(parents=True)
    (folder / "config.json").write_text(json.dumps({"algo": "ppo", "env_id": "ODV-ZPathILC-v0", "env_kwargs": {}}))
    payload = base64.b64encode(pickle.dumps(Payload(marker))).decode()
    with zipfile.ZipFile(folder / "model.zip", "w") as archive:
        archive.writestr("data", json.dumps({"policy_class": {":type:": "<class 'abc.ABCMeta'>",
                                                              ":serialized:": payload}}))
        archive.writestr("_stable_baselines3_version", "2.9.2")
    (folder / "vecnormalize.pkl").write_bytes(pickle.dumps(Payload(marker)))
    return folder


def test_the_crafted_payload_is_real_it_runs_when_the_user_trusts_the_folder(tmp_path):
    marker = tmp_path / "pwned"
    run = crafted_sb3_run(tmp_path / "run", marker)
    with pytest.warns(UserWarning, match="with pickle"), pytest.raises(Exception):
        tuners.PolicyTuner.load(run, trust_pickle=True)
    assert marker.exists()  # so the tests below would see it, had the payload run


def test_evaluate_refuses_a_crafted_folder_and_its_payload_does_not_run(tmp_path, capsys):
    marker = tmp_path / "pwned"
    run = crafted_sb3_run(tmp_path / "run", marker)
    code = cli.main(["evaluate", "--tuner", str(run), "--split", "paper", "--episodes", "1", "--iterations", "1"])
    err = capsys.readouterr().err
    assert code == 2 and not marker.exists()
    assert "stored with pickle" in err and "--trust-pickle" in err and str(run / "model.zip") in err
    assert "Traceback" not in err
    with pytest.raises(policy_io.UntrustedPickleError, match="--trust-pickle"):
        tuners.PolicyTuner.load(run)
    with pytest.raises(policy_io.UntrustedPickleError):
        tuners.make_tuner(str(run / "model.zip"))
    assert not marker.exists()


def test_benchmark_refuses_a_crafted_policies_folder_before_running_anything(tmp_path, capsys):
    marker = tmp_path / "pwned"
    crafted_sb3_run(tmp_path / "policies" / "ppo-shared" / "seed0", marker)
    code = cli.main(["benchmark", "--quick", "--policies", str(tmp_path / "policies"), "--out", str(tmp_path / "b")])
    err = capsys.readouterr().err
    assert code == 2 and not marker.exists() and "--trust-pickle" in err and "convert" in err
    assert not (tmp_path / "b").exists()  # refused before the rules ran


def _copy_shipped(tmp_path: Path, algo: str = "ppo-shared") -> Path:
    target = tmp_path / f"{algo}0"
    shutil.copytree(SHIPPED / algo / "seed0", target)
    return target


def test_a_pickle_hidden_in_policy_pt_is_refused_by_the_weights_only_loader(tmp_path, capsys):
    import torch

    marker = tmp_path / "pwned"
    run = _copy_shipped(tmp_path)
    torch.save({"weights": Payload(marker)}, run / "policy.pt")
    with pytest.raises(policy_io.PolicyFormatError, match="refused, it holds more than tensors"):
        tuners.PolicyTuner.load(run)
    assert cli.main(["evaluate", "--tuner", str(run), "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert not marker.exists() and str(run / "policy.pt") in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("name", ["os:system", "builtins:eval", "subprocess:Popen", "torch.nn:functional"])
def test_policy_json_names_only_classes_of_torch_and_stable_baselines3(tmp_path, name):
    run = _copy_shipped(tmp_path)
    document = json.loads((run / "policy.json").read_text())
    document["parameters"]["activation_fn"] = {"__class__": name}
    (run / "policy.json").write_text(json.dumps(document))
    with pytest.raises(policy_io.PolicyFormatError, match="activation_fn"):
        tuners.PolicyTuner.load(run)


@pytest.mark.parametrize("name", ["torch.nn.functional:np.f2py.subprocess.Popen", "stable_baselines3.common.save_util:io.FileIO",
                                  "torch.nn.modules:activation.Tanh", "stable_baselines3.common.vec_env:SubprocVecEnv"])
def test_policy_json_classes_are_torch_modules_or_optimisers_defined_where_named(tmp_path, name):
    # a qualname walking through a module's attributes reaches any class (Popen ran a shell command,
    # FileIO truncates a file); a class that is not a module or optimiser has other constructors
    run = _copy_shipped(tmp_path)
    marker = tmp_path / "PWNED"
    document = json.loads((run / "policy.json").read_text())
    document["parameters"]["features_extractor_class"] = {"__class__": name}
    document["parameters"]["features_extractor_kwargs"] = {"shell": True}
    (run / "policy.json").write_text(json.dumps(document))
    with pytest.raises(policy_io.PolicyFormatError, match="not a torch module or optimiser class defined in"):
        tuners.PolicyTuner.load(run)
    assert not marker.exists()


@pytest.mark.parametrize("key", ["observation_space", "action_space"])
def test_policy_json_spaces_must_be_boxes(tmp_path, key):
    run = _copy_shipped(tmp_path)
    document = json.loads((run / "policy.json").read_text())
    document["parameters"][key] = "echo hello"
    (run / "policy.json").write_text(json.dumps(document))
    with pytest.raises(policy_io.PolicyFormatError, match=f"parameters.{key} must be a Box"):
        tuners.PolicyTuner.load(run)


def _tiny_sb3_run(folder: Path) -> Path:
    """A genuine stable-baselines3 run folder (model.zip, vecnormalize.pkl), as trained before."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    from baselines import train

    env_kwargs = {"split": "train", **train.LEARNED_ACTION_RANGES}
    venv = VecNormalize(train.make_vec_env("ODV-ZPathILC-v0", 1, 0, env_kwargs), norm_reward=False)
    model = PPO("MlpPolicy", venv, n_steps=32, batch_size=32, n_epochs=1, seed=0, verbose=0,
                policy_kwargs={"net_arch": [16, 16], "log_std_init": -0.5})
    model.learn(64)
    folder.mkdir(parents=True)
    model.save(folder / "model.zip")
    venv.save(str(folder / "vecnormalize.pkl"))
    (folder / "config.json").write_text(json.dumps({"algo": "ppo", "env_id": "ODV-ZPathILC-v0",
                                                    "env_kwargs": env_kwargs}))
    venv.close()
    return folder


def test_a_trusted_sb3_run_converts_to_the_safe_format_with_identical_actions(tmp_path, capsys):
    run = _tiny_sb3_run(tmp_path / "old")
    out = tmp_path / "new"
    assert cli.main(["convert", str(run), "--out", str(out)]) == 2  # reading pickles needs the user's word
    assert "--trust-pickle" in capsys.readouterr().err and not out.exists()
    assert cli.main(["convert", str(run), "--out", str(out), "--trust-pickle", "--json"]) == 0
    captured = capsys.readouterr()
    assert json.loads(captured.out)["identical_actions"] is True and "warning: --trust-pickle" in captured.err
    assert sorted(p.name for p in out.iterdir()) == ["policy.json", "policy.pt", "vecnormalize.json"]
    with pytest.warns(UserWarning, match="with pickle"):
        original = sb3_runs.load_sb3_run(run, trust_pickle=True)
    converted = policy_io.load_policy(out)
    observations = sb3_runs.probe_observations(original, count=200, seed=7)
    assert np.array_equal(sb3_runs.act(original, observations), sb3_runs.act(converted, observations))
    assert converted.env_kwargs == {"gamma_range": [0.0, 2 ** 0.5], "t_l_range": [0.1, 1.0]}


def test_the_shipped_policies_are_in_the_safe_format_and_load():
    from baselines import selection

    runs = sorted(SHIPPED.glob("*/seed*"))
    variants = {r.parent.name for r in runs}
    assert {"ppo-shared", "ppo-per-axis"} <= variants <= {"ppo-shared", "ppo-per-axis", "ppo-shared-fine"}
    assert len(runs) == 5 * len(variants)
    assert not list(SHIPPED.rglob("*.zip")) and not list(SHIPPED.rglob("*.pkl"))
    for run in runs:
        tuner = tuners.PolicyTuner.load(run)
        assert tuner.name == "rl-ppo" and tuner.normalizer is not None
        # best/ (the checkpoint chosen on validation) carries the validation env's kwargs: the action
        # map (ranges, layout, centre) is the training env's
        expected = selection.variant_env_kwargs(run.parent.name.removeprefix("ppo-").removesuffix("-fine"), "validation")
        assert tuner.env_kwargs == {k: v for k, v in expected.items() if k != "split"}


def test_vecnormalize_statistics_round_trip_exactly_through_json(tmp_path):
    loaded = policy_io.load_policy(SHIPPED / "ppo-shared" / "seed0")
    state = policy_io.normalizer_state(loaded.normalizer)
    again = policy_io.frozen_normalizer(json.loads(json.dumps(state)), loaded.policy.observation_space,
                                        loaded.policy.action_space)
    assert np.array_equal(again.obs_rms.mean, loaded.normalizer.obs_rms.mean)
    assert np.array_equal(again.obs_rms.var, loaded.normalizer.obs_rms.var)
    obs = sb3_runs.probe_observations(loaded, count=16)
    assert np.array_equal(again.normalize_obs(obs), loaded.normalizer.normalize_obs(obs))
    buffer = io.StringIO(json.dumps(state))
    assert json.load(buffer)["clip_obs"] == 10.0
