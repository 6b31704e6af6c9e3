"""Benchmark protocol v2: no training or selection code can read `test`; the splits keep their gaps."""

from __future__ import annotations

import ast
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from odv_env import scenarios as sc
from odv_env import splits

ROOT = Path(__file__).resolve().parents[2]
SELECTION_MODULES = ("baselines/train.py", "baselines/selection.py", "baselines/tuning.py", "baselines/rules.py")
"""The code of training and selection: none of it may name the test split."""


def test_a_sealed_split_cannot_be_read_here_or_in_a_subprocess():
    sc.make_scenario("test", 0)  # readable outside training and selection
    with splits.sealed("test"):
        with pytest.raises(splits.SealedSplitError, match="sealed"):
            sc.make_scenario("test", 1)
        sc.make_scenario("validation", 1)  # the others stay readable
        code = "from odv_env import scenarios as sc\ntry:\n    sc.make_scenario('test', 2)\nexcept PermissionError:\n" \
               "    raise SystemExit(7)\n"
        assert subprocess.run([sys.executable, "-c", code], cwd=ROOT).returncode == 7
    sc.make_scenario("test", 1)  # unsealed on exit
    assert "test" not in splits.sealed_splits()


def test_no_training_or_selection_module_names_the_test_split():
    """Every "test" literal there is an argument of sealed()/seal(): the code that forbids reading it."""
    for name in SELECTION_MODULES:
        tree = ast.parse((ROOT / name).read_text())
        sealing = {id(arg) for node in ast.walk(tree) if isinstance(node, ast.Call)
                   and getattr(node.func, "id", getattr(node.func, "attr", None)) in ("sealed", "seal")
                   for arg in node.args}
        literals = [node for node in ast.walk(tree) if isinstance(node, ast.Constant) and node.value == "test"
                    and id(node) not in sealing]
        assert not literals, f"{name} names the 'test' split (line {literals[0].lineno if literals else 0})"


def test_training_runs_with_test_sealed(tmp_path, monkeypatch):
    pytest.importorskip("stable_baselines3")
    from baselines import train

    seen = []

    def spy(config, *args):
        seen.append(splits.sealed_splits())
        with pytest.raises(splits.SealedSplitError):
            sc.make_scenario("test", 0)
        return {"ok": True}

    monkeypatch.setattr(train, "_train", spy)
    config = train.TrainConfig(algo="ppo", out=str(tmp_path / "run"), total_timesteps=8)
    assert train.train(config) == {"ok": True} and "test" in seen[0]
    assert "test" not in splits.sealed_splits()
    # and a run told to evaluate on test fails at once instead of reading it
    bad = train.TrainConfig(algo="ppo", out=str(tmp_path / "bad"), total_timesteps=16, n_envs=1, eval_freq=8,
                            n_eval_episodes=1,
                            eval_env_kwargs={"split": "te" + "st"}, hyperparams={
                                **train.load_hyperparams("ppo", "ODV-ZPathILC-v0"), "n_steps": 8, "batch_size": 8})
    monkeypatch.undo()
    with pytest.raises(splits.SealedSplitError):
        train.train(bad, progress_bar=False)


def test_rule_tuning_runs_with_test_sealed(monkeypatch, tmp_path):
    from baselines import tuning

    def peek(*args, **kwargs):
        sc.make_scenario("te" + "st", 0)

    monkeypatch.setattr(tuning, "tune_family", peek)
    with pytest.raises(splits.SealedSplitError):
        tuning.tune_rules(("short",), ("constant",), out=tmp_path / "t.json")


def test_the_training_default_evaluates_on_validation():
    from baselines import selection, train

    assert train.TrainConfig(algo="ppo").eval_env_kwargs["split"] == "validation"
    assert selection.variant_env_kwargs("shared", "validation")["split"] == "validation"


# ------------------------------------------------------------------------------------- the splits

AXES = ("duration_s", "speed_m_s", "corner_deg", "radius_m", "travel_spin_deg_s", "spin_in_place_deg_s",
        "factor_log", "noise_factor", "markov_time_constant_s", "markov_ratio")


def _gap(a, b) -> float:
    """Smallest distance between any band of a and any band of b (negative: they overlap)."""
    return min(max(lo_b - hi_a, lo_a - hi_b) for lo_a, hi_a in a for lo_b, hi_b in b)


@pytest.mark.parametrize("group", ["test-interp", "test-extrap", "stress"])
def test_held_out_ranges_keep_a_buffer_from_train_on_every_axis(group):
    train, held = splits.SPLIT_RANGES["train"], splits.SPLIT_RANGES[group]
    for axis in AXES:
        gap = _gap(getattr(train, axis), getattr(held, axis))
        if group == "stress" and axis == "corner_deg":
            continue  # corners cannot pass 180 deg: stress is sharper through its shorter commands instead
        assert gap > 0.0, (group, axis, gap)
    assert not set(train.n_commands) & set(held.n_commands)
    if group == "stress":
        assert held.min_command_s < train.min_command_s


def test_interp_axes_lie_inside_trains_envelope_and_extrap_axes_beyond_it():
    train, interp, extrap = (splits.SPLIT_RANGES[k] for k in ("train", "test-interp", "test-extrap"))
    for axis in AXES:
        lo, hi = min(b[0] for b in getattr(train, axis)), max(b[1] for b in getattr(train, axis))
        assert all(lo < b[0] and b[1] < hi for b in getattr(interp, axis)), axis
    for axis in ("duration_s", "factor_log", "noise_factor"):
        assert min(b[0] for b in getattr(extrap, axis)) > max(b[1] for b in getattr(train, axis)), axis
    assert min(extrap.n_commands) > max(train.n_commands)


def test_validation_is_trains_distribution_with_other_draws_and_test_has_two_groups():
    assert splits.SPLIT_RANGES["validation"] == splits.SPLIT_RANGES["train"]
    assert sc.make_scenario("validation", 0).script != sc.make_scenario("train", 0).script
    assert [sc.make_scenario("test", i).group for i in range(4)] == ["interp", "extrap", "interp", "extrap"]
    assert len(set(splits.ENTROPY.values())) == len(splits.ENTROPY)


def test_stress_scenarios_start_finite_and_below_the_divergence_limit():
    import odv_env

    for i in range(12):
        s = sc.make_scenario("stress", i)
        r = odv_env.simulate_pass(s.trajectory(), None, s.config, seed=i)
        assert np.all(np.isfinite(r.true_pose)) and np.max(np.abs(r.error[:, :2])) < 4.0, s.name


def test_shift_events_are_fixed_per_scenario_and_train_magnitudes_stay_below_tests():
    a, b = splits.scenario_shift("test", 3, 20), splits.scenario_shift("test", 3, 20)
    assert a == b and 5 <= a.at_pass <= 15
    for kind in splits.SHIFT_KINDS:
        lo, hi = splits.SHIFT_MAGNITUDES["in"][kind]
        out_lo, out_hi = splits.SHIFT_MAGNITUDES["out"][kind]
        assert hi < out_lo or out_hi < lo, kind
    assert math.isclose(splits.scenario_shift("validation", 0, 20).factor,
                        splits.scenario_shift("validation", 0, 20).factor)
