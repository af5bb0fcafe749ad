"""Reading another renderer's buffer file, before any convention is applied.

:func:`load_buffer` reads ``.npy``, ``.npz``, 8/16-bit PNG, TIFF and OpenEXR files into a
:class:`LoadedBuffer` (float64, integer encodings scaled to [0, 1]); every problem with the
file is a :class:`BufferFileError`.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...vocab.errors import ParameterError, ShadowlabError, closest

BUFFER_SUFFIXES = (".npy", ".npz", ".png", ".tif", ".tiff", ".exr")
# Array names tried in an .npz with several arrays, per kind.
NPZ_DEFAULT_NAMES = {"visibility": ("visibility", "vis"), "depth": ("depth",), "shadow_map": ("depth", "shadow_map")}
# Channel letters of an image, in index order (also the --convention channel=R|G|B|A names).
CHANNEL_NAMES = "RGBA"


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


def load_buffer(path, array: str | None = None, kind: str = "visibility") -> LoadedBuffer:
    """Read another renderer's buffer: ``.npy``, ``.npz`` (``array`` names the member, else the
    only one or one named like ``kind``), 8/16-bit PNG, TIFF (tifffile) or OpenEXR (the
    ``OpenEXR`` package; ``array`` names a channel). Raises BufferFileError."""
    path = Path(path)
    if not path.is_file():
        raise BufferFileError(f"{path}: file not found")
    suffix = path.suffix.lower()
    if suffix not in BUFFER_SUFFIXES:
        raise BufferFileError(f"{path}: unknown buffer type '{suffix}' (use {', '.join(BUFFER_SUFFIXES)})")
    chosen, names = None, ()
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
                raw = z[chosen]
        elif suffix == ".png":
            import imageio.v3 as iio

            raw = iio.imread(path, extension=".png")
        elif suffix in (".tif", ".tiff"):
            import tifffile

            raw = tifffile.imread(path)
        else:
            raw, chosen, names = _read_exr(path, array)
    except BufferFileError:
        raise
    except Exception as exc:  # numpy, imageio and tifffile raise many types on bad files
        raise BufferFileError(f"{path}: cannot read {suffix[1:].upper()} file: {exc}".splitlines()[0]) from None
    if array is not None and suffix in (".npy", ".png", ".tif", ".tiff"):
        raise ParameterError(f"--array applies to .npz and .exr files, not {suffix}")
    data, quantum = _normalise(raw, path)
    if data.ndim not in (2, 3, 4) or data.size == 0:
        raise BufferFileError(f"{path}: expected a 2D image (H, W), (H, W, C) or cube faces (6, R, R), "
                              f"got shape {data.shape}")
    return LoadedBuffer(data=data, path=str(path), encoding=suffix[1:], quantum=quantum, array=chosen,
                        channels=names)
