"""The native vector environments at their edges, each against ``SyncVectorEnv`` over the same
sub-environments: a reset in which several rows outgrow the per-period env's store, a reset that
fails half-way, a first reset with a mask, ``set_attr`` of a constant every row shares, and a pass
result kept while its row runs the next pass."""

from __future__ import annotations

import copy
import functools

import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from test_vector import assert_same

from odv_env.envs.sharded import ShardedILCVectorEnv
from odv_env.envs.vector import ZPathILCVectorEnv, ZPathVectorEnv
from odv_env.envs.zpath import ZPathEnv
from odv_env.envs.zpath_ilc import ZPathILCEnv

SHORT = "translate(0.3,0,1);"
ZPATH_FNS = [functools.partial(ZPathEnv, script=SHORT)] * 2
ILC_FNS = [functools.partial(ZPathILCEnv, split="train", iterations=3)] * 2


def sync(fns):
    return SyncVectorEnv(fns, autoreset_mode=AutoresetMode.NEXT_STEP)


def steps_agree(native, reference, action, count: int = 3) -> None:
    for _ in range(count):
        assert_same(native.step(action), reference.step(action))


def test_zpath_rows_that_outgrow_the_store_in_one_reset_run_as_in_sync():
    # seed 49 gives train paths of 1614 and 1702 periods; then [4, 1] gives 2164 and 3755: both rows
    # outgrow the store in one reset (the adapter's masked reset when two sub-envs end together)
    fns = [functools.partial(ZPathEnv, split="train")] * 2
    native, reference = ZPathVectorEnv(fns), sync(fns)
    for v in (native, reference):
        v.reset(seed=49)
    assert_same(native.reset(seed=[4, 1]), reference.reset(seed=[4, 1]))
    assert [e._stepper.n for e in native.envs] == [2164, 3755]
    steps_agree(native, reference, np.zeros((2, 3), np.float32))


def test_zpath_a_kept_pass_result_survives_its_rows_next_pass():
    native = ZPathVectorEnv(ZPATH_FNS)
    native.reset(seed=0)
    action = np.full((2, 3), 0.1, np.float32)
    while not native.step(action)[2][0]:
        pass
    kept = native.call("pass_result")[0]
    snapshot = copy.deepcopy(kept)
    for _ in range(30):  # sub-env 0 autoresets and runs 29 periods of its next pass in the same row
        native.step(action)
    for field in ("pose", "true_pose", "error", "u_fb", "u_ff", "command", "saturation"):
        np.testing.assert_array_equal(getattr(kept, field), getattr(snapshot, field), err_msg=field)


@pytest.mark.parametrize("kind", ["zpath", "ilc"])
def test_a_reset_that_fails_half_way_leaves_the_rows_as_sync_does(kind):
    # and a failed first reset raises its own error (not one of the observations' concatenation)
    with pytest.raises(Exception, match="Seed must be greater or equal to zero"):
        (ZPathVectorEnv(ZPATH_FNS) if kind == "zpath" else ZPathILCVectorEnv(ILC_FNS)).reset(seed=[0, -1])
    fns, native_cls, action = ((ZPATH_FNS, ZPathVectorEnv, np.full((2, 3), 0.1, np.float32)) if kind == "zpath"
                               else (ILC_FNS, ZPathILCVectorEnv, np.zeros((2, 2), np.float32)))
    native, reference = native_cls(fns), sync(fns)
    for v in (native, reference):
        v.reset(seed=0)
        v.step(action)
        with pytest.raises(Exception, match="Seed must be greater or equal to zero"):
            v.reset(seed=[5, -1])  # sub-env 0 is reset, sub-env 1 refuses and goes on with its episode
    steps_agree(native, reference, action)
    assert_same(native.reset(seed=3), reference.reset(seed=3))


def test_the_sharded_env_refuses_a_bad_seed_before_any_shard_runs():
    fns = [functools.partial(ZPathILCEnv, split="train", iterations=3)] * 4
    sharded, local = ShardedILCVectorEnv(fns, workers=2), ZPathILCVectorEnv(fns, num_threads=1)
    try:
        action = np.zeros((4, 2), np.float32)
        for v in (sharded, local):
            v.reset(seed=0)
            v.step(action)
        for bad in ([10, -1, 12, 13], [10, 11, 12, -1]):  # a bad seed in shard 0, and in the worker's shard
            with pytest.raises(Exception, match="Seed must be greater or equal to zero"):
                sharded.reset(seed=bad)
        assert sharded.get_attr("iteration") == (1, 1, 1, 1)  # no shard ran
        steps_agree(sharded, local, action)
        mask = {"reset_mask": np.array([True, True, False, False])}  # the seeds of rows left out are not used
        assert_same(sharded.reset(seed=[10, 11, -1, None], options=mask),
                    local.reset(seed=[10, 11, -1, None], options=mask))
    finally:
        sharded.close()
        local.close()


@pytest.mark.parametrize("make", [lambda: ZPathVectorEnv(ZPATH_FNS), lambda: ZPathILCVectorEnv(ILC_FNS),
                                  lambda: ShardedILCVectorEnv(ILC_FNS, workers=2)],
                         ids=["zpath", "ilc", "sharded"])
def test_a_first_reset_with_a_mask_is_refused_before_anything_runs(make):
    env = make()
    try:
        with pytest.raises(ValueError, match=r"leaves out sub-environments \[1\], which were never reset"):
            env.reset(seed=0, options={"reset_mask": np.array([True, False])})
        env.reset(seed=0)
        env.reset(seed=1, options={"reset_mask": np.array([False, True])})  # once all were reset, a mask is fine
    finally:
        env.close()


def test_zpath_set_attr_of_a_shared_constant_is_followed_and_must_be_one_value():
    native, reference = ZPathVectorEnv(ZPATH_FNS), sync(ZPATH_FNS)
    for v in (native, reference):
        v.reset(seed=0)
        v.set_attr("action_limits", np.array([0.01, 0.01, 0.01]))
    steps_agree(native, reference, np.ones((2, 3), np.float32), count=6)
    with pytest.raises(ValueError, match="action_limits is one for every sub-environment"):
        native.set_attr("action_limits", [np.array([0.1, 0.1, 0.1]), np.array([0.2, 0.2, 0.2])])
