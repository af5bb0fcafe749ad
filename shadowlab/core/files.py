"""Writing outputs: one file atomically, and the files of one command as one set.

One file (:func:`atomic_write_bytes`, :func:`save_npy`, ...) is written to a temporary name
in its folder, fsynced and renamed into place: no truncated file ever looks valid.

A command's files are written as a set with :class:`OutputSet` (docs/outputs.md), so a
reader never sees files of two runs side by side:

1. ``check_out_path`` (shadowlab.core.guards) validates the folder path and creates nothing
   (a front end calls it before computing, so a bad ``--out`` fails at once).
2. Opening the set creates the folder, takes the **folder lock** (``flock`` on the folder
   itself; exclusive, held only while the folder's entries change), cleans up what dead
   writers left (staging folders no live process holds) and creates a private staging folder
   ``DIR/.shadowlab-staging-<kind>-<run>`` that its writer keeps locked.
3. The files are written into the staging folder. On any error, SIGINT or (in the CLI,
   shadowlab.core.guards.signals_as_exceptions) SIGTERM/SIGHUP, the staging folder is
   removed: ``DIR`` is exactly as before.
4. Commit: the manifest ``.shadowlab-set-<kind>.json`` (run id, each file's size and SHA-256)
   is written last into the staging folder -- the commit point. Then, under the folder lock
   and with SIGINT/SIGTERM/SIGHUP held back, each file is renamed into ``DIR``, the files of
   the previous set of this kind that the new set lacks are removed, and the manifest is
   renamed last. Files that no manifest lists (the user's) are never touched.

SIGKILL or a power cut during the renames (a few system calls) leaves a committed staging
folder: the next writer into ``DIR`` finishes its renames first. Until then the manifest in
``DIR`` is the previous one, so :func:`verify_set` reports the mismatch; a reader that holds
:func:`reading` (a shared lock) never sees a set half renamed.
"""
from __future__ import annotations

import glob
import hashlib
import json
import mmap
import os
import re
import shutil
import stat
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from ..vocab.constants import __version__
from ..vocab.errors import OutputError
from .encoders import json_bytes, npy_bytes, npz_writer, png_bytes
from .guards import (check_not_a_folder, check_out_path, check_stop, flock, folder_lock, fsync_dir, make_dirs,
                     open_dir, reading, reason, signals_held)

MANIFEST_FORMAT = "shadowlab-output-set"
MANIFEST_VERSION = 1
MANIFEST_PREFIX = ".shadowlab-set-"
STAGING_PREFIX = ".shadowlab-staging-"
#: Tests only: seconds to sleep after each file written into staging and after each rename.
TEST_DELAY_ENV = "SHADOWLAB_TEST_WRITE_DELAY"
_KIND = re.compile(r"[a-z][a-z0-9_]*")


def manifest_name(kind: str) -> str:
    """The manifest of a set of ``kind`` (render, reference, compare, export, check, bench)."""
    return f"{MANIFEST_PREFIX}{kind}.json"


# ---------------------------------------------------------------------------------------
# Errors and paths


def _shown(path) -> Path:
    """The path a user knows: a file in a staging folder is shown where it will be."""
    path = Path(path)
    if path.parent.name.startswith(STAGING_PREFIX):
        return path.parent.parent / path.name
    return path


def _output_error(path, exc: OSError) -> OutputError:
    return OutputError(f"cannot write {_shown(path)}: {reason(exc)}")


def prepare_out_dir(path) -> Path:
    """Create the output folder (and parents) if needed; OutputError if it cannot be one."""
    out = check_out_path(path)
    make_dirs(out)
    return out


# ---------------------------------------------------------------------------------------
# One file


