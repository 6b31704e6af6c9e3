"""SB3's ``get_attr``, ``set_attr`` and ``env_method`` through the adapter, with ``indices``, as
``DummyVecEnv`` does them: on the in-process batched env and on the sharded one (``workers=2``)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from baselines import train  # noqa: E402

ILC = "ODV-ZPathILC-v0"
KWARGS = {"script": "translate(1,0,2);translate(1,1,2);"}


@pytest.fixture(scope="module", params=[1, 2], ids=["in-process", "workers=2"])
def envs(request):
    kwargs = KWARGS if request.param == 1 else {**KWARGS, "workers": 2}
    batched = train.make_vec_env(ILC, 2, 0, kwargs, "batched")
    dummy = train.make_vec_env(ILC, 2, 0, KWARGS, "dummy")
    batched.reset(), dummy.reset()
    for venv in (batched, dummy):
        venv.step(np.zeros((2, 2), np.float32))
    yield batched, dummy
    batched.close(), dummy.close()


def test_get_attr_of_a_method_calls_nothing_and_only_the_named_sub_envs_are_asked(envs):
    batched, dummy = envs
    before = batched.get_attr("iteration"), dummy.get_attr("iteration")
    assert before == ([1, 1], [1, 1])
    if batched.venv.venv.unwrapped.__class__.__name__ == "ShardedILCVectorEnv":
        with pytest.raises(TypeError, match="a method.*env_method"):  # a bound method cannot leave its worker
            batched.get_attr("reset", indices=[1])
    else:
        assert callable(batched.get_attr("reset", indices=[0])[0])  # the method itself, as DummyVecEnv returns it
    assert callable(dummy.get_attr("reset", indices=[0])[0])
    assert (batched.get_attr("iteration"), dummy.get_attr("iteration")) == before  # nothing was reset
    batched.set_attr("flag", 7, indices=[1])
    dummy.set_attr("flag", 7, indices=[1])
    assert batched.get_attr("flag", indices=[1]) == dummy.get_attr("flag", indices=[1]) == [7]
    with pytest.raises(AttributeError):  # sub-env 0 has no flag: asked only when named
        batched.get_attr("flag", indices=[0])


def test_env_method_and_set_attr_take_indices_in_their_order(envs):
    batched, dummy = envs
    for indices in ([1], [1, 0], -1, None):
        got = batched.env_method("settings_to_action", 0.5, 0.295, indices=indices)
        want = dummy.env_method("settings_to_action", 0.5, 0.295, indices=indices)
        assert len(got) == len(want) and all(np.array_equal(g, w) for g, w in zip(got, want))
    batched.set_attr("marker", "a", indices=[0])
    batched.set_attr("marker", "b", indices=[1])
    assert batched.get_attr("marker", indices=[1, 0]) == ["b", "a"]
    with pytest.raises(TypeError, match="not callable"):  # as DummyVecEnv: an attribute is no method
        batched.env_method("iteration")
    with pytest.raises(TypeError, match="not callable"):
        dummy.env_method("iteration")


def test_a_module_prefixed_id_trains_batched_as_the_bare_id_does():
    config = train.TrainConfig(algo="ppo", env_id="odv_env:ODV-ZPathILC-v0").resolve()
    assert config.vec_env == "batched"  # the bare id's default
    venv = train.make_vec_env(config.env_id, 2, 0, KWARGS, config.vec_env)
    try:
        assert venv.reset().shape == (2, 25)
    finally:
        venv.close()


def test_the_batched_envs_own_kwargs_shape_only_it_and_stay_out_of_a_policys_env_kwargs():
    from baselines.policy_io import policy_env_kwargs

    kwargs = {**KWARGS, "workers": 1, "num_threads": 1}
    for kind in ("dummy", "batched"):  # dummy takes one env per sub-env: workers and num_threads are not its
        venv = train.make_vec_env(ILC, 2, 0, kwargs, kind)
        venv.close()
    assert policy_env_kwargs({**kwargs, "split": "train"}) == KWARGS  # what evaluate and resume make envs with


def test_a_policy_trained_on_the_module_prefixed_id_is_evaluated_where_the_bare_id_is():
    from types import SimpleNamespace

    from baselines import evaluate

    evaluate.check_trained_here(SimpleNamespace(name="rl", env_id="odv_env:ODV-ZPathILC-v0"), None)
    with pytest.raises(ValueError, match="trained on ODV-ZPathILCTrack-v0"):
        evaluate.check_trained_here(SimpleNamespace(name="rl", env_id="ODV-ZPathILCTrack-v0"), None)
