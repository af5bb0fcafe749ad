"""The sweep's folder: the results table, its part files, the reference cache and the lock.

Layout of ``DIR`` (docs/sweeps.md):

``results.parquet``, ``results.csv``
    the table: one row per cell ever measured into DIR (the cell key ``cell`` is unique).
``parts/part-<run>-<n>.parquet``
    rows of cells finished since the last merge; one file per finished group of cells,
    written as the group finishes. Merged into results.* (and then deleted) every
    :data:`MERGE_EVERY_S` seconds or more (a large table merges less often) and at the end.
``references/<key>.npz``
    each (scene, view, light) reference, kept so a rerun or a changed SPEC does not trace it again.
``sweep.json``
    what the last sweep into DIR did: SPEC, counts, wall time, cluster.

Every file is written to a temporary name and renamed into place
(:func:`shadowlab.core.files.atomic_write_bytes`), so the folder never holds a half-written
table: a crash loses only the cells in flight. A reader takes results.parquet and the
parts, the later row of a cell winning. ``.sweep.lock`` (an advisory lock) keeps two
sweeps from writing one folder at once.
"""
from __future__ import annotations

import io
import time
from pathlib import Path

import numpy as np

from ..vocab.errors import DependencyError, OutputError
from ..core.files import atomic_write_bytes, prepare_out_dir, save_npz

RESULTS, CSV, PARTS, REFERENCES, LOCK, INFO = ("results.parquet", "results.csv", "parts", "references",
                                               ".sweep.lock", "sweep.json")
#: Seconds between merges of the part files into results.parquet / results.csv during a sweep
#: (at least; and at least MERGE_COST_FACTOR times as long as the last merge took).
MERGE_EVERY_S = 10.0
MERGE_COST_FACTOR = 10.0
LEADING = ("cell", "scene", "scene_digest", "view", "azimuth_deg", "elevation_deg", "light_x", "light_y", "light_z",
           "light_size", "resolution", "image_width", "image_height", "reference_samples", "reference_seed",
           "technique", "setting", "is_default")
TRAILING = ("visibility_s", "metrics_s", "light_pass_s", "camera_pass_s", "reference_s", "error", "warnings",
            "worker", "finished_utc", "shadowlab_version")
SORT = ("scene", "view", "light_x", "light_y", "light_z", "light_size", "resolution", "technique", "setting")


def pandas():
    """pandas, or DependencyError naming the extra (pyarrow is checked too: the table is Parquet)."""
    try:
        import pandas as pd
        import pyarrow  # noqa: F401
    except ImportError as exc:
        raise DependencyError(f"sweeps need the 'sweep' extra ({exc.name} is missing): "
                              "pip install 'shadowlab[sweep]'") from None
    return pd


def order_columns(df):
    params = sorted(c for c in df.columns if c.startswith("param_"))
    lead = [c for c in LEADING if c in df.columns]
    trail = [c for c in TRAILING if c in df.columns]
    middle = [c for c in df.columns if c not in lead and c not in trail and c not in params]
    return df[lead + params + middle + trail]


def normalise(df):
    """One dtype per kind of column, whatever rows or part files the table was built from:
    integers -> Int64, booleans -> boolean (both nullable), other numbers -> float64, text ->
    pandas' default string dtype, a column without any value -> float64 NaN."""
    pd = pandas()
    text = pd.Series(["x"]).dtype
    out = {}
    for name in df.columns:
        s = df[name]
        if s.dtype.kind in "iu":
            s = s.astype("Int64")
        elif s.dtype.kind == "b":
            s = s.astype("boolean")
        elif s.dtype == object:
            values = s.dropna()
            if not len(values):
                s = s.astype("float64")
            elif all(isinstance(v, (bool, np.bool_)) for v in values):
                s = s.astype("boolean")
            elif all(isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_)) for v in values):
                s = s.astype("Int64")
            elif all(isinstance(v, (int, float, np.integer, np.floating)) for v in values):
                s = pd.to_numeric(s).astype("float64")
            else:
                s = s.astype(text)
        out[name] = s
    return pd.DataFrame(out, index=df.index)


def frame(rows):
    """The rows of a part file (columns without any value are left out: they type nothing)."""
    pd = pandas()
    names = list(dict.fromkeys(k for r in rows for k in r))
    df = pd.DataFrame({k: pd.Series([r.get(k) for r in rows], dtype=object) for k in names})
    df = df[[k for k in names if df[k].notna().any() or k in ("cell", "error")]]
    return order_columns(normalise(df))