def _write_file(path: Path, data) -> None:
    """Temporary file in the same folder, fsync, rename; raises OSError (no temporary left).
    The temporary is flocked until renamed, so a clean-up never takes a live one for stale.
    ``data``: bytes, or a function that writes the file into the binary file object it is
    given (large archives go to the file directly, without a copy in memory)."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        flock(fd, exclusive=True, wait=False)
        if callable(data):
            with os.fdopen(fd, "wb", closefd=False) as f:
                data(f)
        else:
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view):]
        os.fsync(fd)
        os.fchmod(fd, 0o666 & ~_umask())  # mkstemp creates 0600; give the file the usual mode
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    finally:
        os.close(fd)


def atomic_write_bytes(path, data) -> None:
    """Write ``data`` (bytes, or a function writing into a binary file object) to ``path`` via
    a temporary file in the same folder and an atomic rename; OutputError (path and reason)
    if the system refuses."""
    path = Path(path)
    try:
        _write_file(path, data)
    except OSError as exc:
        raise _output_error(path, exc) from exc


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def save_npy(path, array) -> None:
    atomic_write_bytes(path, npy_bytes(array))


def save_npz(path, *, compress: bool = False, **arrays) -> None:
    atomic_write_bytes(path, npz_writer(compress=compress, **arrays))


def save_png(path, image_uint8) -> None:
    atomic_write_bytes(path, png_bytes(image_uint8))


def save_json(path, obj) -> None:
    atomic_write_bytes(path, json_bytes(obj))


def _test_delay() -> None:
    try:
        delay = float(os.environ.get(TEST_DELAY_ENV, "0") or 0)
    except ValueError:
        return
    if delay > 0:
        time.sleep(delay)


# ---------------------------------------------------------------------------------------
# Sets


def _sha256(path) -> str:
    """The SHA-256 of a file, hashed from a read-only mapping in one call: hashlib releases the
    GIL for the whole file, where a loop of 1 MB reads (a writer thread hashing a 60 MB npz
    beside threads computing in NumPy) waited for the GIL again at every block."""
    with open(path, "rb") as f:
        size = os.fstat(f.fileno()).st_size
        if size == 0:
            return hashlib.sha256(b"").hexdigest()
        with mmap.mmap(f.fileno(), size, access=mmap.ACCESS_READ) as view:
            return hashlib.sha256(view).hexdigest()


def read_manifest(path) -> dict | None:
    """A set's manifest (``DIR/.shadowlab-set-<kind>.json``), or None if absent or not one."""
    try:
        doc = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(doc, dict) or doc.get("format") != MANIFEST_FORMAT or not isinstance(doc.get("files"), list):
        return None
    return doc


def _members(doc: dict) -> dict:
    return {f["name"]: f for f in doc["files"]}


def _remove_if_unchanged(path: Path, sha256: str) -> None:
    """Remove a file of an earlier set unless someone has changed it since (then it is theirs)."""
    try:
        if stat.S_ISREG(os.lstat(path).st_mode) and _sha256(path) == sha256:
            os.unlink(path)
    except OSError:
        pass


def _remove_stale_temporaries(out: Path, names) -> None:
    """Temporary files of ``names`` that a killed writer left in ``out`` (no one holds them)."""
    for name in names:
        for tmp in out.glob(f".{glob.escape(name)}.*.tmp"):
            try:
                fd = os.open(tmp, os.O_RDONLY)
            except OSError:
                continue
            try:
                if flock(fd, exclusive=True, wait=False):
                    os.unlink(tmp)
            except OSError:
                pass
            finally:
                os.close(fd)


class _InTheWay(OutputError):
    """A folder where a file of the set goes: found before any rename."""


