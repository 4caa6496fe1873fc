"""Result objects, strict JSON, and outputs written as one unit.

* :class:`Result`: base class of the result objects every command returns (``InfoResult``, ``RunResult``...).
* Strict JSON: :func:`dumps_json` / :func:`write_json` are the one encoder behind every JSON file and
  ``--json`` print: numpy values become plain numbers and lists, an undefined figure (NaN, +-inf) becomes
  ``null``, and ``allow_nan=False`` guarantees the text is JSON (no bare ``NaN``).
* Outputs as one unit: :func:`check_output` vets an output path before any work (exists as the wrong kind,
  a non-empty folder that is not this command's output, parent unwritable, read-only file system: one-line
  :class:`OutputError`); :func:`output_dir` (a folder), :func:`output_path` (a file or a folder the caller
  creates) and :func:`output_files` (files that belong together, e.g. a model's ``.json`` + ``.npz``) hand out
  a staging copy in a hidden sibling ``.<name>.serow-tmp-<pid>-*`` and swap it in at the end. A folder is
  swapped with one atomic ``renameat2(RENAME_EXCHANGE)`` where the kernel offers it, a file with one
  ``rename``; otherwise (several files, or no exchange) the old entries move into ``.<name>.serow-backup``,
  the new ones move in, and the backup goes. A kill at any point leaves the old output or the new one, never
  a mix: the next write to the same path first rolls back a half-done swap from the backup and removes the
  staging siblings of dead processes.
"""
from __future__ import annotations

import contextlib
import dataclasses
import errno
import json
import math
import os
import shutil
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from .errors import OutputError


def _plain(x):
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return {f.name: _plain(getattr(x, f.name)) for f in dataclasses.fields(x) if not f.name.startswith("_")}
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.floating,)):
        return float(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.bool_,)):
        return bool(x)
    if isinstance(x, Path):
        return str(x)
    return x


def _finite(x):
    """``x`` (plain containers) with every NaN / +-inf float replaced by None."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_finite(v) for v in x]
    return x


def dumps_json(obj, indent: int | None = 2, default=None) -> str:
    """Strict JSON text of ``obj`` (dataclasses, dicts, lists, numpy values): undefined figures (NaN, inf)
    are ``null``. ``default`` converts other objects (as in :func:`json.dumps`; without it they are an error)."""
    return json.dumps(_finite(_plain(obj)), indent=indent, allow_nan=False,
                      default=None if default is None else (lambda o: _finite(_plain(default(o)))))


def write_json(path: str | os.PathLike, obj, indent: int | None = 2) -> None:
    """:func:`dumps_json` into ``path``, atomically, with a final newline."""
    atomic_write_text(path, dumps_json(obj, indent=indent) + "\n")


class Result:
    """Mixin for dataclass results: ``to_dict()`` (plain values, NaN kept), ``to_json()`` (strict JSON),
    ``summary()`` (human text)."""

    def to_dict(self) -> dict:
        return _plain(self)

    def to_json(self, indent: int = 2) -> str:
        return dumps_json(self.to_dict(), indent=indent)

    def summary(self) -> str:  # overridden by results with a table
        return self.to_json()


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same directory and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600 files; outputs get the usual permissions
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    atomic_write_bytes(path, text.encode())


# ------------------------------------------------------------------------------------ outputs as one unit
_TMP = ".serow-tmp-"        # .<name>.serow-tmp-<pid>-<random>: a staging folder (or a write probe)
_BACKUP = ".serow-backup"   # .<name>.serow-backup: the old entries during a swap
_DONE = ".serow-done"       # .<name>.serow-done: a finished swap's backup, being removed


def _exists(p: Path) -> bool:
    return p.exists() or p.is_symlink()


def _remove(p: Path) -> None:
    if p.is_dir() and not p.is_symlink():
        shutil.rmtree(p)
    elif _exists(p):
        p.unlink()


def _target(path, kind: str, what: str) -> Path:
    """The absolute output path; a symlink at the path means its target."""
    p = Path(os.path.abspath(os.fspath(path)))
    if p.is_symlink():
        p = Path(os.path.realpath(p))
    if p.parent == p or not p.name:
        raise OutputError(f"{what} {path}: not a path an output can be written to")
    if kind == "dir":
        with contextlib.suppress(OSError):
            cwd = Path.cwd()
            if p == cwd or p in cwd.parents:
                raise OutputError(f"{what} {path}: is the current directory or holds it; give a new directory")
    return p


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # exists, owned by someone else
        return True
    return True


@contextlib.contextmanager
def _locked(directory: Path) -> Iterator[None]:
    """An exclusive lock on ``directory`` (flock on the folder itself: no lock file) around a swap or a
    recovery, so that two processes writing the same output do not interleave their renames."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        yield
        return
    fd = os.open(directory, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)


