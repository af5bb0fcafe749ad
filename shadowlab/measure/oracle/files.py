"""Reading another renderer's buffer file, before any convention is applied.

:func:`load_buffer` reads ``.npy``, ``.npz``, 8/16-bit PNG, TIFF and OpenEXR files into a
:class:`LoadedBuffer` (float64, integer encodings scaled to [0, 1]); every problem with the
file is a :class:`BufferFileError`. The size a file declares (the .npy header, the PNG
header, the TIFF's first series, the EXR data window) is read before anything is decoded:
more values than the buffer can hold (``max_values``), than the file can contain, or than
fit in memory is refused, so a small compressed file cannot inflate to gigabytes.
"""
from __future__ import annotations

import math
import struct
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...vocab.errors import ParameterError, ShadowlabError, closest, escape, show
from ...core.document import file_problem
from ...core.memory import check_bytes

BUFFER_SUFFIXES = (".npy", ".npz", ".png", ".tif", ".tiff", ".exr")
# Array names tried in an .npz with several arrays, per kind.
NPZ_DEFAULT_NAMES = {"visibility": ("visibility", "vis"), "depth": ("depth",), "shadow_map": ("depth", "shadow_map")}
# Channel letters of an image, in index order (also the --convention channel=R|G|B|A names).
CHANNEL_NAMES = "RGBA"
# Float64 copies of a buffer made while it is read, converted and compared (bytes per value).
WORKING_BYTES_PER_VALUE = 4 * 8
# Values per pixel of a PNG of each colour type (grey, RGB, palette -> RGBA at most, grey+alpha, RGBA).
PNG_CHANNELS = {0: 1, 2: 3, 3: 4, 4: 2, 6: 4}


class BufferFileError(ShadowlabError):
    """Another renderer's buffer file cannot be read, or has the wrong shape or layout."""


@dataclass
class LoadedBuffer:
    """Another renderer's buffer as read from a file, before any convention is applied.

    data: float64 array, 2D (H, W), 3D (H, W, C) for images with channels or (F, R, R) for
    cube faces. Integer encodings are divided by their maximum (255, 65535, ...) to [0, 1].
    quantum: the step of an integer encoding in those units (0 for float data).
    """

    data: np.ndarray
    path: str
    encoding: str
    quantum: float = 0.0
    array: str | None = None
    channels: tuple = ()


def _normalise(a: np.ndarray, path) -> tuple[np.ndarray, float]:
    a = np.asarray(a)
    if a.dtype == bool:
        return a.astype(np.float64), 0.0
    if a.dtype.kind == "u":
        top = float(np.iinfo(a.dtype).max)
        return a.astype(np.float64) / top, 1.0 / top
    if a.dtype.kind == "f":
        return a.astype(np.float64), 0.0
    raise BufferFileError(f"{path}: unsupported data type {a.dtype} (use float, unsigned integer or bool)")


def _read_exr(path: Path, array: str | None):
    try:
        import OpenEXR
    except ImportError:
        raise BufferFileError(f"{path}: reading OpenEXR needs the OpenEXR package: "
                              f"pip install shadowlab[exr]  (or: pip install OpenEXR)") from None
    try:
        with OpenEXR.File(str(path), separate_channels=True) as f:
            channels = {name: np.asarray(ch.pixels) for name, ch in f.channels().items()}
    except Exception as exc:  # OpenEXR raises RuntimeError / OSError subclasses
        raise BufferFileError(f"{path}: cannot read OpenEXR file: {exc}".splitlines()[0]) from None
    names = tuple(channels)
    if array is not None:
        if array not in channels:
            raise BufferFileError(f"{path}: no channel '{array}'{closest(array, names)}; channels: {', '.join(names)}")
        return channels[array], array, names
    if len(channels) == 1:
        return channels[names[0]], names[0], names
    rgba = [c for c in CHANNEL_NAMES if c in channels]
    if rgba and len(rgba) == len(channels):
        return np.stack([channels[c] for c in rgba], axis=-1), "".join(rgba), names
    raise BufferFileError(f"{path}: several channels ({', '.join(names)}): choose one with --array NAME")