def _apply(out: Path, staging: Path) -> None:
    """Rename a committed staging folder's files into ``out`` (idempotent: finishes a swap a
    killed writer began). The caller holds the folder lock."""
    manifests = sorted(staging.glob(MANIFEST_PREFIX + "*.json"))
    doc = read_manifest(manifests[0]) if manifests else None
    if doc is None:
        raise OutputError(f"{staging} holds no manifest")
    mname = manifests[0].name
    names = [f["name"] for f in doc["files"]]
    todo = [n for n in names if os.path.lexists(staging / n)]
    for n in todo:
        target = out / n
        if os.path.lexists(target) and stat.S_ISDIR(os.lstat(target).st_mode):
            raise _InTheWay(f"cannot write {target}: a folder is in the way")
    previous = read_manifest(out / mname)
    for n in todo:
        os.replace(staging / n, out / n)
        _test_delay()
    if previous is not None:
        for n, f in _members(previous).items():
            if n not in names:
                _remove_if_unchanged(out / n, f.get("sha256", ""))
    for other in sorted(out.glob(MANIFEST_PREFIX + "*.json")):
        theirs = read_manifest(other) if other.name != mname else None
        if theirs is None or not set(_members(theirs)) & set(names):
            continue
        kept = [f for f in theirs["files"] if f["name"] not in names]
        replaced = dict(theirs.get("replaced", {}), **{f["name"]: f"{doc['command']} {doc['run_id']}"
                                                         for f in theirs["files"] if f["name"] in names})
        _write_file(other, json_bytes(dict(theirs, files=kept, replaced=replaced)))
    os.replace(staging / mname, out / mname)
    fsync_dir(out)
    _remove_stale_temporaries(out, names + [mname])
    shutil.rmtree(staging, ignore_errors=True)


def _clean_dead_writers(out: Path) -> None:
    """Staging folders no live writer holds: finish the committed ones, remove the others.
    The caller holds the folder lock."""
    try:
        entries = [e for e in os.scandir(out) if e.name.startswith(STAGING_PREFIX) and e.is_dir(follow_symlinks=False)]
    except OSError:
        return
    for entry in entries:
        staging = Path(entry.path)
        if _held(staging):
            continue  # a live writer's (a dead one's cannot come back: new ones are locked under the folder lock)
        try:
            staged = [read_manifest(m) for m in staging.glob(MANIFEST_PREFIX + "*.json")]
            if staged and staged[0] is not None:
                current = read_manifest(out / manifest_name(staged[0]["command"])) or {}
                if current.get("committed_ns", -1) < staged[0].get("committed_ns", 0):
                    _apply(out, staging)  # else a later set of its kind is in place already
        except (OSError, OutputError):
            pass
        shutil.rmtree(staging, ignore_errors=True)


def recover(out_dir) -> None:
    """Finish the renames of a set whose writer was killed (SIGKILL, power cut) after its
    commit point, and remove the staging folders and temporaries of dead writers, in
    ``out_dir``: what every writer into the folder does first."""
    out = Path(out_dir)
    if out.is_dir():
        with folder_lock(out), signals_held():
            _clean_dead_writers(out)


def _held(staging: Path) -> bool:
    """Whether a live writer holds a staging folder."""
    try:
        fd = open_dir(staging)
    except OSError:
        return False
    try:
        return not flock(fd, exclusive=True, wait=False)
    finally:
        os.close(fd)