def _recover(parent: Path, first: str) -> None:
    """Finish or roll back what a killed process left beside ``parent/first``: a finished swap's backup is
    removed, a half-done swap is rolled back to the old entries, staging folders of dead processes go."""
    done = parent / f".{first}{_DONE}"
    if _exists(done):
        _remove(done)
    bk = parent / f".{first}{_BACKUP}"
    if _exists(bk):
        try:
            state = json.loads((bk / ".state.json").read_text())
            names, had = list(state["names"]), set(state["had"])
        except (OSError, ValueError, KeyError, TypeError):
            names, had = [], set()  # killed before the state was written: nothing had moved yet
        for n in names:
            target, old = parent / n, bk / n
            if n in had:
                if _exists(old):        # moved aside: whatever is at the target is the new entry
                    _remove(target)
                    os.rename(old, target)
            else:                       # there was no old entry: a new one at the target goes
                _remove(target)
        _remove(bk)
    prefix = f".{first}{_TMP}"
    for entry in parent.iterdir():
        if not entry.name.startswith(prefix):
            continue
        pid = entry.name[len(prefix):].split("-", 1)[0]
        if pid.isdigit() and not _alive(int(pid)):
            _remove(entry)


def _exchange(a: Path, b: Path) -> bool:
    """Swap two existing paths atomically (Linux ``renameat2(RENAME_EXCHANGE)``); False where unsupported."""
    if not sys.platform.startswith("linux"):
        return False
    import ctypes

    try:
        fn = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):
        return False
    at_fdcwd, rename_exchange = -100, 2
    if fn(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.EPERM, errno.EOPNOTSUPP):
        return False
    raise OSError(err, os.strerror(err), str(b))


def _swap_in(parent: Path, stage: Path, names: list[str]) -> None:
    """Move ``stage/<name>`` onto ``parent/<name>`` for every name, as one unit (module docstring)."""
    if len(names) == 1:
        src, dst = stage / names[0], parent / names[0]
        if not _exists(dst) or (not src.is_dir() and not dst.is_dir()):
            os.replace(src, dst)
            return
        if src.is_dir() and dst.is_dir() and _exchange(src, dst):
            return  # the old entry is now in the stage, removed with it
    first = names[0]
    bk = parent / f".{first}{_BACKUP}"
    had = [n for n in names if _exists(parent / n)]
    bk.mkdir()
    (bk / ".state.json").write_text(json.dumps({"names": names, "had": had}))
    for n in had:
        os.rename(parent / n, bk / n)
    for n in names:
        if _exists(stage / n):
            os.rename(stage / n, parent / n)
    done = parent / f".{first}{_DONE}"
    os.rename(bk, done)
    _remove(done)


def check_output(path, kind: str = "dir", marker=None, what: str = "--out", inputs=()) -> Path:
    """Vet an output path before any work; returns it absolute. ``kind``: ``dir`` or ``file``. ``marker``: a
    file name (or names) an existing non-empty folder must hold to be replaced (the command's own manifest,
    e.g. ``run.json``), so that ``--out`` onto an unrelated folder is an error, not a deletion; ``inputs``:
    paths the command reads, which must not lie inside the output (it is replaced whole). Also finishes or
    rolls back a swap a killed run left there. Raises :class:`OutputError` (one line)."""
    p = _target(path, kind, what)
    for inp in inputs:
        q = Path(os.path.realpath(os.fspath(inp)))
        if q == p or p in q.parents:
            raise OutputError(f"{what} {path}: holds the input {inp}, which replacing the output would delete; "
                              f"give another {'directory' if kind == 'dir' else 'file'}")
    if _exists(p):
        if kind == "dir" and not p.is_dir():
            raise OutputError(f"{what} {path}: exists and is not a directory")
        if kind == "file" and p.is_dir():
            raise OutputError(f"{what} {path}: is a directory, expected a file")
        if kind == "dir" and marker:
            markers = (marker,) if isinstance(marker, str) else tuple(marker)
            try:
                non_empty = any(True for _ in p.iterdir())
            except OSError as e:
                raise OutputError(f"{what} {path}: cannot list the directory: {e.strerror}") from None
            if non_empty and not any(_exists(p / m) for m in markers):
                raise OutputError(f"{what} {path}: a non-empty directory that is not an output of this command "
                                  f"(no {' or '.join(markers)}); give a new directory")
    anc = p.parent
    while not _exists(anc):
        anc = anc.parent
    if not anc.is_dir():
        raise OutputError(f"{what} {path}: {anc} is not a directory")
    try:
        probe = tempfile.mkdtemp(dir=anc, prefix=f".{p.name}{_TMP}{os.getpid()}-probe-")
        os.rmdir(probe)
    except OSError as e:
        raise OutputError(f"{what} {path}: cannot write in {anc}: {e.strerror}") from None
    if anc == p.parent:
        try:
            with _locked(anc):
                _recover(anc, p.name)
        except OSError as e:
            raise OutputError(f"{what} {path}: cannot clean up an earlier interrupted write: "
                              f"{e.strerror} ({e.filename})") from None
    return p


