"""`odv-ilc --help`'s description is a whole sentence, and `odv-ilc convert` takes a plain
stable-baselines3 model.zip (no config.json beside it) with `--algo`."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from baselines import cli


def test_the_help_description_is_the_docstrings_first_paragraph_in_one_line(capsys):
    parser = cli.build_parser()
    description = parser.description
    assert "\n" not in description and description.endswith(".")
    assert description.startswith("The `odv-ilc` command line: reproduce the paper") and "numpy" not in description
    with pytest.raises(SystemExit):
        cli.main(["--help"])
    assert "benchmark learned tuners" in " ".join(capsys.readouterr().out.split())


def test_every_subcommands_help_opens_with_what_it_is_for(capsys):
    subcommands = next(a for a in cli.build_parser()._actions if a.dest == "command")
    assert len(subcommands.choices) == 8
    helps = {c.dest: c.help for c in subcommands._choices_actions}
    for name, parser in subcommands.choices.items():
        assert parser.description == helps[name] and parser.description, name
    with pytest.raises(SystemExit):
        cli.main(["convert", "--help"])
    assert "convert a stable-baselines3 run" in " ".join(capsys.readouterr().out.split())


def _plain_sb3_model(folder: Path) -> Path:
    """A stable-baselines3 PPO model.zip alone, as stable-baselines3 itself saves one (untrained: the
    conversion checks actions, not skill)."""
    pytest.importorskip("stable_baselines3")
    import gymnasium as gym
    from stable_baselines3 import PPO

    import odv_env  # noqa: F401  (registers the ids)

    env = gym.make("ODV-ZPathILC-v0", split="train")
    model = PPO("MlpPolicy", env, n_steps=32, batch_size=32, n_epochs=1, seed=0, verbose=0,
                policy_kwargs={"net_arch": [8, 8]})
    folder.mkdir(parents=True)
    model.save(folder / "model.zip")
    env.close()
    return folder / "model.zip"


def test_convert_takes_a_plain_model_zip_with_algo(tmp_path, capsys):
    from baselines import policy_io, sb3_runs

    model = _plain_sb3_model(tmp_path / "plain")
    # no config.json: the algorithm is unknown, and the error says how to name it
    assert cli.main(["convert", str(model), "--trust-pickle", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "--algo" in err and "config.json" in err and "Traceback" not in err
    assert not (tmp_path / "x" / "policy.json").exists()

    out = tmp_path / "safe"
    assert cli.main(["convert", str(model), "--trust-pickle", "--algo", "ppo", "--out", str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["algo"] == "ppo" and report["identical_actions"] is True
    converted = policy_io.load_policy(out)
    with pytest.warns(UserWarning, match="with pickle"):
        original = sb3_runs.load_sb3_run(model, trust_pickle=True, algo="ppo")
    observations = sb3_runs.probe_observations(original, count=16)
    assert np.array_equal(sb3_runs.act(original, observations), sb3_runs.act(converted, observations))
    assert converted.env_id == "ODV-ZPathILC-v0" and converted.env_kwargs == {}

    # evaluate has no --algo: its error points to convert, a command that takes one
    assert cli.main(["evaluate", "--tuner", str(model), "--trust-pickle", "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert "odv-ilc convert" in err and "--algo ALGO" in err and "Traceback" not in err

    # without --out, a model .zip converts into its own folder
    assert cli.main(["convert", str(model), "--trust-pickle", "--algo", "ppo"]) == 0
    capsys.readouterr()
    assert (model.parent / "policy.json").is_file()


def test_convert_checks_algo_against_the_runs_config_json(tmp_path, capsys):
    model = _plain_sb3_model(tmp_path / "run")
    (model.parent / "config.json").write_text(json.dumps({"algo": "ppo", "env_id": "ODV-ZPathILC-v0"}))
    assert cli.main(["convert", str(model.parent), "--trust-pickle", "--algo", "sac"]) == 2
    err = capsys.readouterr().err
    assert "'ppo'" in err and "--algo says 'sac'" in err and not (model.parent / "policy.json").exists()
    with pytest.raises(SystemExit):  # a name no algorithm has: argparse's choices refuse it
        cli.main(["convert", str(model.parent), "--trust-pickle", "--algo", "nope"])
    assert "invalid choice" in capsys.readouterr().err
