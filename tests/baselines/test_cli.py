"""The command line speaks to people: a user error is one line naming what and where, with exit status
2 (`--debug` shows the traceback); counts of zero are refused by the parser; the benchmark without
its learned tuners is an error unless asked for; every JSON it prints or writes is strict."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")

from baselines import benchmark, cli, io  # noqa: E402

DOCS = Path(__file__).resolve().parents[2] / "docs"
SHIPPED_POLICY = benchmark.POLICIES_DIR / "ppo-shared" / "seed0"
"""A shipped learned tuner (benchmark v2's default-variant runs live beside it)."""


def strict_loads(text: str):
    """json.loads that rejects NaN and Infinity, as strict (RFC 8259) parsers do."""
    def refuse(constant):
        raise ValueError(f"not strict JSON: {constant}")
    return json.loads(text, parse_constant=refuse)


def _one_error_line(err: str, command: str) -> str:
    lines = [line for line in err.strip().splitlines() if line.startswith(f"odv-ilc {command}: error:")]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


# ---------------------------------------------------------------------------------- counts of zero


@pytest.mark.parametrize("argv", [
    ["evaluate", "--tuner", "paper", "--episodes", "0"],
    ["evaluate", "--tuner", "paper", "--iterations", "0"],
    ["train", "--checkpoint-freq", "0"],
    ["train", "--total-timesteps", "0"],
    ["train", "--n-envs", "0"],
    ["train", "--eval-freq", "0"],
    ["train", "--eval-episodes", "0"],
    ["benchmark", "--scenarios", "0"],
    ["benchmark", "--paper-episodes", "0"],
    ["benchmark", "--max-seeds", "0"],
    ["reproduce", "--iterations", "0"],
    ["reproduce", "--long-iterations", "0"],
    ["sweep", "tiny", "--num-cpus", "0"],
])
def test_counts_of_zero_are_refused_by_the_parser(argv, capsys):
    with pytest.raises(SystemExit) as exit_:
        cli.main(argv)
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and "must be >= 1, got 0" in err and argv[-2] in err, err


def test_max_seeds_zero_points_to_rules_only_and_bad_numbers_are_named(capsys):
    with pytest.raises(SystemExit):
        cli.main(["benchmark", "--max-seeds", "0"])
    assert "--rules-only" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli.main(["evaluate", "--tuner", "paper", "--episodes", "two"])
    assert "--episodes: must be a whole number >= 1, got 'two'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli.main(["evaluate", "--tuner", "paper", "--seed", "-1"])
    assert "--seed: must be >= 0" in capsys.readouterr().err
    with pytest.raises(ValueError, match="test_scenarios"):
        benchmark.BenchmarkConfig(test_scenarios=0)


# --------------------------------------------------------------------------- the learned tuners


def test_benchmark_without_its_policies_is_an_error_unless_rules_only(tmp_path, capsys):
    missing = tmp_path / "no-such-folder"
    assert cli.main(["benchmark", "--quick", "--policies", str(missing), "--out", str(tmp_path / "b")]) == 2
    line = _one_error_line(capsys.readouterr().err, "benchmark")
    assert str(missing) in line and "no learned tuners" in line and "train_policies.sh" in line
    empty = tmp_path / "empty"
    (empty / "ppo-shared" / "seed0").mkdir(parents=True)  # a folder, but no trained policy in it
    assert cli.main(["benchmark", "--quick", "--policies", str(empty), "--out", str(tmp_path / "b")]) == 2
    assert "no learned tuners" in capsys.readouterr().err
    assert cli.main(["benchmark", "--rules-only", "--policies", str(empty)]) == 2
    assert "takes no --policies" in capsys.readouterr().err
    assert not (tmp_path / "b").exists()

    out = tmp_path / "rules"
    out.mkdir()
    stale = out / ".benchmark.json.4194304.abcd1234.partial.json"  # a dead writer's: no pid is above 2**22
    stale.write_text("{")
    code = cli.main(["benchmark", "--rules-only", "--scenarios", "1", "--paper-episodes", "1", "--out", str(out),
                     "--json"])
    captured = capsys.readouterr()
    assert code == 0 and not stale.exists()
    document = strict_loads(captured.out)
    assert {r["tuner"] for r in document["rows"]} == {"pi-only", "pi-ff", "paper", "adaptive", "design",
                                                      "best-constant", "plain-update"}
    assert document["comparisons"] == [] and document["config"]["models"] == {}
    # Strict JSON in the file too: pi-only never halves its error, so iterations_to_half is null.
    written = strict_loads((out / "benchmark.json").read_text())
    pi_only = next(r for r in written["rows"] if r["tuner"] == "pi-only")
    assert pi_only["iterations_to_half"]["mean"] is None
    assert "| test | pi-only |" in (out / "benchmark.md").read_text()


# ------------------------------------------------------------------------------------ strict JSON


def test_json_output_and_files_are_strict(tmp_path, capsys):
    # PI only (gamma 0) never halves its error: iterations_to_half is NaN inside, null outside.
    assert cli.main(["evaluate", "--tuner", "constant:0,0", "--split", "paper", "--episodes", "1", "--iterations",
                     "2", "--json"]) == 0
    document = strict_loads(capsys.readouterr().out)
    assert document["iterations_to_half"]["mean"] is None and document["auc"]["mean"] > 0.9
    path = io.write_json(tmp_path / "x.json", {"nan": float("nan"), "inf": [float("inf"), -float("inf")], "ok": 1.5})
    assert strict_loads(path.read_text()) == {"nan": None, "inf": [None, None], "ok": 1.5}
    assert io.dumps({"a": (1, 2)}) == '{"a": [1, 2]}'


@pytest.mark.parametrize("name", ["benchmark/benchmark.json",
                                  "figures/reproduce.json"])
def test_the_shipped_json_documents_are_strict(name):
    strict_loads((DOCS / name).read_text())


# ------------------------------------------------------------------------------------ user errors


def test_a_missing_tuner_path_is_one_line(tmp_path, capsys):
    missing = tmp_path / "runs" / "ppo0"
    assert cli.main(["evaluate", "--tuner", str(missing), "--episodes", "1"]) == 2
    assert str(missing) in _one_error_line(capsys.readouterr().err, "evaluate")
    assert cli.main(["evaluate", "--tuner", str(tmp_path), "--episodes", "1"]) == 2  # a folder, but no policy
    assert "no trained policy in" in _one_error_line(capsys.readouterr().err, "evaluate")


@pytest.mark.parametrize("damage", ["truncate policy.pt", "truncate policy.json", "garble vecnormalize.json",
                                    "remove policy.pt"])
def test_a_damaged_model_is_one_line_naming_the_file(tmp_path, capsys, damage):
    run = tmp_path / "ppo0"
    shutil.copytree(SHIPPED_POLICY, run)
    verb, name = damage.split()
    file = run / name
    if verb == "truncate":
        file.write_bytes(file.read_bytes()[: file.stat().st_size // 2])
    elif verb == "garble":
        file.write_text(file.read_text().replace('"mean"', '"mean_"'))
    else:
        file.unlink()
    assert cli.main(["evaluate", "--tuner", str(run), "--episodes", "1"]) == 2
    assert str(file) in _one_error_line(capsys.readouterr().err, "evaluate")


def test_a_corrupt_best_constant_cache_is_one_line_naming_it(tmp_path, capsys):
    cache = tmp_path / "best.json"
    cache.write_text('{"key": ')
    assert cli.main(["evaluate", "--tuner", "best-constant", "--best-constant-cache", str(cache)]) == 2
    line = _one_error_line(capsys.readouterr().err, "evaluate")
    assert str(cache) in line and "not a valid JSON" in line


@pytest.mark.parametrize("command", [["benchmark", "--rules-only"], ["reproduce"],
                                     ["train", "--total-timesteps", "32", "--vec-env", "dummy"]])
def test_an_unwritable_out_is_one_line_before_any_work(tmp_path, capsys, command):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    out = blocker / "results"
    assert cli.main([*command, "--out", str(out)]) == 2
    line = _one_error_line(capsys.readouterr().err, command[0])
    assert str(blocker) in line


def test_a_bad_hyperparameter_file_is_one_line(tmp_path, capsys):
    bad = tmp_path / "ppo.yml"
    bad.write_text("ODV-ZPathILC-v0: [unclosed")
    assert cli.main(["train", "--hyperparams", str(bad), "--out", str(tmp_path / "run")]) == 2
    assert str(bad) in _one_error_line(capsys.readouterr().err, "train")
    assert cli.main(["train", "--hyperparams", str(tmp_path / "none.yml"), "--out", str(tmp_path / "run")]) == 2
    assert "none.yml" in _one_error_line(capsys.readouterr().err, "train")


@pytest.mark.parametrize("entry, message", [
    ('policy_kwargs: "dict(net_arch=[64,64]"', "policy_kwargs must be a literal or dict(...) of literals"),
    ('policy_kwargs: "dict(activation_fn=nn.ReLU)"', "no code is evaluated"),
    ("foo_bar: 3", "PPO takes no hyperparameter foo_bar (hyperparameters from"),
])
def test_a_bad_hyperparameter_entry_is_one_line_and_leaves_the_run_folder_usable(tmp_path, capsys, entry, message):
    bad = tmp_path / "ppo.yml"
    bad.write_text(f"ODV-ZPathILC-v0:\n  n_envs: 1\n  policy: MlpPolicy\n  {entry}\n")
    out = tmp_path / "run"
    assert cli.main(["train", "--hyperparams", str(bad), "--out", str(out), "--vec-env", "dummy",
                     "--total-timesteps", "8"]) == 2
    assert message in _one_error_line(capsys.readouterr().err, "train")
    assert not (out / "config.json").exists()  # a corrected file may start the run there


def test_debug_shows_the_traceback(tmp_path):
    missing = tmp_path / "nothing-here"
    with pytest.raises(FileNotFoundError, match="no trained policy"):
        cli.main(["--debug", "evaluate", "--tuner", str(missing)])
    with pytest.raises(FileNotFoundError):
        cli.main(["evaluate", "--tuner", str(missing), "--debug"])


def test_evaluate_names_the_env_a_shipped_track_policy_was_trained_on(capsys):
    # the shipped policies act on the track env (their action 0 is its centre): on ODV-ZPathILC-v0
    # they would mean other settings, so evaluate refuses them before any episode
    policy = Path(__file__).parents[2] / "baselines" / "policies" / "ppo-shared" / "seed0"
    assert cli.main(["evaluate", "--tuner", str(policy), "--episodes", "1", "--iterations", "2"]) == 2
    line = _one_error_line(capsys.readouterr().err, "evaluate")
    assert "trained on ODV-ZPathILCTrack-v0" in line and "--policies" in line


def test_tune_rules_checks_its_arguments_before_touching_the_cache(tmp_path, capsys):
    cache = tmp_path / "cache.json"
    cache.write_text('{"results": {}}')
    for bad in (["--families", "nope"], ["--tracks", "nowhere"]):
        assert cli.main(["tune-rules", "--out", str(cache), "--overwrite", *bad]) == 2
        line = _one_error_line(capsys.readouterr().err, "tune-rules")
        assert bad[1] in line and "unknown track or family" in line
        assert cache.read_text() == '{"results": {}}'  # --overwrite replaces the cache, never deletes it first
    cache.write_text("[1, 2]")
    assert cli.main(["tune-rules", "--out", str(cache), "--families", "constant", "--tracks", "short"]) == 2
    assert "not a tuned-rules cache" in _one_error_line(capsys.readouterr().err, "tune-rules")
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    assert cli.main(["tune-rules", "--out", str(blocker / "t.json"), "--families", "constant"]) == 2
    assert str(blocker) in _one_error_line(capsys.readouterr().err, "tune-rules")
    assert cli.main(["tune-rules", "--out", str(tmp_path), "--families", "constant"]) == 2
    assert "is a folder" in _one_error_line(capsys.readouterr().err, "tune-rules")


def test_the_command_pins_blas_to_one_thread_before_numpy_loads_and_importing_it_does_not():
    # A BLAS reduction's order follows its thread count: the norm-optimal reference gave other last
    # digits with --workers 1 (this process) than in the (pinned) workers before. Importing the
    # command line from one's own code must leave the process's threads alone.
    import os
    import subprocess
    import sys

    spy = ("import os, sys\n"
           "class Spy:\n"
           "    def find_spec(self, name, path=None, target=None):\n"
           "        if name == 'numpy':\n"
           "            print('numpy', os.environ.get('OPENBLAS_NUM_THREADS'), os.environ.get('OMP_NUM_THREADS'))\n"
           "sys.meta_path.insert(0, Spy())\n")
    env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")}

    def first_line(code: str) -> list[str]:
        run = subprocess.run([sys.executable, "-c", spy + code], env=env, capture_output=True, text=True)
        return run.stdout.splitlines()[0].split()

    assert first_line("sys.argv = ['odv-ilc', '--help']\nfrom baselines.entry import main\nmain()") == ["numpy", "1", "1"]
    assert first_line("import baselines.cli") == ["numpy", "None", "None"]
