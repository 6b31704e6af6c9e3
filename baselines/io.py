"""Writing results so that nothing is lost, in formats strict readers accept.

Every file is written to a temporary file in the same folder and moved into place in one step
(`os.replace`), so a reader sees the old file or the new one, never half of one, even if the
writer is interrupted; a folder of files (a checkpoint) is built under a temporary name and
renamed the same way. A writer killed outright (kill -9, a lost node) leaves its temporary file
behind: the names carry the writer's process id (`.<name>.<pid>.<random>.partial<suffix>`), so
`remove_stale_temp_files` can tell the leftovers of a dead writer from the work of a live one.

JSON is strict (RFC 8259): NaN and infinities, which Python's json writes as bare `NaN` and
`Infinity` and strict parsers reject, are written as `null`; numpy scalars and arrays as numbers
and lists.
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator

import numpy as np

TEMP_TAG = "partial"
"""Marks the temporary files and folders of atomic writes (see the module docstring)."""
_TEMP_NAME = re.compile(rf"^\..+\.(?P<pid>\d+)\.[A-Za-z0-9_]+\.{TEMP_TAG}(\..*)?$")


def _temp_prefix(target: Path) -> str:
    return f".{target.name}.{os.getpid()}."


def _cannot_write(target: Path, exc: OSError) -> OSError:
    """The error of a failed write, naming the file the user asked for (not our temporary one)."""
    return type(exc)(exc.errno, f"cannot write {target}: {exc.strerror or exc}")


@contextmanager
def atomic_path(path: str | os.PathLike, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside `path`; on success move it onto `path`, on error remove it."""
    target = Path(path)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=_temp_prefix(target),
                                   suffix=f".{TEMP_TAG}{suffix or target.suffix}")
    except OSError as exc:
        raise _cannot_write(target, exc) from exc
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the file the usual permissions
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


@contextmanager
def atomic_folder(path: str | os.PathLike) -> Iterator[Path]:
    """Yield an empty temporary folder beside `path`; on success it becomes `path` (an older `path`
    is replaced), on error it is removed. Readers see the whole folder or none of it: an older
    `path` is renamed aside before the new one takes its name (a folder cannot be replaced by
    one rename), and put back if the second rename fails; a process killed between the two leaves
    no `path` rather than a mixed one."""
    target = Path(path)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(dir=target.parent, prefix=_temp_prefix(target), suffix=f".{TEMP_TAG}"))
    except OSError as exc:
        raise _cannot_write(target, exc) from exc
    try:
        yield tmp
        os.chmod(tmp, 0o777 & ~_umask())
        old = None
        if target.exists():
            old = Path(tempfile.mkdtemp(dir=target.parent, prefix=_temp_prefix(target), suffix=f".{TEMP_TAG}"))
            try:
                os.replace(target, old)  # onto the empty folder mkdtemp made: one rename
            except BaseException:
                old.rmdir()
                raise
        try:
            os.replace(tmp, target)
        except BaseException:
            if old is not None:
                os.replace(old, target)  # the older one back
            raise
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def _umask() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return umask


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # someone else's live process
    return True


def remove_stale_temp_files(folder: str | os.PathLike, recursive: bool = False) -> list[Path]:
    """Remove the temporary files and folders that interrupted atomic writes left in `folder`
    (those whose writer process is gone); returns what was removed. Nothing else is touched."""
    root = Path(folder)
    if not root.is_dir():
        return []
    removed = []
    candidates = root.rglob(".*") if recursive else root.glob(".*")
    for path in sorted(candidates, key=lambda p: len(p.parts), reverse=True):
        match = _TEMP_NAME.match(path.name)
        if match is None or _pid_alive(int(match["pid"])):
            continue
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path, ignore_errors=True)
        else:
            path.unlink(missing_ok=True)
        removed.append(path)
    return removed


def strict(data: Any) -> Any:
    """`data` with NaN and infinities as None, numpy values as Python ones, tuples as lists:
    something `json.dumps(..., allow_nan=False)` writes as strict JSON."""
    if isinstance(data, dict):
        return {key: strict(value) for key, value in data.items()}
    if isinstance(data, (list, tuple)):
        return [strict(value) for value in data]
    if isinstance(data, np.ndarray):
        return strict(data.tolist())
    if isinstance(data, (bool, np.bool_)):
        return bool(data)
    if isinstance(data, (int, np.integer)):
        return int(data)
    if isinstance(data, (float, np.floating)):
        value = float(data)
        return value if math.isfinite(value) else None
    return data


def dumps(data: Any, **kwargs: Any) -> str:
    """Strict JSON text of `data` (see `strict`)."""
    return json.dumps(strict(data), allow_nan=False, **kwargs)


def write_text(path: str | os.PathLike, text: str) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def write_json(path: str | os.PathLike, data: Any) -> Path:
    return write_text(path, dumps(data, indent=2, sort_keys=False) + "\n")


def read_json(path: str | os.PathLike, what: str = "file") -> Any:
    """Parse a JSON file; a missing, unreadable or malformed one raises ValueError naming it."""
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise FileNotFoundError(2, f"no {what} at {path}", str(path)) from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path} is not a valid JSON {what} ({exc})") from None


def save_figure(fig: Any, path: str | os.PathLike, **kwargs: Any) -> Path:
    """Save a matplotlib figure atomically (the format follows the target's suffix)."""
    target = Path(path)
    with atomic_path(target) as tmp:
        fig.savefig(tmp, format=target.suffix.lstrip(".") or "png", **kwargs)
    return target


def check_writable(folder: str | os.PathLike) -> Path:
    """Create `folder` if needed and check that a file can be written in it, before hours of work
    are spent on results that could not be saved; raises OSError naming the folder."""
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as exc:
        raise type(exc)(exc.errno, f"cannot write to {folder}: {exc.strerror or exc}") from exc
    return folder
