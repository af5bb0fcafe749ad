"""File encodings of the outputs: .npy, .npz (stored or deflated), PNG and JSON bytes.

Each returns the file's bytes, or for a large .npz a function that writes the archive into a
binary file object; shadowlab.core.files writes them atomically and as sets.
"""
from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import numpy as np


def npy_bytes(array) -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.asarray(array))
    return buf.getvalue()


def npz_writer(*, compress: bool = False, **arrays):
    """A function writing an ``.npz`` archive of ``arrays`` into a binary file object:
    members stored (uncompressed, fast: :func:`_save_npz_stored`) unless ``compress`` (zlib
    deflate, np.savez_compressed: smaller, ~10x slower to write; docs/outputs.md)."""
    arrays = {k: np.asarray(v) for k, v in arrays.items()}
    if compress:
        return lambda f: np.savez_compressed(f, **arrays)
    return lambda f: _save_npz_stored(f, arrays)


def _save_npz_stored(f, arrays: dict) -> None:
    """np.savez(f, **arrays): the same archive (members, headers, data), but a C-contiguous
    array's data goes to the zip member straight from its memory, where np.savez copies it
    through 16 MiB ``tobytes`` chunks holding the GIL (a writer thread beside the pictures:
    the demo's two archives took 0.4 s each). The CRC and the file write release the GIL."""
    with zipfile.ZipFile(f, mode="w", compression=zipfile.ZIP_STORED, allowZip64=True) as archive:
        for name, array in arrays.items():
            with archive.open(name + ".npy", "w", force_zip64=True) as member:
                if array.flags.c_contiguous and not array.dtype.hasobject:
                    np.lib.format.write_array_header_1_0(member, np.lib.format.header_data_from_array_1_0(array))
                    member.write(memoryview(array.reshape(-1)).cast("B"))
                else:
                    np.lib.format.write_array(member, array, allow_pickle=False)


def npz_bytes(*, compress: bool = False, **arrays) -> bytes:
    """The bytes of an ``.npz`` archive of ``arrays`` (see :func:`npz_writer`)."""
    buf = io.BytesIO()
    npz_writer(compress=compress, **arrays)(buf)
    return buf.getvalue()


#: zlib level of PNG files: 1 (fastest) writes a picture several times faster than the
#: default 6 for a file ~10-30 % larger; the pixels are the same (PNG is lossless).
PNG_COMPRESS_LEVEL = 1


def png_bytes(image_uint8) -> bytes:
    """A PNG file of an (H, W) or (H, W, 3|4) uint8 image (zlib level PNG_COMPRESS_LEVEL).

    Pillow writes it directly: the same bytes as through imageio (its PNG back end), without
    imageio's import (~0.05 s: it reads the installed packages' metadata for its plugins);
    other arrays still go through imageio."""
    image = np.asarray(image_uint8)
    if image.dtype == np.uint8 and (image.ndim == 2 or (image.ndim == 3 and image.shape[2] in (3, 4))):
        from PIL import Image  # only when a picture is written

        buf = io.BytesIO()
        Image.fromarray(image).save(buf, format="PNG", compress_level=PNG_COMPRESS_LEVEL)
        return buf.getvalue()
    import imageio.v3 as iio

    return iio.imwrite("<bytes>", image, extension=".png", compress_level=PNG_COMPRESS_LEVEL)


def json_bytes(obj) -> bytes:
    return (json.dumps(obj, indent=2, sort_keys=True, default=_json_default) + "\n").encode()


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")
