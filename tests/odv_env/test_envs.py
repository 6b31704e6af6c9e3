"""The Gymnasium environments: API conformance, determinism, agreement with the simulator and with
ilc.run, action checks, divergence, scenarios and options, rendering, vector environments."""

from __future__ import annotations

import subprocess
import sys
import warnings

import matplotlib

matplotlib.use("Agg")  # no screen in the tests; "human" rendering must then stay silent

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from gymnasium.utils.env_checker import check_env  # noqa: E402

import ilc  # noqa: E402
import odv_env  # noqa: E402
from odv_env.envs import ENV_IDS  # noqa: E402

ZPATH, ILC = "ODV-ZPath-v0", "ODV-ZPathILC-v0"
PAPER_T_L = (60 - 1) * 0.01 / 2  # the paper's boxcar N = 60 as ilc.LSI2's T_L


def paper_actions(env: gym.Env, k: int) -> list[np.ndarray]:
    u = env.unwrapped
    return [u.settings_to_action(0.5 if i == 0 else 0.25, PAPER_T_L, 40) for i in range(k)]


# ------------------------------------------------------------------ API conformance


@pytest.mark.parametrize("env_id,kwargs", [(ZPATH, {}), (ZPATH, {"split": "train"}), (ILC, {"iterations": 3}),
                                           (ILC, {"iterations": 2, "per_axis": True, "learn_advance": True,
                                                  "split": "test"})])
def test_check_env_passes_with_warnings_as_errors(env_id, kwargs):
    assert env_id in ENV_IDS
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = gym.make(env_id, **kwargs)
        check_env(env.unwrapped)  # also makes and renders every declared render mode
        env.close()


@pytest.mark.parametrize("kwargs", [{"iterations": 3}, {"horizon": (2, 5), "shift_probability": 1.0,
                                                        "centre": (0.53, 0.15), "split": "train"}])
def test_check_env_passes_on_the_track_env_with_warnings_as_errors(kwargs):
    from odv_env.tracks import TRACK_ENV_ID, TrackEnv, make_track_env

    assert TRACK_ENV_ID in gym.registry and gym.spec(TRACK_ENV_ID).vector_entry_point
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # the track env is a wrapper by design (over ODV-ZPathILC-v0): the checker's advice to check
        # the unwrapped env instead is the one warning that does not apply
        warnings.filterwarnings("ignore", message=".*different from the unwrapped version")
        env = make_track_env(**kwargs)
        assert isinstance(env, TrackEnv)
        check_env(env)
        env.close()


def test_every_registered_id_is_covered_and_makes_through_the_module_prefix_the_track_id_too():
    assert set(ENV_IDS) == {ZPATH, ILC} and all(i in gym.registry for i in ENV_IDS)
    assert type(gym.make(ZPATH).unwrapped) is odv_env.ZPathEnv
    assert type(gym.make(ILC).unwrapped) is odv_env.ZPathILCEnv
    code = ("import gymnasium as gym, numpy as np\n"
            "env = gym.make('odv_env:ODV-ZPath-v0'); env.reset(seed=0); env.step(np.zeros(3, np.float32))\n"
            "env = gym.make('odv_env:ODV-ZPathILC-v0', iterations=1); env.reset(seed=0)\n"
            "print(env.step(env.action_space.sample())[3])\n"
            "import sys; assert 'odv_env.tracks' not in sys.modules\n"  # the track id too, by importing odv_env
            "track = gym.make('ODV-ZPathILCTrack-v0', iterations=1); track.reset(seed=0)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "True"  # K = 1: truncated after one update


def test_spaces_are_float32_boxes_with_finite_bounds():
    for env_id in ENV_IDS:
        env = gym.make(env_id)
        for space in (env.observation_space, env.action_space):
            assert space.dtype == np.float32 and np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))
        assert np.all(env.action_space.low == -1) and np.all(env.action_space.high == 1)
    assert gym.make(ZPATH).observation_space.shape == (19,)
    assert gym.make(ILC).observation_space.shape == (25,)
    assert gym.make(ILC).action_space.shape == (2,)
    assert gym.make(ILC, per_axis=True).action_space.shape == (6,)
    assert gym.make(ILC, per_axis=True, learn_advance=True).action_space.shape == (9,)
    assert gym.make(ILC, learn_advance=True).action_space.shape == (3,)