class Table:
    """The table of one sweep folder; ``open`` takes the lock (and creates the folder)."""

    def __init__(self, out):
        self.out = Path(out)
        self.parts = self.out / PARTS
        self.references = self.out / REFERENCES
        self.run_id = f"{time.time_ns():x}"
        self.seq = 0
        self.last_merge = time.monotonic()
        self.merge_seconds = 0.0
        self._lock = None

    # -- lifetime
    def open(self) -> "Table":
        prepare_out_dir(self.out)
        for folder in (self.parts, self.references):
            prepare_out_dir(folder)
        try:
            import fcntl
        except ImportError:  # pragma: no cover - not POSIX: no lock
            fcntl = None
        self._lock = open(self.out / LOCK, "a+")
        if fcntl is not None:
            try:
                fcntl.flock(self._lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                self._lock.close()
                self._lock = None
                raise OutputError(f"another sweep is writing to {self.out}") from None
        for folder in (self.out, self.parts, self.references):  # temporaries of a crashed writer
            for tmp in folder.glob(".*.tmp"):
                tmp.unlink(missing_ok=True)
        return self

    def close(self) -> None:
        if self._lock is not None:
            self._lock.close()
            self._lock = None

    def __enter__(self):
        return self.open()

    def __exit__(self, *exc):
        self.close()

    # -- reading
    def _part_files(self):
        return sorted(self.parts.glob("part-*.parquet")) if self.parts.is_dir() else []

    def read(self):
        """Every row in the folder (results.parquet, then the parts), one per cell (the latest)."""
        pd = pandas()
        frames = []
        if (self.out / RESULTS).is_file():
            frames.append(pd.read_parquet(self.out / RESULTS))
        frames += [pd.read_parquet(p) for p in self._part_files()]
        frames = [f for f in frames if len(f)]
        if not frames:
            return None
        df = pd.concat(frames, ignore_index=True) if len(frames) > 1 else frames[0]
        df = df.drop_duplicates("cell", keep="last")
        for name in ("error", "warnings"):
            if name not in df.columns:
                df[name] = None
        df = normalise(df)
        sort = [c for c in SORT if c in df.columns]
        return order_columns(df.sort_values(sort, kind="stable").reset_index(drop=True))

    @staticmethod
    def done_keys(df, retry_errors: bool = False) -> set:
        """Keys of the cells in the table (without the errored ones with ``retry_errors``)."""
        if df is None:
            return set()
        if retry_errors and "error" in df.columns:
            df = df[df["error"].isna()]
        return set(df["cell"])

    # -- writing
    def write_part(self, rows) -> Path:
        """One finished group's rows, as a new part file (atomically)."""
        self.seq += 1
        path = self.parts / f"part-{self.run_id}-{self.seq:06d}.parquet"
        buf = io.BytesIO()
        frame(rows).to_parquet(buf, index=False)
        atomic_write_bytes(path, buf.getvalue())
        return path

    def merge(self, keep=None):
        """Rewrite results.parquet and results.csv from everything in the folder, then delete the
        merged part files (a crash in between leaves rows twice, which :meth:`read` resolves);
        with ``keep`` (cell keys) drop every other cell. Returns the table (None: no row)."""
        t0 = time.monotonic()
        parts = self._part_files()
        df = self.read()
        if df is not None and keep is not None:
            df = df[df["cell"].isin(keep)].reset_index(drop=True)
        if df is not None and (len(df) or keep is not None):
            buf = io.BytesIO()
            df.to_parquet(buf, index=False)
            atomic_write_bytes(self.out / RESULTS, buf.getvalue())
            atomic_write_bytes(self.out / CSV, df.to_csv(index=False).encode())
            for p in parts:
                p.unlink(missing_ok=True)
        self.last_merge = time.monotonic()
        self.merge_seconds = self.last_merge - t0
        return df if df is not None and (len(df) or keep is not None) else None

    def merge_due(self) -> bool:
        wait = max(MERGE_EVERY_S, MERGE_COST_FACTOR * self.merge_seconds)
        return time.monotonic() - self.last_merge >= wait

    # -- the reference cache
    def reference_path(self, key) -> Path:
        return self.references / f"{key}.npz"

    def save_reference(self, ref) -> None:
        line = np.asarray(ref["line"], dtype=np.float64) if ref["line"] is not None else np.zeros(0)
        save_npz(self.reference_path(ref["key"]), hard=ref["hard"], soft=ref["soft"], line=line,
                 seconds=np.float64(ref["seconds"]), rays=np.int64(ref["rays"]))

    def load_reference(self, key):
        """The cached reference of ``key``, or None (a damaged file counts as missing)."""
        path = self.reference_path(key)
        if not path.is_file():
            return None
        try:
            with np.load(path) as z:
                line = z["line"]
                return {"key": key, "hard": z["hard"], "soft": z["soft"],
                        "line": None if line.size == 0 else tuple(tuple(map(float, p)) for p in line),
                        "seconds": float(z["seconds"]), "rays": int(z["rays"]), "worker": "cache"}
        except (OSError, ValueError, KeyError):
            return None
