"""odv_env.wrappers.TrialToTrial: the per-pass protocol, a user's own plant, and equality with
ODV-ZPathILC-v0's fast path."""

from __future__ import annotations

import importlib.util
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env

import ilc
import odv_env  # noqa: F401  (registers the ids)
from odv_env.wrappers import TrialToTrial

EXAMPLE = Path(__file__).resolve().parents[2] / "docs" / "examples" / "linear_plant.py"
_spec = importlib.util.spec_from_file_location("linear_plant", EXAMPLE)
linear_plant = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(linear_plant)
LinearPlantPass = linear_plant.LinearPlantPass  # the docs page's example plant, tested as shipped


def plant_env(**kwargs) -> TrialToTrial:
    return TrialToTrial(LinearPlantPass(), advance=5, **kwargs)


def test_check_env_passes_on_the_wrapped_plant_with_warnings_as_errors():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(plant_env(iterations=3), skip_render_check=True)


def test_the_papers_rule_learns_on_a_users_plant():
    env = plant_env(iterations=8)
    obs, info = env.reset(seed=4)
    rule = ilc.PaperRule(N=40, advance=5, edge="fitted")  # the env's constrained update uses fitted ends
    for _ in range(8):
        env.step(env.settings_to_action(*_gamma_t_l(rule.next_settings(env.history))))
    sigma = env.history.sigma
    # N = 40 (T_L = 0.195 s) is wide for this 2 s pass, so it learns less than on the vehicle, but it learns
    assert np.all(sigma[-1] < 0.6 * sigma[0]) and obs.shape == env.observation_space.shape
    assert set(env.history[-1].settings.as_dict()) >= {"gamma", "t_l", "advance"}
    assert info["noise_seed"] == env.env.unwrapped._noise_seed  # the inner reset info reaches the outer


def _gamma_t_l(settings: ilc.Settings) -> tuple[float, float]:
    return float(settings.gamma[0]), float(settings.t_l[0])


def test_a_constant_learns_and_the_same_seed_gives_the_same_episode():
    runs = []
    for _ in range(2):
        env = plant_env(iterations=5)
        env.reset(seed=9)
        for _ in range(5):
            env.step(env.settings_to_action(0.4, 0.05))
        runs.append(env.history.sigma)
    np.testing.assert_array_equal(runs[0], runs[1])
    assert np.all(runs[0][-1] < runs[0][0])


def test_a_few_hundred_steps_of_ppo_train_and_act_on_the_wrapped_plant():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO

    env = plant_env(iterations=5)
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=32, n_epochs=2, seed=0, device="cpu", verbose=0)
    model.learn(total_timesteps=192)
    obs, _ = env.reset(seed=1)
    done = False
    while not done:
        action, _ = model.predict(obs, deterministic=True)
        obs, reward, terminated, truncated, info = env.step(action)
        assert np.isfinite(reward) and obs in env.observation_space
        done = terminated or truncated
    assert info["iteration"] == 5 or info["diverged"]


def test_a_missing_protocol_key_is_named():
    class NoFeedback(LinearPlantPass):
        def step(self, action):
            obs, reward, terminated, truncated, info = super().step(action)
            del info["u_fb"]
            return obs, reward, terminated, truncated, info

    with pytest.raises(ValueError, match="no 'u_fb'"):
        TrialToTrial(NoFeedback()).reset(seed=0)

    class Discrete(gym.Env):
        action_space = spaces.Discrete(2)
        observation_space = spaces.Box(0, 1, (1,))

    with pytest.raises(ValueError, match="bounded 1-D Box"):
        TrialToTrial(Discrete())


def test_a_trial_that_runs_longer_than_the_first_is_refused():
    class Growing(LinearPlantPass):
        def reset(self, *, seed=None, options=None):
            self.n = 200 + 10 * (options or {}).get("trial", 0)
            self.reference = np.zeros((self.n, 2))
            return super().reset(seed=seed, options=options)

    env = TrialToTrial(Growing(), advance=5)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="ran longer"):
        env.step(env.settings_to_action(0.5, 0.05))


@pytest.mark.parametrize("update", ["constrained", "paper"])
def test_wrapping_odv_zpath_gives_the_fast_paths_sigma_sequence(update):
    """ODV-ZPathILC-v0 is TrialToTrial(ODV-ZPath-v0): same seed and settings, same σ (to 1e-9)."""
    k = 3
    fast = gym.make("ODV-ZPathILC-v0", iterations=k, update=update)
    slow = TrialToTrial(gym.make("ODV-ZPath-v0"), iterations=k, update=update)
    assert slow.observation_space == fast.observation_space and slow.action_space == fast.action_space
    obs_f, info_f = fast.reset(seed=5)
    obs_s, info_s = slow.reset(seed=5)
    assert info_s == info_f
    for i in range(k):
        action = fast.unwrapped.settings_to_action(0.5 if i == 0 else 0.25, 0.295)
        out_f, out_s = fast.step(action), slow.step(action)
        np.testing.assert_allclose(out_s[0], out_f[0], rtol=1e-6, atol=1e-6)  # float32 observations
        assert out_s[1] == pytest.approx(out_f[1], rel=1e-9, abs=1e-12)
        assert out_s[2:4] == out_f[2:4]
    np.testing.assert_allclose(slow.history.sigma, fast.unwrapped.history.sigma, rtol=1e-9, atol=0)
    np.testing.assert_allclose(slow.history[-1].u_ff, fast.unwrapped.history[-1].u_ff, rtol=0, atol=1e-9)


def test_check_env_passes_on_the_wrapped_odv_zpath():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(TrialToTrial(gym.make("ODV-ZPath-v0", split="test"), iterations=2), skip_render_check=True)


def test_evaluate_and_benchmark_take_another_plant(capsys, tmp_path):
    import json

    from baselines import benchmark, cli

    spec = f"{EXAMPLE}:make"
    assert cli.main(["evaluate", "--env", spec, "--tuner", "paper", "--episodes", "2", "--iterations", "3",
                     "--json"]) == 0
    document = json.loads(capsys.readouterr().out)
    assert document["split"] == "custom" and document["env"] == spec and len(document["episodes"]) == 2
    assert set(document["episodes"][0]["settings"][0]) >= {"gamma", "t_l"}
    config = benchmark.BenchmarkConfig(test_scenarios=1, iterations=2, best_constant_episodes=1, rules_only=True,
                                       env=spec)
    result = benchmark.run_benchmark(config)
    rows = {r["tuner"]: r for r in result["rows"]}
    assert set(rows) == {"pi-only", *benchmark.RULES} and {r["split"] for r in rows.values()} == {"custom"}
    assert rows["pi-only"]["final_sigma"]["mean"] == pytest.approx(1.0, abs=0.05)