@contextlib.contextmanager
def _unit(paths: list, kinds: list, marker, what: str) -> Iterator[list]:
    targets = [check_output(p, k, marker, what) for p, k in zip(paths, kinds)]
    parent = targets[0].parent
    if any(t.parent != parent for t in targets):
        raise ValueError("output_files: the files of one unit share a folder")
    names = [t.name for t in targets]
    try:
        parent.mkdir(parents=True, exist_ok=True)
        stage = Path(tempfile.mkdtemp(dir=parent, prefix=f".{names[0]}{_TMP}{os.getpid()}-"))
    except OSError as e:
        raise OutputError(f"{what} {paths[0]}: cannot write in {parent}: {e.strerror}") from None
    try:
        staged = [stage / n for n in names]
        for s, k in zip(staged, kinds):
            if k == "dir":
                s.mkdir()
        try:
            yield staged
        except OSError as e:
            if e.filename and str(e.filename).startswith(str(stage)):
                raise OutputError(f"{what} {paths[0]}: writing failed: {e.strerror}") from None
            raise
        try:
            with _locked(parent):
                _recover(parent, names[0])
                _swap_in(parent, stage, names)
        except OSError as e:
            raise OutputError(f"{what} {paths[0]}: cannot move the new output into place: {e.strerror}") from None
    finally:
        shutil.rmtree(stage, ignore_errors=True)


@contextlib.contextmanager
def output_dir(path, marker=None, clone: bool = False, what: str = "--out") -> Iterator[Path]:
    """Yield an empty staging folder; when the block ends without an exception it replaces ``path`` as one
    unit (nothing of an earlier output at ``path`` survives beside the new files), else it is removed and
    ``path`` is untouched. ``marker``: see :func:`check_output`. ``clone``: start the staging folder as a
    copy of the existing ``path`` (hard links; for a command that adds files to an earlier output; write
    files whole, e.g. with :func:`atomic_write_bytes`, never in place). Write the final paths, not the
    staging ones, into manifests."""
    with _unit([path], ["dir"], marker, what) as (stage,):
        src = Path(os.path.abspath(os.fspath(path)))
        if clone and src.is_dir():
            stage.rmdir()
            try:
                shutil.copytree(src, stage, symlinks=True, copy_function=os.link)
            except (OSError, shutil.Error):
                _remove(stage)
                shutil.copytree(src, stage, symlinks=True)
        yield stage


@contextlib.contextmanager
def output_path(path, kind: str = "file", marker=None, what: str = "--out") -> Iterator[Path]:
    """Like :func:`output_dir` for one output the caller creates at the yielded (not yet existing) path:
    a file (``kind="file"``) or a folder (``kind="dir"``, e.g. a ROS2 bag directory)."""
    with _unit([path], [kind], marker, what) as (stage,):
        if kind == "dir":
            stage.rmdir()
        yield stage


@contextlib.contextmanager
def output_files(paths, what: str = "--out") -> Iterator[list]:
    """Yield staging paths for files of one folder that belong together (a model's ``.json`` and ``.npz``):
    write each; they replace the old ones together."""
    with _unit([Path(p) for p in paths], ["file"] * len(paths), None, what) as staged:
        yield staged