# ------------------------------------------------------------------ ODV-ZPath-v0


def run_zpath(seed: int, actions: np.ndarray, **kwargs):
    env = gym.make(ZPATH, **kwargs)
    obs, info = env.reset(seed=seed)
    out = [(obs, 0.0, False, info)]
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        assert not truncated
        out.append((obs, reward, terminated, info))
    return env, out


def test_zpath_same_seed_same_episode_other_seed_other_noise():
    actions = np.random.default_rng(0).uniform(-0.3, 0.3, (300, 3)).astype(np.float32)
    _, a = run_zpath(7, actions, split="train")
    _, b = run_zpath(7, actions, split="train")
    _, c = run_zpath(8, actions, split="train")
    for (oa, ra, _, ia), (ob, rb, _, ib) in zip(a, b):
        np.testing.assert_array_equal(oa, ob)
        assert ra == rb
        np.testing.assert_array_equal(ia["error"], ib["error"])
    assert a[0][3]["noise_seed"] == b[0][3]["noise_seed"] != c[0][3]["noise_seed"]
    assert a[0][3]["scenario"] == b[0][3]["scenario"]


def test_zpath_stepping_through_a_pass_equals_the_whole_pass_call():
    env = gym.make(ZPATH)
    u = env.unwrapped
    _, info = env.reset(seed=3)
    n = u.trajectory.n
    t = u.trajectory.t[:, None]
    # a smooth feedforward near the reference velocity plus a bit of noise: a pass an agent could make
    u_ff_wanted = 0.9 * u.trajectory.velocity + 0.05 * np.sin(t * np.array([1.0, 2.0, 3.0]))
    actions = u.u_ff_to_action(u_ff_wanted)
    rewards, terminated = [], False
    for k, a in enumerate(actions):
        assert not terminated
        obs, reward, terminated, _, step_info = env.step(a)
        rewards.append(reward)
    assert terminated and len(rewards) == n == 3001
    stepped = u.pass_result()
    applied = np.array([u.action_to_u_ff(a) for a in actions])
    whole = odv_env.simulate_pass(u.trajectory, applied, u.scenario.config, seed=info["noise_seed"])
    for name in ("pose", "true_pose", "error", "u_fb", "u_ff", "command", "wheel_angle", "wheel_speed"):
        np.testing.assert_array_equal(getattr(stepped, name), getattr(whole, name), err_msg=name)
    # the last step's observation, info and reward are that pass's numbers
    np.testing.assert_array_equal(step_info["error"], whole.error[-1])
    np.testing.assert_array_equal(obs[:3], whole.error[-1].astype(np.float32))
    assert obs[-1] == 1.0
    scale = np.array(odv_env.envs.zpath.ERROR_SCALE)
    np.testing.assert_allclose(rewards, -np.sum((whole.error / scale) ** 2, axis=1), rtol=1e-12)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(actions[0])


