"""``ODV-ZPathILC-v0`` on several processes: ``gymnasium.make_vec(ID, num_envs=N, workers=W)`` (and
the track env, ``ODV-ZPathILCTrack-v0``, alike: shards over its ``TrackEnv`` sub-environments).

``ZPathILCVectorEnv`` runs its N passes in one kernel call on numba's threads, but the bookkeeping
around them (the settings, the records, the observations) on the calling thread alone: with 2 cores
the second idles through it, about 40 % of a step at N = 8. ``ShardedILCVectorEnv`` splits the N
sub-environments into W shards of consecutive indices, each a ``ZPathILCVectorEnv`` that runs its
passes on one thread (one kernel call per shard): shard 0 in the calling process, which would
otherwise only wait, the others in a worker process each (W - 1 processes). So the bookkeeping
runs on every core too; docs/speed.md says where that pays.

It is the same vector environment from outside: sub-environment i gives what it gives in the
in-process one (the same sub-environment code, the seeds and reset options passed through), the infos
are gathered with Gymnasium's ``_add_info`` over the global indices exactly as ``SyncVectorEnv`` does,
next-step autoreset happens in the shards, and ``render``, ``call``, ``get_attr`` and ``set_attr``
reach every sub-environment. A step is one round trip: the main process first checks every
action as the sub-environment does (sub-environment 0's own ``_check_action``, in
``ZPathILCVectorEnv._check``'s order), and only when all of them are valid do the shards run (the
workers' first, then shard 0 here while they work), so a bad action -- named by its global
sub-environment index -- leaves every shard as it was, as in the in-process env. A reset checks
every seed here first; a reset a sub-environment refuses for another reason (an option) leaves
its shard as the in-process env would (the rows before it reset), and the other shards reset. What it cannot
give is the sub-environment objects themselves (``envs``): most live in the workers, so, for every
shard alike, ``get_attr`` and ``call`` return copies of their values (a pickle round trip),
``set_attr`` sets copies (one per shard), and a warning a sub-environment gives is printed by the
process it lives in.

Workers start with the ``forkserver`` method where there is one (``spawn`` elsewhere): forking a
process whose numba threads are running is unsafe. So, as with any such vector env, a script that
makes one needs the ``if __name__ == "__main__":`` guard. The env functions travel with
cloudpickle, as in ``gymnasium.vector.AsyncVectorEnv``.
"""

from __future__ import annotations

import multiprocessing
import signal
from multiprocessing.connection import Connection
from multiprocessing.reduction import ForkingPickler
from typing import Any, Callable, Sequence

import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import CloudpickleWrapper, batch_space

from .vector import ZPathILCVectorEnv
from .vector_args import REACH_VERBS, _action_rows, _check_count, _check_started, _reset_mask, _seeds, reach_sub_envs

__all__ = ["ShardedILCVectorEnv"]