def _npy_header(f, where):
    """(shape, dtype) of the .npy stream ``f`` from its header, without reading the data."""
    version = np.lib.format.read_magic(f)
    if version == (1, 0):
        shape, _, dtype = np.lib.format.read_array_header_1_0(f)
    elif version == (2, 0):
        shape, _, dtype = np.lib.format.read_array_header_2_0(f)
    else:
        raise BufferFileError(f"{where}: unsupported .npy format version {version}")
    return tuple(shape), np.dtype(dtype)


def _png_header(path: Path):
    with open(path, "rb") as f:
        head = f.read(26)
    if len(head) < 26 or head[:8] != b"\x89PNG\r\n\x1a\n" or head[12:16] != b"IHDR":
        raise BufferFileError(f"{path}: cannot read PNG file: not a PNG (no PNG signature and header)")
    width, height = struct.unpack(">II", head[16:24])
    depth, colour = head[24], head[25]
    channels = PNG_CHANNELS.get(colour, 4)
    shape = (height, width) if channels == 1 else (height, width, channels)
    return shape, np.dtype(np.uint16 if depth == 16 else np.uint8)


def _declared(path: Path, suffix: str, array: str | None):
    """(shape, dtype, bytes the file can hold or None) a buffer file declares, read from its header."""
    if suffix == ".npy":
        with open(path, "rb") as f:
            shape, dtype = _npy_header(f, path)
            return shape, dtype, path.stat().st_size - f.tell()
    if suffix == ".npz":
        with zipfile.ZipFile(path) as z:
            members = {n[:-4]: n for n in z.namelist() if n.endswith(".npy")}
            name = array if array in members else (next(iter(members)) if len(members) == 1 else None)
            if name is None:
                return None  # the choice (and its errors) is np.load's, below
            with z.open(members[name]) as f:
                shape, dtype = _npy_header(f, f"{path}[{name}]")
                return shape, dtype, z.getinfo(members[name]).file_size - f.tell()
    if suffix == ".png":
        return _png_header(path) + (None,)
    if suffix in (".tif", ".tiff"):
        import tifffile

        with tifffile.TiffFile(path) as tif:
            series = tif.series[0]
            return tuple(series.shape), np.dtype(series.dtype), None
    import OpenEXR

    header = OpenEXR.File(str(path), header_only=True).header()
    (x0, y0), (x1, y1) = header["dataWindow"]
    return (int(y1) - int(y0) + 1, int(x1) - int(x0) + 1, len(header["channels"])), np.dtype(np.float32), None


def check_declared_size(path, array: str | None = None, max_values: int | None = None) -> None:
    """Refuse a buffer file from the size its header declares, before it is decoded: more than
    ``max_values`` values, more bytes than the file holds, or more than fits in memory."""
    path = Path(path)
    suffix = path.suffix.lower()
    try:
        declared = _declared(path, suffix, array)
    except (BufferFileError, ImportError):
        raise
    except Exception as exc:  # a header that does not parse: the reader below gives the message
        if suffix in (".npy", ".npz"):
            raise BufferFileError(escape(f"{path}: cannot read {suffix[1:].upper()} file: {exc}".splitlines()[0])) \
                from None
        return
    if declared is None:
        return
    shape, dtype, room = declared
    values = math.prod(int(n) for n in shape) if shape else 1
    if any(int(n) < 0 for n in shape):
        raise BufferFileError(f"{path}: declares a negative shape {shape}")
    if max_values is not None and values > max_values:
        raise BufferFileError(f"{path}: declares shape {shape} ({values:,} values), more than the {max_values:,} "
                              f"a buffer of this scene can have: render at the exported viewport")
    if room is not None and dtype.itemsize * values > room:
        raise BufferFileError(f"{path}: declares shape {shape} of {dtype} ({dtype.itemsize * values:,} bytes) "
                              f"but holds only {max(room, 0):,} bytes of data (truncated or corrupt)")
    check_bytes(values * (dtype.itemsize + WORKING_BYTES_PER_VALUE),
                f"{path}: reading its {show(list(shape))} {dtype} values")