class OutputSet:
    """The files of one command, written as one set into ``out_dir`` (module docstring).

    ::

        with OutputSet(out_dir, "render") as s:
            s.save_npy("visibility.npy", vis)
            draw_figure(s.path("plot.png"))   # any writer of a path works too
        s.paths                                 # the files, where they now are

    ``kind`` names the set (its manifest is ``.shadowlab-set-<kind>.json``); a new set of a
    kind replaces the previous one of that kind whole, and takes over any file another
    kind's set had (that manifest then lists it under ``replaced``). ``names`` (optional):
    the files the set will have, checked for a folder in the way before anything is written.
    Every OSError becomes an OutputError naming the file and the reason.

    ``writers`` > 0: the ``save_*`` / ``write_bytes`` calls return at once and that many
    threads encode (PNG, npz), write, fsync and hash the files, while the caller computes the
    next one (zlib, hashlib and the file system release the GIL); the first error is raised
    by the next call or by the commit, which waits for every file. The arrays given must not
    change until then. Files are the same bytes as written directly.
    """

    def __init__(self, out_dir, kind: str, names=(), writers: int = 0):
        if not _KIND.fullmatch(kind):
            raise ValueError(f"set kind must match {_KIND.pattern}, got {kind!r}")
        self.out = check_out_path(out_dir, names)
        self.kind = kind
        self.run_id = f"{time.strftime('%Y%m%dT%H%M%S')}-{os.getpid()}-{os.urandom(3).hex()}"
        self.names = []
        self.paths = []
        self.staging = None
        self._fd = None
        self._created = []
        self._pool = ThreadPoolExecutor(writers, thread_name_prefix="shadowlab-write") if writers > 0 else None
        self._pending = []   # futures of the background writes
        self._digests = {}   # name -> (bytes, sha256) of the files written through write_bytes

    # -- lifetime
    def __enter__(self) -> "OutputSet":
        self.open()
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.commit()
            return False
        self.abort()
        if isinstance(exc, OSError) and not isinstance(exc, OutputError):
            raise _output_error(exc.filename or self.out, exc) from exc
        return False

    def open(self) -> "OutputSet":
        """Create the folder and the staging folder (cleaning up after dead writers first)."""
        check_stop()
        self._created = make_dirs(self.out)
        try:
            with folder_lock(self.out), signals_held():
                _clean_dead_writers(self.out)
                staging = self.out / f"{STAGING_PREFIX}{self.kind}-{self.run_id}"
                try:
                    staging.mkdir()
                    self.staging = staging
                    self._fd = open_dir(staging)
                except OSError as exc:
                    raise OutputError(f"cannot write into output folder {self.out}: {reason(exc)}") from None
                flock(self._fd, exclusive=True, wait=False)
        except BaseException:
            self.abort()
            raise
        return self

    def abort(self) -> None:
        """Remove the staging folder (and the folders this set created, if empty)."""
        self._drain(cancel=True)
        with signals_held():
            if self.staging is not None:
                shutil.rmtree(self.staging, ignore_errors=True)
                self.staging = None
            self._close()
            for folder in reversed(self._created):
                try:
                    folder.rmdir()
                except OSError:
                    break
            self._created = []

    def _close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    # -- writing
    def path(self, name: str) -> Path:
        """Where to write the set's file ``name`` now (inside the staging folder)."""
        if self.staging is None:
            raise OutputError("the output set is not open")
        if not name or name != Path(name).name or name.startswith(".") or name in (".", ".."):
            raise ValueError(f"an output set's file is a plain, visible file name, got {name!r}")
        if name not in self.names:
            self.names.append(name)
        self._digests.pop(name, None)  # (re)written from now on
        return self.staging / name

    def write_bytes(self, name: str, data, encode=None) -> None:
        """Write the set's file ``name``: ``data`` bytes, or a function writing into a binary
        file; with ``encode``, the bytes or function are ``encode(data)`` (in a writer thread
        when the set has writers)."""
        path = self.path(name)
        if self._pool is None:
            self._write(name, path, data if encode is None else encode(data))
            return
        self._raise_failed()
        self._pending.append(self._pool.submit(lambda: self._write(name, path, data if encode is None else
                                                                   encode(data))))

    def _write(self, name: str, path: Path, data) -> None:
        try:
            _write_file(path, data)
            # Hashed now, while the file is in the page cache (bytes: without reading it back).
            self._digests[name] = (path.stat().st_size, hashlib.sha256(data).hexdigest() if not callable(data)
                                   else _sha256(path))
        except OSError as exc:
            raise _output_error(path, exc) from exc
        _test_delay()

    def _raise_failed(self) -> None:
        """The error of the first background write that failed, if any."""
        for future in self._pending:
            if future.done() and future.exception() is not None:
                self._drain(cancel=True)
                raise future.exception()

    def _drain(self, cancel: bool = False) -> None:
        """Wait for the background writes (``cancel``: those not started are dropped, errors
        ignored); else raise the first error. Interrupted, the writes stay pending."""
        if cancel:
            for future in self._pending:
                future.cancel()
        errors = [f.exception() for f in self._pending if not f.cancelled() and f.exception() is not None]
        self._pending = []
        if errors and not cancel:
            raise errors[0]

    def save_npy(self, name, array) -> None:
        self.write_bytes(name, array, encode=npy_bytes)

    def save_npz(self, name, *, compress: bool = False, **arrays) -> None:
        self.write_bytes(name, npz_writer(compress=compress, **arrays))

    def save_png(self, name, image_uint8) -> None:
        self.write_bytes(name, image_uint8, encode=png_bytes)

    def save_json(self, name, obj) -> None:
        self.write_bytes(name, json_bytes(obj))

    # -- commit
    def commit(self) -> list:
        """Write the manifest (the commit point) and rename the set into the folder."""
        if self.staging is None:
            raise OutputError("the output set is not open")
        try:
            self._drain()
            files = []
            for name in self.names:
                p = self.staging / name
                if not p.is_file():
                    raise OutputError(f"cannot write {self.out / name}: it was never written")
                size, sha256 = self._digests.get(name) or (p.stat().st_size, _sha256(p))
                files.append({"name": name, "bytes": size, "sha256": sha256})
            doc = {"format": MANIFEST_FORMAT, "version": MANIFEST_VERSION, "command": self.kind,
                   "run_id": self.run_id, "written_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                   "committed_ns": time.time_ns(), "shadowlab_version": __version__, "files": files}
            fsync_dir(self.staging)
            check_stop()
            _write_file(self.staging / manifest_name(self.kind), json_bytes(doc))
            fsync_dir(self.staging)
            with folder_lock(self.out), signals_held():
                _clean_dead_writers(self.out)  # one killed amid its renames since we opened goes first
                try:
                    _apply(self.out, self.staging)
                except _InTheWay:
                    raise
                except OSError as exc:
                    self.staging = None  # committed: the next writer finishes it
                    raise OutputError(f"cannot finish writing the files into {self.out}: {reason(exc)} "
                                      f"(the next shadowlab command writing there completes them)") from exc
        except BaseException as exc:
            self.abort()
            if isinstance(exc, OSError) and not isinstance(exc, OutputError):
                raise _output_error(exc.filename or self.out, exc) from exc
            raise
        self.staging = None
        self._created = []
        self._close()
        self.paths = [self.out / n for n in self.names]
        return self.paths


def verify_set(out_dir, kind: str | None = None, names=None) -> list:
    """What a reader should know about the sets in ``out_dir`` (empty list: every set whole).

    Checks each manifest (of ``kind``, or all), optionally only its files in ``names``: the
    file exists with the recorded size and SHA-256; and that no writer left a committed
    staging folder unfinished. Holds the folder's lock shared while it reads.
    """
    out = Path(out_dir)
    problems = []
    if not out.is_dir():
        return [f"{out} is not a folder"]
    with reading(out):
        pattern = manifest_name(kind) if kind else MANIFEST_PREFIX + "*.json"
        for mpath in sorted(out.glob(pattern)):
            doc = read_manifest(mpath)
            if doc is None:
                problems.append(f"{mpath} is not a readable manifest")
                continue
            for name, f in _members(doc).items():
                if names is not None and name not in names:
                    continue
                p = out / name
                if not p.is_file():
                    problems.append(f"{p} is missing from the {doc['command']} set {doc['run_id']}")
                elif p.stat().st_size != f["bytes"] or _sha256(p) != f["sha256"]:
                    problems.append(f"{p} is not the file of the {doc['command']} set {doc['run_id']} "
                                    f"(changed since, or an unfinished write)")
        for staging in sorted(out.glob(STAGING_PREFIX + (f"{kind}-*" if kind else "*"))):
            pending = names is None or any(os.path.lexists(staging / n) for n in names)
            if pending and any(staging.glob(MANIFEST_PREFIX + "*.json")) and not _held(staging):
                problems.append(f"{staging} is a committed set not yet renamed into place (a killed writer; "
                                f"the next shadowlab command writing into {out} finishes it)")
    return problems
