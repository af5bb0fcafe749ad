"""The writers' guards (used by shadowlab.core.files): the output path check, folder locks
and signals.

* :func:`check_out_path` validates an output folder path and creates nothing: a front end
  calls it before computing, so a bad ``--out`` fails at once, in one line.
* A folder's lock is ``flock`` on the folder itself (no lock file): a writer holds it
  exclusive while it changes the folder's entries, a reader (:func:`reading`) shared. On a
  file system without locks (some network ones) locking is skipped.
* :func:`signals_as_exceptions` turns SIGINT, SIGTERM and SIGHUP into :class:`Interrupted`
  (a KeyboardInterrupt), so ``finally`` blocks clean up; the CLI wraps every command in it.
  :func:`signals_held` holds SIGINT/SIGTERM/SIGHUP back during the few system calls that
  must not be cut short (a set's renames, a clean-up).
"""
from __future__ import annotations

import errno
import os
import signal
import threading
import time
from contextlib import contextmanager
from pathlib import Path

from ..vocab.errors import OutputError

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX: no locks
    fcntl = None

#: Seconds a writer (or a reader) waits for a folder's lock before an OutputError.
LOCK_TIMEOUT_S = 60.0
_HELD_SIGNALS = tuple(getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n))
_NO_LOCKS = {errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOTSUP, errno.EBADF, errno.EINVAL}


def reason(exc: OSError) -> str:
    """What the system said, for a one-line message."""
    return exc.strerror or str(exc) or type(exc).__name__


def _ancestor(path: Path) -> Path:
    """The nearest existing folder of ``path`` (itself if it is one); OutputError if a file
    is in the way."""
    p = path
    while True:
        if os.path.lexists(p) and not p.exists():
            raise OutputError(f"cannot create output folder {path}: {p} is a broken link")
        if p.exists():
            if not p.is_dir():
                raise OutputError(f"cannot create output folder {path}: {p} is not a folder")
            return p
        if p.parent == p:
            return p
        p = p.parent


def check_out_path(path, names=()) -> Path:
    """Validate an output folder path without creating anything; returns it as a Path.

    OutputError (one line, naming the path and the reason) if the path is empty, names a
    file, runs through a file, has a name too long for the file system, lies on a read-only
    file system or in a folder this process may not write, or if one of ``names`` (files the
    command will write) is a folder inside it.
    """
    text = "" if path is None else os.fsdecode(os.fspath(path))
    if not text.strip():
        raise OutputError("the output folder path is empty: name a folder (e.g. --out results)")
    if "\x00" in text:
        raise OutputError(f"output folder {text!r} contains a NUL character")
    out = Path(text)
    try:
        if out.exists() and not out.is_dir():
            raise OutputError(f"output path {out} exists and is not a folder")
        base = _ancestor(out)
    except OSError as exc:
        raise OutputError(f"cannot create output folder {out}: {reason(exc)}") from None
    try:
        name_max = os.pathconf(base, "PC_NAME_MAX")
        path_max = os.pathconf(base, "PC_PATH_MAX")
    except (OSError, ValueError, AttributeError):
        name_max, path_max = 255, 4096
    for part in out.parts:
        if len(os.fsencode(part)) > name_max:
            raise OutputError(f"cannot create output folder {out}: File name too long (a name of "
                              f"{len(os.fsencode(part))} bytes; the limit is {name_max})")
    if len(os.fsencode(str(out.absolute()))) >= path_max:
        raise OutputError(f"cannot create output folder {out}: File name too long (the path is over {path_max} bytes)")
    what = f"cannot write into output folder {out}" if base == out else f"cannot create output folder {out}: {base}"
    try:
        if os.statvfs(base).f_flag & os.ST_RDONLY:
            raise OutputError(f"{what}: Read-only file system")
    except (OSError, AttributeError):
        pass
    if not os.access(base, os.W_OK | os.X_OK):
        raise OutputError(f"{what}: Permission denied")
    for name in names:
        check_not_a_folder(out / name)
    return out


def check_not_a_folder(target: Path) -> None:
    """OutputError if a folder is where the file ``target`` goes."""
    if os.path.isdir(target) and not os.path.islink(target):
        raise OutputError(f"cannot write {target}: a folder is in the way")


def make_dirs(out: Path) -> list:
    """mkdir -p; returns the folders created (deepest last)."""
    missing = []
    p = out
    while not p.exists() and p.parent != p:
        missing.append(p)
        p = p.parent
    created = []
    for p in reversed(missing):
        try:
            p.mkdir()
        except FileExistsError:
            if not p.is_dir():
                raise OutputError(f"output path {p} exists and is not a folder") from None
        except OSError as exc:
            raise OutputError(f"cannot create output folder {out}: {reason(exc)}") from None
        else:
            created.append(p)
    return created