def load_buffer(path, array: str | None = None, kind: str = "visibility", max_values: int | None = None) -> LoadedBuffer:
    """Read another renderer's buffer: ``.npy``, ``.npz`` (``array`` names the member, else the
    only one or one named like ``kind``), 8/16-bit PNG, TIFF (tifffile) or OpenEXR (the
    ``OpenEXR`` package; ``array`` names a channel). At most ``max_values`` values (all
    channels), checked from the file's header before decoding. Raises BufferFileError."""
    path = Path(path)
    problem = file_problem(path)
    if problem:
        raise BufferFileError(escape(f"{path}: file {problem}"))
    suffix = path.suffix.lower()
    if suffix not in BUFFER_SUFFIXES:
        raise BufferFileError(escape(f"{path}: unknown buffer type '{suffix}' (use {', '.join(BUFFER_SUFFIXES)})"))
    chosen, names = None, ()
    try:
        if suffix == ".exr":
            import OpenEXR  # noqa: F401  (the message of a missing package comes from _read_exr)
        check_declared_size(path, array, max_values)
    except ImportError:
        pass
    try:
        if suffix == ".npy":
            raw = np.load(path, allow_pickle=False)
        elif suffix == ".npz":
            with np.load(path, allow_pickle=False) as z:
                names = tuple(z.files)
                if array is not None:
                    if array not in names:
                        raise BufferFileError(f"{path}: no array '{array}'{closest(array, names)}; "
                                              f"arrays: {', '.join(names) or 'none'}")
                    chosen = array
                elif len(names) == 1:
                    chosen = names[0]
                else:
                    chosen = next((n for n in NPZ_DEFAULT_NAMES[kind] if n in names), None)
                    if chosen is None:
                        raise BufferFileError(f"{path}: several arrays ({', '.join(names)}): choose one "
                                              f"with --array NAME")
                if array is None:  # the member chosen by name: its declared size too
                    check_declared_size(path, chosen, max_values)
                raw = z[chosen]
        elif suffix == ".png":
            import imageio.v3 as iio

            raw = iio.imread(path, extension=".png")
        elif suffix in (".tif", ".tiff"):
            import tifffile

            raw = tifffile.imread(path)
        else:
            raw, chosen, names = _read_exr(path, array)
    except ShadowlabError:
        raise
    except Exception as exc:  # numpy, imageio and tifffile raise many types on bad files
        raise BufferFileError(escape(f"{path}: cannot read {suffix[1:].upper()} file: {exc}".splitlines()[0])) \
            from None
    if array is not None and suffix in (".npy", ".png", ".tif", ".tiff"):
        raise ParameterError(f"--array applies to .npz and .exr files, not {suffix}")
    data, quantum = _normalise(raw, path)
    if data.ndim not in (2, 3, 4) or data.size == 0:
        raise BufferFileError(f"{path}: expected a 2D image (H, W), (H, W, C) or cube faces (6, R, R), "
                              f"got shape {data.shape}")
    return LoadedBuffer(data=data, path=str(path), encoding=suffix[1:], quantum=quantum, array=chosen,
                        channels=names)


def buffer_from_array(array, path: str = "<array>") -> LoadedBuffer:
    """An in-memory buffer (what :func:`load_buffer` returns for a file): float arrays as they
    are, unsigned integers scaled to [0, 1] (quantum 1 / max), booleans to 0 / 1."""
    a = np.asarray(array)
    if a.dtype.kind not in "biuf":
        raise BufferFileError(f"{path}: unsupported data type {a.dtype} (use float, unsigned integer or bool)")
    data, quantum = _normalise(a, path)
    if data.ndim not in (2, 3, 4) or data.size == 0:
        raise BufferFileError(f"{path}: expected a 2D image (H, W), (H, W, C) or cube faces (6, R, R), "
                              f"got shape {data.shape}")
    return LoadedBuffer(data=data, path=path, encoding="array", quantum=quantum)
