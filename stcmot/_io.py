"""File helpers: atomic writes (temp file in the same folder, then rename)."""

from __future__ import annotations

import contextlib
import functools
import os
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path


@contextlib.contextmanager
def names_path(path: str | os.PathLike) -> Iterator[None]:
    """An ``OSError`` raised inside the block that names no file (a write into an open file
    object: a full disk, an I/O error) is raised again naming ``path``, so that the one-line
    error says which file could not be written."""
    try:
        yield
    except OSError as exc:
        if exc.filename is not None or isinstance(exc, BrokenPipeError) or exc.errno is None:
            raise
        raise type(exc)(exc.errno, exc.strerror or str(exc), str(path)) from exc


def os_error_behind(path: str | os.PathLike, exc: BaseException) -> OSError | None:
    """The ``OSError`` behind an error that lost it (torch's zip writer raises a
    ``RuntimeError`` while a full disk's ``ENOSPC`` is its context), naming ``path``."""
    seen = set()
    cur: BaseException | None = exc
    while cur is not None and id(cur) not in seen:
        seen.add(id(cur))
        if isinstance(cur, OSError) and cur.errno is not None:
            return OSError(cur.errno, cur.strerror or str(cur), str(path))
        cur = cur.__cause__ or cur.__context__
    return None


_TMP_SUFFIX = ".tmp"


def is_atomic_temp(name: str, target: str) -> bool:
    """Whether the file ``name`` is :func:`atomic_write`'s temporary file for a file named
    ``target`` in the same folder (``.<target>.<random>.tmp``), one being written now."""
    return name.startswith(f".{target}.") and name.endswith(_TMP_SUFFIX)


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "w", **kwargs) -> Iterator:
    """Open a temporary file next to ``path``; on success rename it over ``path``.

    A crash or exception inside the block leaves ``path`` untouched (old content or absent)
    and removes the temporary file; an ``OSError`` that names no file names ``path``.
    """
    path = Path(path)
    with names_path(path):
        with _atomic_write(path, mode, **kwargs) as fh:
            yield fh


@contextlib.contextmanager
def _atomic_write(path: Path, mode: str, **kwargs) -> Iterator:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=_TMP_SUFFIX, dir=path.parent)
    try:
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give what open() would
        with os.fdopen(fd, mode, **kwargs) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


@functools.cache
def _umask() -> int:
    # read once: os.umask can only be read by setting it, which is process-wide (threads)
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_write(path, "wb") as fh:
        fh.write(data)


def check_output_dir(path: str | os.PathLike, what: str = "output folder") -> Path:
    """Make sure ``path`` is, or can be made, a folder stcmot can write, before any work:
    the folder (or, when it is missing, its nearest existing parent) is probed with a
    temporary file; nothing is left behind.

    Raises:
        StcmotError: a file is in the way, or the folder cannot be written (read-only file
            system, permission denied, disk full), naming the path and the cause.
    """
    from stcmot.errors import StcmotError

    path = Path(path)
    probe = path
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if not probe.is_dir():
        raise StcmotError(f"{what}: a file is in the way (expected a folder)", file=probe)
    try:
        with tempfile.NamedTemporaryFile(dir=probe, prefix=".stcmot-probe-"):
            pass
    except OSError as exc:
        raise StcmotError(f"{what}: cannot write here: {exc.strerror or exc}", file=probe) from None
    return path


def check_output_file(
    path: str | os.PathLike,
    what: str = "output file",
    *,
    replaces: Callable[[Path], bool] | None = None,
    kind: str = "",
) -> Path:
    """Make sure ``path`` can be written (its folder writable, not a folder itself), before
    any work; nothing is created at ``path``.

    Args:
        replaces: when given, an existing ``path`` is replaced only if ``replaces(path)`` says
            it is the ``kind`` of file this command writes (an earlier report, an earlier
            export): a checkpoint or anything else given by mistake is never overwritten.

    Raises:
        StcmotError: naming the path and the cause.
    """
    from stcmot.errors import StcmotError

    path = Path(path)
    if path.is_dir():
        raise StcmotError(f"{what}: a folder is in the way (expected a file)", file=path)
    if replaces is not None and path.exists() and not _is_kind(replaces, path):
        raise StcmotError(
            f"{what}: a file that is not {kind} is in the way; it is never replaced: choose "
            "another path, or move that file away",
            file=path,
        )
    check_output_dir(path.parent if str(path.parent) else Path("."), what=what)
    return path


def _is_kind(test: Callable[[Path], bool], path: Path) -> bool:
    try:
        return bool(test(path))
    except Exception:  # unreadable, or not that kind at all
        return False


def is_json_with(*keys: str) -> Callable[[Path], bool]:
    """A test for :func:`check_output_file`: a JSON object with these top-level keys."""

    def test(path: Path) -> bool:
        import json

        data = json.loads(path.read_text(encoding="utf-8"))
        return isinstance(data, dict) and all(k in data for k in keys)

    return test


def is_png(path: Path) -> bool:
    """A test for :func:`check_output_file`: a PNG image."""
    with open(path, "rb") as fh:
        return fh.read(8) == b"\x89PNG\r\n\x1a\n"


@contextlib.contextmanager
def exclusive_lock(path: str | os.PathLike, on_wait=None) -> Iterator[None]:
    """Hold an exclusive advisory lock on the file ``path`` (created if missing) for the block.

    Processes (and threads: each call opens its own file) that lock the same path run their
    blocks one at a time; the lock is released when the block ends or the process dies.
    ``on_wait`` is called once, before blocking, when another holder has the lock.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a+b") as fh:
        if os.name == "nt":  # pragma: no cover - exercised on Windows only
            import msvcrt

            fh.seek(0)
            try:
                msvcrt.locking(fh.fileno(), msvcrt.LK_NBLCK, 1)
            except OSError:
                if on_wait is not None:
                    on_wait()
                while True:  # LK_LOCK gives up after 10 s; keep asking
                    try:
                        msvcrt.locking(fh.fileno(), msvcrt.LK_LOCK, 1)
                        break
                    except OSError:
                        continue
            try:
                yield
            finally:
                fh.seek(0)
                msvcrt.locking(fh.fileno(), msvcrt.LK_UNLCK, 1)
        else:
            import fcntl

            try:
                fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                if on_wait is not None:
                    on_wait()
                fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(fh.fileno(), fcntl.LOCK_UN)