def test_zpath_observation_layout():
    env = gym.make(ZPATH)
    u = env.unwrapped
    obs, _ = env.reset(seed=0)
    ref_v = u.trajectory.velocity
    np.testing.assert_array_equal(obs[:3], 0.0)
    np.testing.assert_allclose(obs[3:12], np.concatenate([ref_v[0], ref_v[20], ref_v[50]]), rtol=1e-6)
    assert obs[-1] == 0.0
    for _ in range(30):
        obs, _, _, _, info = env.step(np.zeros(3, np.float32))
    r = u.pass_result()
    k = 29
    np.testing.assert_allclose(obs[:3], r.error[k], rtol=1e-6)
    np.testing.assert_allclose(obs[3:12], np.concatenate([ref_v[k + 1], ref_v[k + 21], ref_v[k + 51]]), rtol=1e-6)
    np.testing.assert_allclose(obs[12:15], (r.pose[k] - r.pose[k - 10]) / 0.1, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(obs[18], (k + 1) / u.trajectory.n, rtol=1e-6)
    assert info["t"] == pytest.approx(0.29)


@pytest.mark.parametrize("env_id", ENV_IDS)
@pytest.mark.parametrize("bad,match", [(np.nan, "finite"), (np.inf, "finite"), (1.5, "outside"), (-1.01, "outside")])
def test_nan_infinite_and_out_of_space_actions_get_clear_errors(env_id, bad, match):
    env = gym.make(env_id)
    env.reset(seed=0)
    action = np.zeros(env.action_space.shape, np.float32)
    action[-1] = bad
    with pytest.raises(ValueError, match=match) as e:
        env.step(action)
    assert "action" in str(e.value)
    with pytest.raises(ValueError, match="action"):
        env.step(np.zeros(env.action_space.shape[0] + 1, np.float32))
    with pytest.raises(ValueError, match="action"):
        env.step("fast")
    obs, *_ = env.step(np.zeros(env.action_space.shape, np.float32))  # the failed calls changed nothing
    assert obs in env.observation_space


def test_zpath_options_and_kwargs_choose_the_script_and_the_vehicle():
    env = gym.make(ZPATH)
    quiet = odv_env.SimConfig(sensor=odv_env.SensorParams(position_noise_m=0.0, orientation_noise_rad=0.0))
    _, info = env.reset(seed=0, options={"script": "translate(5,0,1);", "config": quiet})
    assert env.unwrapped.trajectory.n == 501 and env.unwrapped.scenario.config == quiet
    assert info["scenario"] == "paper+custom"
    _, info = env.reset(options={"split": "test", "scenario": 3})
    assert info["scenario"] == "test-3"
    _, info = env.reset()  # options hold for one episode only
    assert info["scenario"] == "paper"
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(options={"mass": 3})
    env = gym.make(ZPATH, split="train", scenario=7)
    assert env.reset(seed=0)[1]["scenario"] == "train-7"
    names = {gym.make(ZPATH, split="train").reset(seed=s)[1]["scenario"] for s in range(4)}
    assert len(names) == 4  # drawn from np_random
    assert gym.make(ZPATH, split="validation", scenario=2).reset(seed=0)[1]["scenario"] == "validation-2"
    with pytest.raises(ValueError, match="split"):
        gym.make(ZPATH, split="valid")


def test_rendering_rgb_array_and_human():
    for env_id, shape in ((ZPATH, (480, 480, 3)), (ILC, (480, 960, 3))):
        env = gym.make(env_id, render_mode="rgb_array", **({"iterations": 1} if env_id == ILC else {}))
        env.reset(seed=0)
        env.step(env.action_space.sample())
        frame = env.render()
        assert frame.dtype == np.uint8 and frame.shape == shape and frame.std() > 0
        env.close()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = gym.make(ZPATH, render_mode="human")
        env.reset(seed=0)
        for _ in range(5):
            env.step(env.action_space.sample())
        assert env.render() is None
        env.close()


# ------------------------------------------------------------------ ODV-ZPathILC-v0


@pytest.mark.parametrize("update, edge", [("constrained", "fitted"), ("paper", "odd")])
def test_ilc_env_with_the_paper_settings_reproduces_ilc_run_with_the_paper_rule(update, edge):
    """One loop: the environment's episode is ilc.run with the environment's own learning step."""
    k = 5
    env = gym.make(ILC, iterations=k, update=update)
    obs, info = env.reset(seed=11)
    infos = [info]
    for a in paper_actions(env, k):
        obs, reward, terminated, truncated, info = env.step(a)
        infos.append(info)
    assert truncated and not terminated
    u = env.unwrapped
    rule = ilc.PaperRule(edge=edge)
    history = ilc.run(odv_env.Trial(u.trajectory, u.scenario.config, seed=infos[0]["noise_seed"]), rule,
                      k, shape=(u.trajectory.n, 3), learner=u.learner(u.scenario.config))
    assert not history.diverged
    np.testing.assert_allclose(np.array(u.sigmas), history.sigma, rtol=1e-12, atol=0)
    np.testing.assert_array_equal(u.history.sigma, history.sigma)
    np.testing.assert_array_equal(u.pass_result().error, history[-1].error)
    assert [i["sigma"]["x"] for i in infos] == history.sigma[:, 0].tolist()
    assert infos[1]["settings"] == rule.next_settings(history[:1]).as_dict()
    assert infos[2]["settings"] == rule.next_settings(history[:2]).as_dict()
    # and it learns, as in Table 1
    assert history.sigma[-1, 0] < 0.5 * history.sigma[0, 0]
    np.testing.assert_allclose(reward, -np.mean(np.log(history.sigma[-1] / history.sigma[0])), rtol=1e-12)


def test_paper_update_is_the_unconstrained_paper_loop():
    """update="paper" is exactly ilc.run with the paper's rule and no constraint (the reproduction's loop)."""
    env = gym.make(ILC, iterations=3, update="paper")
    obs, info = env.reset(seed=3)
    for a in paper_actions(env, 3):
        env.step(a)
    u = env.unwrapped
    history = ilc.run(odv_env.Trial(u.trajectory, u.scenario.config, seed=info["noise_seed"]), ilc.PaperRule(), 3,
                      shape=(u.trajectory.n, 3))
    np.testing.assert_array_equal(u.history.sigma, history.sigma)
    assert not u.learner(u.scenario.config).constrained


def test_ilc_action_mapping_is_exact_for_the_paper_settings_and_round_trips():
    env = gym.make(ILC).unwrapped
    a = env.settings_to_action(0.5, PAPER_T_L)
    np.testing.assert_array_equal(a, np.array([-0.5, -0.41], np.float32))
    s = env.action_to_settings(a)
    assert s.gamma.tolist() == [0.5] * 3 and s.advance.tolist() == [40] * 3
    assert s.filter == "filtfilt" and s.passes == 2
    assert s.law().update(np.zeros((200, 3)), np.ones((200, 3))).shape == (200, 3)
    assert all(ilc.boxcar_length(t) == 60 for t in s.t_l)  # ilc.LSI2's boxcar length
    assert env.action_to_settings(env.settings_to_action(0.25, PAPER_T_L, 40)).gamma.tolist() == [0.25] * 3
    lo = env.action_to_settings(-np.ones(2, np.float32))
    hi = env.action_to_settings(np.ones(2, np.float32))
    assert lo.gamma[0] == 0.0 and lo.t_l[0] == 0.0 and hi.gamma[0] == 2.0 and hi.t_l[0] == 1.0
    with pytest.raises(ValueError, match="gamma"):
        env.settings_to_action(2.5, PAPER_T_L)
    with pytest.raises(ValueError, match="t_l"):
        env.settings_to_action(0.5, 1.5)
    with pytest.raises(ValueError, match="advance is fixed"):
        env.settings_to_action(0.5, PAPER_T_L, 30)
    with pytest.raises(ValueError, match="shared"):
        env.settings_to_action([0.5, 0.4, 0.3], PAPER_T_L)

    per = gym.make(ILC, per_axis=True, learn_advance=True, filter="eq4").unwrapped
    a = per.settings_to_action([0.5, 0.25, 1.0], [0.1, 0.2, 0.3], [0, 40, 100])
    s = per.action_to_settings(a)
    np.testing.assert_array_equal(s.gamma, [0.5, 0.25, 1.0])
    np.testing.assert_allclose(s.t_l, [0.1, 0.2, 0.3], rtol=1e-12)
    np.testing.assert_array_equal(s.advance, [0, 40, 100])
    assert s.filter == "eq4" and s.passes == 1


def test_ilc_env_same_seed_same_episode_and_the_observation_layout():
    def episode(seed):
        env = gym.make(ILC, iterations=3, split="train")
        env.action_space.seed(0)
        out = [env.reset(seed=seed)]
        for _ in range(3):
            out.append(env.step(env.action_space.sample()))
        return env, out

    env, a = episode(4)
    _, b = episode(4)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x[0], y[0])
        assert x[1:] == y[1:]
    obs0, info0 = a[0]
    u = env.unwrapped
    assert u.observation_space.contains(obs0)
    np.testing.assert_array_equal(obs0[3:9], 0.0)  # no change yet, ratio 1
    np.testing.assert_array_equal(obs0[12:24], 0.0)  # u_ff = 0, no settings yet
    assert obs0[24] == 0
    np.testing.assert_allclose(obs0[:3], np.log(u.sigmas[0]), rtol=1e-6)
    assert np.all(obs0[9:12] > 0)  # u_fb⁰ has a spectral peak
    obs, reward, terminated, truncated, info = a[-1]
    assert truncated and not terminated and obs[24] == 3 and info["iteration"] == 3
    np.testing.assert_allclose(obs[6:9], np.log(u.sigmas[-1] / u.sigmas[0]), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(obs[3:6], np.log(u.sigmas[-1] / u.sigmas[-2]), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(obs[15:18], info["settings"]["gamma"], rtol=1e-6)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(env.action_space.sample())


def _assert_clean(obs, reward, env):
    assert np.all(np.isfinite(obs)) and obs in env.observation_space
    assert np.isfinite(reward)


def test_a_huge_gain_diverges_and_terminates_cleanly():
    env = gym.make(ILC, iterations=10, gamma_range=(0.0, 50.0))
    obs, info = env.reset(seed=0)
    u = env.unwrapped
    for i in range(10):
        obs, reward, terminated, truncated, info = env.step(u.settings_to_action(50.0, 0.0))
        _assert_clean(obs, reward, env)
        if terminated:
            break
    assert terminated and not truncated and info["diverged"] and info["reason"]
    penalty = -(10 - info["iteration"] + 1) * np.mean(np.log(np.array([5.0, 5.0, np.pi]) / u.sigmas[0]))
    assert reward == pytest.approx(penalty)
    assert all(np.isfinite(v) for v in info["sigma"].values())


def test_a_pass_producing_nan_terminates_cleanly(monkeypatch):
    env = gym.make(ILC, iterations=5)
    env.reset(seed=0)
    u = env.unwrapped
    env.step(paper_actions(env, 1)[0])

    def nan_pass(u_ff):
        return np.full_like(u_ff, np.nan), np.full_like(u_ff, np.nan)

    monkeypatch.setattr(u, "_trial", nan_pass)
    obs, reward, terminated, truncated, info = env.step(paper_actions(env, 2)[1])
    _assert_clean(obs, reward, env)
    assert terminated and not truncated and info["diverged"] and "non-finite" in info["reason"]
    assert reward < 0
    np.testing.assert_allclose(obs[:3], np.log([5.0, 5.0, np.pi]), rtol=1e-6)


# ------------------------------------------------------------------ vectors


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_make_vec_sync_and_async(mode):
    envs = gym.make_vec(ZPATH, num_envs=2, vectorization_mode=mode)
    obs, info = envs.reset(seed=0)
    assert obs.shape == (2, 19) and obs.dtype == np.float32
    for _ in range(5):
        obs, reward, terminated, truncated, info = envs.step(envs.action_space.sample())
    assert reward.shape == (2,) and info["error"].shape == (2, 3)
    envs.close()
    envs = gym.make_vec(ILC, num_envs=2, vectorization_mode=mode, iterations=2)
    envs.reset(seed=0)
    obs, reward, terminated, truncated, info = envs.step(envs.action_space.sample())
    assert obs.shape == (2, 25) and np.all(np.isfinite(reward))
    envs.close()


def _subproc_spawn_run(env_id: str, kwargs: dict) -> None:
    sb3_env_util = pytest.importorskip("stable_baselines3.common.env_util")
    from stable_baselines3.common.vec_env import SubprocVecEnv

    # a fresh interpreter per worker: only the "odv_env:" prefix makes the id known there
    venv = sb3_env_util.make_vec_env(env_id, n_envs=2, seed=0, vec_env_cls=SubprocVecEnv, env_kwargs=kwargs,
                                     vec_env_kwargs={"start_method": "spawn"})
    try:
        obs = venv.reset()
        assert obs.shape[0] == 2
        for _ in range(3):
            obs, reward, done, infos = venv.step(np.stack([venv.action_space.sample() for _ in range(2)]))
        assert np.all(np.isfinite(obs)) and np.all(np.isfinite(reward))
    finally:
        venv.close()


def test_stable_baselines3_subproc_vec_env_with_spawn():
    _subproc_spawn_run("odv_env:ODV-ZPath-v0", {})


@pytest.mark.slow
def test_stable_baselines3_subproc_vec_env_with_spawn_ilc():
    _subproc_spawn_run("odv_env:ODV-ZPathILC-v0", {"iterations": 2})