class ShardedILCVectorEnv(VectorEnv):
    """N ``ZPathILCEnv`` sub-environments (or ``TrackEnv`` over one) in ``workers`` shards, all but
    the first in worker processes (see the module docstring)."""

    sub_env_wrappers: tuple[type, ...] = ()
    """The wrapper classes around every sub-environment, outermost first (``()``: bare
    ``ZPathILCEnv``; ``(TrackEnv,)`` for the track env): sub-environment 0's, which the same
    functions made as every other's. What ``baselines.vec_env.GymnasiumVecEnv.env_is_wrapped``
    answers without reaching them."""

    def __init__(self, env_fns: Sequence[Callable[[], Any]], workers: int = 2, num_threads: int = 1,
                 context: str | None = None) -> None:
        """``workers``: shards, the first in this process (so ``workers - 1`` worker processes);
        ``num_threads``: numba threads per shard (1: the shards are the parallelism); ``context``: a
        ``multiprocessing`` start method (default forkserver, else spawn; not fork: shard 0 runs
        numba's threads in this process, and a process forked from one that has used OpenMP aborts
        at its first parallel call)."""
        self._pipes: list[Connection] = []  # shard s > 0 is served through pipe s - 1
        self._processes: list[Any] = []
        self._local: ZPathILCVectorEnv | None = None
        self.closed, self._broken = False, ""
        env_fns = list(env_fns)
        n = len(env_fns)
        workers, num_threads = _check_count(workers, "workers", ("num_envs", n)), _check_count(num_threads, "num_threads")
        if context is None:
            context = "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"
        if context == "fork":
            raise ValueError("context='fork' is not safe here (shard 0 runs numba's threads in this process): "
                             "use 'forkserver' or 'spawn'")
        ctx = multiprocessing.get_context(context)
        self.num_envs, self.workers, self.num_threads = n, workers, num_threads
        bounds = np.linspace(0, n, self.workers + 1).round().astype(int)
        self._shards = [(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:])]
        try:
            for start, stop in self._shards[1:]:
                parent, child = ctx.Pipe()
                process = ctx.Process(target=_serve, name=f"ShardedILCVectorEnv-{start}-{stop}", daemon=True,
                                      args=(child, CloudpickleWrapper(env_fns[start:stop]), start, self.num_threads))
                process.start()
                child.close()
                self._pipes.append(parent)
                self._processes.append(process)
            start, stop = self._shards[0]  # made while the workers build theirs (they start at once)
            self._local = ZPathILCVectorEnv(env_fns[start:stop], num_threads=self.num_threads, first_index=start)
            self.sub_env_wrappers = _wrappers(self._local.envs[0])
            shapes = self._gather("describe")
            for (start, _), shape in zip(self._shards[1:], shapes[1:]):  # SyncVectorEnv's check, across shards
                for name, mine, first in zip(("observation", "action"), shape["spaces"], shapes[0]["spaces"]):
                    if mine != first:
                        raise RuntimeError(f"ShardedILCVectorEnv: sub-environment {start}'s {name} space {mine} "
                                           f"differs from sub-environment 0's {first}")
        except BaseException:
            self.close_extras()
            raise
        self.single_observation_space, self.single_action_space = shapes[0]["spaces"]
        self.observation_space = batch_space(self.single_observation_space, n)
        self.action_space = batch_space(self.single_action_space, n)
        self.metadata = {**shapes[0]["metadata"], "autoreset_mode": AutoresetMode.NEXT_STEP}
        self.render_mode = shapes[0]["render_mode"]
        self._started = np.zeros(n, dtype=bool)  # reset at least once (a sub-env's own check)
        self._autoreset = np.zeros(n, dtype=bool)  # resets on the next step instead of stepping

    # ------------------------------------------------------------------ the protocol

    def _ranges(self, shards: Sequence[int]) -> str:
        """The sub-environments of ``shards``, as "0..3, 8..11"."""
        return ", ".join(f"{self._shards[k][0]}..{self._shards[k][1] - 1}" for k in shards)

    def _dead(self, shard: int) -> RuntimeError:
        start, stop = self._shards[shard]
        process = self._processes[shard - 1]
        process.join(timeout=1)
        return RuntimeError(f"the worker of sub-environments {start}..{stop - 1} died (exit code {process.exitcode})")

    def _gather(self, command: str, payloads: Sequence[Any] | None = None) -> list[Any]:
        """Send ``command`` to every shard and collect their answers; the first shard's error is
        raised once every shard has answered."""
        answers, error = self._exchange(command, payloads)
        if error is not None:
            raise error
        return answers

    def _exchange(self, command: str, payloads: Sequence[Any] | None) -> tuple[list[Any], BaseException | None]:
        """Every shard's answer to ``command`` (None where it failed) and the first error (shard
        0's first). The messages are pickled before any is sent, so a payload that does not pickle
        leaves every shard as it was; the workers' go out first, then shard 0 answers here while
        they work. Whatever else goes wrong between the first send and the last answer (a Ctrl-C,
        an answer that does not unpickle) leaves answers in the pipes, so the env refuses any
        further use."""
        if self.closed:
            raise RuntimeError("ShardedILCVectorEnv is closed")
        if self._broken:
            raise RuntimeError(f"ShardedILCVectorEnv cannot go on after a {self._broken!r} that failed or was "
                               "interrupted part-way (its shards may be at different steps): close it and make a new one")
        shards = range(len(self._shards))
        payload = [None if payloads is None else payloads[shard] for shard in shards]
        messages = {shard: ForkingPickler.dumps((command, payload[shard])) for shard in shards
                    if shard > 0 or command in _COPIED}  # shard 0's too where it gets copies
        errors: list[BaseException | None] = [None] * len(self._shards)
        answers: list[Any] = [None] * len(self._shards)
        try:
            sent = []
            for shard, pipe in zip(shards[1:], self._pipes):
                try:
                    pipe.send_bytes(messages[shard])
                    sent.append(shard)
                except (BrokenPipeError, ConnectionError):
                    errors[shard] = self._dead(shard)
            try:
                if command in _COPIED:  # what a worker would get, and what it would send back
                    _, copied = ForkingPickler.loads(messages[0])
                    answers[0] = ForkingPickler.loads(ForkingPickler.dumps(
                        _answer(self._local, command, copied)))  # type: ignore[arg-type]
                else:
                    answers[0] = _answer(self._local, command, payload[0])  # type: ignore[arg-type]
            except Exception as exc:  # noqa: BLE001 -- raised below, once the workers have answered
                errors[0] = exc
            for shard in sent:
                try:
                    status, value = self._pipes[shard - 1].recv()
                except (EOFError, ConnectionError):
                    errors[shard] = self._dead(shard)
                    continue
                if status == "error":
                    errors[shard] = value
                else:
                    answers[shard] = value
        except BaseException:
            if self._pipes:  # with no workers there are no answers left in pipes: as the in-process env
                self._broken = command
            raise
        return answers, next((e for e in errors if e is not None), None)

    # ------------------------------------------------------------------ gymnasium API

    def reset(self, *, seed: int | Sequence[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        seeds = _seeds(seed, self.num_envs)
        options, mask = _reset_mask(options, self.num_envs)
        _check_started(mask, self._started)
        for i, s in enumerate(seeds):  # a seed a sub-env to reset would refuse, refused before any shard runs
            if s is not None and (mask is None or mask[i]):
                seeding.np_random(s)
        payloads = []
        for start, stop in self._shards:
            part = dict(options) if options is not None else None
            if mask is not None:  # a shard with nothing to reset only reports its observations
                part = {**(part or {}), "reset_mask": mask[start:stop].copy()} if mask[start:stop].any() else None
            payloads.append((seeds[start:stop], part, mask is None or bool(mask[start:stop].any())))
        answers, error = self._exchange("reset", payloads)
        if error is not None:  # a shard reset the rows before the failing one: ask every shard what it did
            for (start, stop), (started, autoreset) in zip(self._shards, self._gather("flags")):
                self._started[start:stop], self._autoreset[start:stop] = started, autoreset
            raise error
        for (start, _), answer in zip(self._shards, answers):
            for i, _info in answer[1]:
                self._started[start + i], self._autoreset[start + i] = True, False
        infos: dict[str, Any] = {}
        for (start, _), (_, rows) in zip(self._shards, answers):
            for i, info in rows:
                infos = self._add_info(infos, info, start + i)
        return np.concatenate([obs for obs, _ in answers]), infos

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        rows = self._checked(actions)
        answers, error = self._exchange("step", [rows[start:stop] for start, stop in self._shards])
        if error is not None:
            if not self._pipes:  # one shard, here: it failed as the in-process env does
                raise error
            # a shard failed (its worker died, or it refused what the checks here passed): the
            # others stepped, so the sub-environments no longer share a step count
            self._broken = "step"
            failed = [k for k, answer in enumerate(answers) if answer is None]
            ran = [k for k in range(len(self._shards)) if k not in failed]
            raise RuntimeError(f"the step failed in sub-environments {self._ranges(failed)}"
                               f"{f' (sub-environments {self._ranges(ran)} stepped)' if ran else ''}; "
                               f"close this env: {error}") from error
        obs, rewards, terminations, truncations = (np.concatenate([a[k] for a in answers]) for k in range(4))
        self._autoreset = terminations | truncations
        infos: dict[str, Any] = {}
        for (start, _), answer in zip(self._shards, answers):
            for i, info in enumerate(answer[4]):
                infos = self._add_info(infos, info, start + i)
        return obs, rewards, terminations, truncations, infos

    def _checked(self, actions: Any) -> list[Any]:
        """The actions' rows, each checked as ``ZPathILCVectorEnv._check`` checks it in a shard (in
        the same order, by the sub-environment's own action check), so that no shard runs unless
        every shard would: one round trip a step."""
        rows = _action_rows(self.action_space, actions, self.num_envs)
        check = self._local.envs[0]._check_action  # type: ignore[union-attr]
        for i, row in enumerate(rows):
            if self._autoreset[i]:
                continue
            if not self._started[i]:
                raise RuntimeError("the episode is over (or reset() was never called): call reset() first")
            try:
                check(row)
            except ValueError as exc:
                raise ValueError(f"sub-environment {i}: {exc}") from None
        return rows

    def render(self) -> tuple[Any, ...]:
        return tuple(x for frames in self._gather("render") for x in frames)

    def call(self, name: str, *args: Any, **kwargs: Any) -> tuple[Any, ...]:
        return tuple(x for part in self._gather("call", [(name, args, kwargs)] * len(self._shards)) for x in part)

    def get_attr(self, name: str) -> tuple[Any, ...]:
        return tuple(x for part in self._gather("get_attr", [name] * len(self._shards)) for x in part)

    def set_attr(self, name: str, values: list[Any] | tuple[Any, ...] | Any) -> None:
        if not isinstance(values, (list, tuple)):
            values = [values] * self.num_envs
        if len(values) != self.num_envs:
            raise ValueError(f"values must be a list or tuple with length equal to the number of environments "
                             f"({self.num_envs}), got length {len(values)}")
        self._gather("set_attr", [(name, list(values[a:b])) for a, b in self._shards])

    def reach(self, indices: Sequence[int], verb: str, name: str, args: Sequence[Any] = (),
              kwargs: dict[str, Any] | None = None) -> list[Any]:
        """``odv_env.envs.vector_args.reach_sub_envs`` on the sub-environments ``indices`` (global,
        in that order; negative ones count from the end), each shard doing its own: SB3's
        ``get_attr``/``set_attr``/``env_method`` with ``indices`` (``baselines.vec_env``). The values
        are copies; a method cannot travel from a worker, so ``get_attr`` of one is refused."""
        if verb not in REACH_VERBS:
            raise ValueError(f"verb must be one of {REACH_VERBS}, got {verb!r}")
        n, picked = self.num_envs, []
        for i in indices:
            if isinstance(i, bool) or not isinstance(i, (int, np.integer)) or not -n <= i < n:
                raise IndexError(f"sub-environment index {i!r} out of range for {n} sub-environments")
            picked.append(int(i) % n)
        shard_of = np.searchsorted([stop for _, stop in self._shards], picked, side="right")
        payloads = [([i - start for i, s in zip(picked, shard_of) if s == k], verb, name, tuple(args), kwargs)
                    for k, (start, _) in enumerate(self._shards)]
        answers = [iter(values) for values in self._gather("reach", payloads)]
        return [] if verb == "set_attr" else [next(answers[s]) for s in shard_of]

    def close_extras(self, **kwargs: Any) -> None:
        if getattr(self, "closed", True):
            return
        for pipe in self._pipes:
            try:
                pipe.send(("close", None))
                if pipe.poll(10):  # an interrupted step's answer, or the close's: the join below waits for the rest
                    pipe.recv()
            except (EOFError, ConnectionError, BrokenPipeError):
                pass
        for process in self._processes:
            process.join(timeout=10)
            if process.is_alive():
                process.terminate()
                process.join(timeout=5)
        for pipe in self._pipes:
            pipe.close()
        self.closed = True
        if self._local is not None:
            self._local.close()

    def __del__(self) -> None:
        try:
            self.close_extras()
        except Exception:  # noqa: BLE001 -- interpreter shutdown
            pass


def _wrappers(env: Any) -> tuple[type, ...]:
    """The classes of the wrappers around ``env``, outermost first."""
    out = []
    while env is not env.unwrapped:
        out.append(type(env))
        env = env.env
    return tuple(out)


def _serve(pipe: Connection, env_fns: CloudpickleWrapper, first_index: int, num_threads: int) -> None:
    """A worker: one ``ZPathILCVectorEnv`` of the shard's sub-environments, serving its pipe.
    Ctrl-C is the main process's to handle (it closes the workers): a worker ignores it."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    env, failed = None, None
    try:  # at once, while the main process builds shard 0; a failure is the first command's answer
        env = ZPathILCVectorEnv(env_fns.fn, num_threads=num_threads, first_index=first_index)
    except Exception as exc:  # noqa: BLE001
        failed = exc
    while True:
        try:
            command, payload = pipe.recv()
        except (EOFError, ConnectionError):  # the main process is gone (closed, or killed: reset)
            break
        try:
            if command == "close":
                if env is not None:
                    env.close()
                pipe.send(("ok", None))
                break
            if env is None:
                raise failed  # type: ignore[misc]
            message = ForkingPickler.dumps(("ok", _answer(env, command, payload)))  # one that does not pickle: an error
        except Exception as exc:  # noqa: BLE001 -- sent to the main process, raised there
            message = _error_message(exc)
        try:
            pipe.send_bytes(message)
        except (BrokenPipeError, ConnectionError):  # the main process went while this one worked
            break
    pipe.close()


_COPIED = ("describe", "call", "get_attr", "set_attr", "reach")
"""The commands whose payload and answer shard 0 gets as copies, as a worker does (the spaces
too: seeding the vector env's spaces must not touch sub-environment 0's)."""


def _answer(env: ZPathILCVectorEnv, command: str, payload: Any) -> Any:
    """A shard's answer to ``command`` (what a worker sends back; shard 0 answers in the main process)."""
    if command == "describe":
        return {"spaces": (env.single_observation_space, env.single_action_space), "metadata": dict(env.metadata),
                "render_mode": env.render_mode}
    if command == "reset":
        seeds, options, run = payload
        rows = env._reset_rows(seeds, options) if run else []
        return env._observations.copy(), rows
    if command == "step":
        infos = env._advance(env._check(payload))
        return (env._observations.copy(), env._rewards.copy(), env._terminations.copy(), env._truncations.copy(),
                infos)
    if command == "flags":
        return env._flags()
    if command == "render":
        return env.render()
    if command == "call":
        name, args, kwargs = payload
        return env.call(name, *args, **kwargs)
    if command == "get_attr":
        return env.get_attr(payload)
    if command == "set_attr":
        env.set_attr(*payload)
        return None
    if command == "reach":
        local, verb, name, args, kwargs = payload
        values = reach_sub_envs(env.envs, local, verb, name, args, kwargs)
        for i, value in zip(local, values):
            if verb == "get_attr" and callable(value):
                raise TypeError(f"get_attr({name!r}) of sub-environment {env.first_index + i}: a method, which cannot "
                                "leave the worker process it lives in: call it with env_method")
        return values
    raise RuntimeError(f"unknown command {command!r}")


def _error_message(exc: Exception) -> bytes:
    """The message that sends ``exc`` if it survives a pickle round trip (some exception classes do
    not unpickle), else a RuntimeError with its type and text."""
    try:
        message = ForkingPickler.dumps(("error", exc))
        ForkingPickler.loads(message)
    except Exception:  # noqa: BLE001
        message = ForkingPickler.dumps(("error", RuntimeError(f"{type(exc).__name__}: {exc}")))
    return bytes(message)