def flock(fd: int, exclusive: bool, wait: bool, timeout: float = LOCK_TIMEOUT_S) -> bool:
    """flock ``fd``; False if ``wait`` is off and someone else holds it. A file system without
    locks counts as locked by us (True)."""
    if fcntl is None:
        return True
    mode = (fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH) | fcntl.LOCK_NB
    deadline = time.monotonic() + timeout
    while True:
        try:
            fcntl.flock(fd, mode)
            return True
        except BlockingIOError:
            if not wait:
                return False
            if time.monotonic() >= deadline:
                raise TimeoutError from None
            time.sleep(0.02)
        except OSError as exc:
            if exc.errno in _NO_LOCKS:
                return True
            raise


def open_dir(path) -> int:
    """A folder's descriptor (for flock and fsync)."""
    return os.open(path, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))


@contextmanager
def folder_lock(folder: Path, exclusive: bool = True, timeout: float | None = None):
    """The folder's lock (flock on the folder itself), waiting up to ``timeout`` seconds."""
    timeout = LOCK_TIMEOUT_S if timeout is None else timeout
    try:
        fd = open_dir(folder)
    except OSError as exc:
        raise OutputError(f"cannot open output folder {folder}: {exc.strerror or exc}") from None
    try:
        try:
            flock(fd, exclusive, wait=True, timeout=timeout)
        except TimeoutError:
            raise OutputError(f"{folder} is busy: another shadowlab command has been writing or reading it for "
                              f"{timeout:g} s; try again when it has finished") from None
        yield
    finally:
        os.close(fd)


@contextmanager
def reading(folder, timeout: float | None = None):
    """Hold ``folder``'s lock shared while reading a set from it: a writer's renames wait
    until the reader is done (no lock if the folder does not exist or cannot be opened)."""
    try:
        fd = open_dir(folder)
    except OSError:
        yield
        return
    try:
        timeout = LOCK_TIMEOUT_S if timeout is None else timeout
        try:
            flock(fd, exclusive=False, wait=True, timeout=timeout)
        except TimeoutError:
            raise OutputError(f"{folder} is busy: another shadowlab command has been writing it for {timeout:g} s; "
                              "try again when it has finished") from None
        yield
    finally:
        os.close(fd)


@contextmanager
def signals_held():
    """SIGINT, SIGTERM and SIGHUP wait until the block is done (main thread only), then are
    raised again under the handlers of before."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending, previous = [], {}

    def hold(signum, frame):
        pending.append(signum)

    for s in _HELD_SIGNALS:
        old = signal.getsignal(s)
        if old is not None and old is not signal.SIG_IGN:
            previous[s] = signal.signal(s, hold)
    try:
        yield
    finally:
        for s, old in previous.items():
            signal.signal(s, old)
        for s in dict.fromkeys(pending):
            signal.raise_signal(s)


class Interrupted(KeyboardInterrupt):
    """SIGINT, SIGTERM or SIGHUP, raised as an exception by :func:`signals_as_exceptions` (a
    KeyboardInterrupt, so every ``finally`` and output set cleans up as on Ctrl-C)."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


# Signals received inside signals_as_exceptions (so a swallowed one can be raised again).
_stops = []


@contextmanager
def signals_as_exceptions():
    """While inside (main thread), SIGINT, SIGTERM and SIGHUP raise :class:`Interrupted`.
    Signals a parent set to be ignored (or that have a handler of their own) are left alone;
    the previous handlers come back on exit. The CLI wraps every command in it."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def stop(signum, frame):
        _stops.append(signum)
        raise Interrupted(signum)

    previous = {}
    for s in _HELD_SIGNALS:
        if signal.getsignal(s) in (signal.SIG_DFL, signal.default_int_handler):
            previous[s] = signal.signal(s, stop)
    try:
        yield
    finally:
        for s, old in previous.items():
            signal.signal(s, old)
        _stops.clear()


def check_stop() -> None:
    """Raise :class:`Interrupted` again if a signal came inside signals_as_exceptions and its
    exception was swallowed (some libraries wrap imports in ``except BaseException``): the
    output sets call it before writing, so such a signal still stops the command there."""
    if _stops:
        raise Interrupted(_stops[0])


def fsync_dir(folder) -> None:
    """Make a folder's renames durable (best effort)."""
    try:
        fd = open_dir(folder)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
