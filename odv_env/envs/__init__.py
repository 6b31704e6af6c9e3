"""The Gymnasium environments, registered when ``odv_env`` is imported.

``ODV-ZPath-v0``     one pass of a path per episode; the action is the feedforward of each period
                     (:mod:`odv_env.envs.zpath`).
``ODV-ZPathILC-v0``  trial to trial; the action is the next LSI² update's settings (γ, T_L, advance)
                     and a step is one update plus one whole pass (:mod:`odv_env.envs.zpath_ilc`).

``gymnasium.make("ODV-ZPath-v0")`` works after ``import odv_env``; ``gymnasium.make(
"odv_env:ODV-ZPath-v0")`` works in a fresh process (Gymnasium imports the module first), which is
what subprocess vector environments need. ``gymnasium.make_vec(ID, num_envs=N)`` (mode
``"vector_entry_point"``, the default for both ids) gives the native vector environments of
:mod:`odv_env.envs.vector`: all cores, the same numbers as N single ones (``ODV-ZPathILC-v0`` with
``workers=W``: in W shards, W - 1 of them in worker processes, :mod:`odv_env.envs.sharded`).
``ODV-ZPathILCTrack-v0`` (``TRACK_ENV_ID``, :mod:`odv_env.tracks`) is registered with them. None of the three
has a TimeLimit: each ends its episodes itself (see each module's docstring).
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

ENV_IDS = ("ODV-ZPath-v0", "ODV-ZPathILC-v0")
TRACK_ENV_ID = "ODV-ZPathILCTrack-v0"
"""Benchmark v2's track env (:mod:`odv_env.tracks`): ``ODV-ZPathILC-v0`` episodes of a drawn length
with scheduled scenario shifts; ``gymnasium.make`` needs its ``iterations=K`` or ``horizon=(K_lo, K_hi)``."""
_ENTRY_POINTS = {
    "ODV-ZPath-v0": "odv_env.envs.zpath:ZPathEnv",
    "ODV-ZPathILC-v0": "odv_env.envs.zpath_ilc:ZPathILCEnv",
    TRACK_ENV_ID: "odv_env.tracks:make_track_env",
}
_VECTOR_ENTRY_POINTS = {
    "ODV-ZPath-v0": "odv_env.envs.vector:make_zpath_vector",
    "ODV-ZPathILC-v0": "odv_env.envs.vector:make_zpath_ilc_vector",
    TRACK_ENV_ID: "odv_env.tracks:make_track_vector",
}


def register_envs() -> None:
    """Register the three ids (idempotent: a second import or reload does not re-register)."""
    for env_id in _ENTRY_POINTS:
        if env_id not in registry:
            register(id=env_id, entry_point=_ENTRY_POINTS[env_id], vector_entry_point=_VECTOR_ENTRY_POINTS[env_id])


register_envs()

__all__ = ["ENV_IDS", "TRACK_ENV_ID", "register_envs"]
