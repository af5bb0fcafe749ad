"""The NumPy implementation of the aliasing ratio and picture that the kernels replaced
(shadowlab.measure.aliasing before the kernels of aliasing_kernels.py), kept as their
bit-for-bit reference: whole arrays of the public small functions (window_gradients,
cells_per_area, pixel_footprint, texel_footprint), processed in chunks of covered pixels as
the old code did, and the picture's colours in bands of rows.
"""
from __future__ import annotations

import numpy as np
from PIL import Image, ImageDraw

from shadowlab.measure import aliasing
from shadowlab.measure.aliasing import (LEGEND_HEIGHT, LEGEND_MIN_WIDTH, LOG2_RANGE, NO_RECEIVER_RGB,
                                        _colour, _encode8, _texel_footprint, face_matrices, pixel_faces,
                                        pixel_footprint)

CHUNK_PIXELS = 16384
PICTURE_BAND_ROWS = 16


def naive_aliasing_map(gb, sm, cascade_index=None) -> np.ndarray:
    """The old aliasing_map: NumPy over chunks of CHUNK_PIXELS covered pixels."""
    face = pixel_faces(gb, sm, cascade_index)
    mats = face_matrices(sm)
    mask = np.asarray(gb.mask, dtype=bool)
    height, width = mask.shape
    out = np.full(height * width, np.nan)
    covered = np.flatnonzero(mask)
    position = np.asarray(gb.position).reshape(-1, 3)
    normal = np.asarray(gb.geometric_normal).reshape(-1, 3)
    for start in range(0, len(covered), CHUNK_PIXELS):
        pixels = covered[start:start + CHUNK_PIXELS]
        p, n = position[pixels], normal[pixels]
        texel, receiver = _texel_footprint(sm, face.reshape(-1)[pixels], mats, np.asarray(p, dtype=np.float64),
                                           np.asarray(n, dtype=np.float64), np.ones(len(pixels), dtype=bool))
        pixel = pixel_footprint(p, n, gb.view_from_world, gb.clip_from_view, width, height)
        with np.errstate(invalid="ignore", divide="ignore"):
            ratio = texel / pixel
        out[pixels] = np.where(receiver & np.isfinite(ratio), ratio, np.nan)
    return out.reshape(height, width)


def whole_image_aliasing_map(gb, sm, cascade_index=None) -> np.ndarray:
    """The same ratio from the public functions on whole images (texel / pixel footprint)."""
    texel, receiver = aliasing.texel_footprint(gb, sm, cascade_index)
    height, width = gb.mask.shape
    pixel = pixel_footprint(gb.position, gb.geometric_normal, gb.view_from_world, gb.clip_from_view, width, height)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = texel / pixel
    return np.where(receiver & np.isfinite(ratio), ratio, np.nan)


def naive_aliasing_picture(ratio: np.ndarray) -> np.ndarray:
    """The old aliasing_picture: NumPy colours in bands of rows, the legend drawn on the whole picture."""
    ratio = np.asarray(ratio, dtype=np.float64)
    height, width = ratio.shape
    canvas_w = max(width, LEGEND_MIN_WIDTH)
    out = np.empty((height + LEGEND_HEIGHT, canvas_w, 3), dtype=np.uint8)
    for r0 in range(0, height, PICTURE_BAND_ROWS):
        rows = slice(r0, min(r0 + PICTURE_BAND_ROWS, height))
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.log2(ratio[rows]) / LOG2_RANGE
        out[rows, :width] = _encode8(np.where(np.isfinite(t)[..., None], _colour(np.nan_to_num(t)), NO_RECEIVER_RGB))
    out[:height, width:] = _encode8(np.array(NO_RECEIVER_RGB))
    legend = np.ones((LEGEND_HEIGHT, canvas_w, 3))
    left, right, top = 16, canvas_w - 16, 6
    ramp = np.linspace(-1.0, 1.0, right - left)
    legend[top:top + 12, left:right] = _colour(ramp)[None]
    out[height:] = _encode8(legend)
    top += height
    image = Image.fromarray(out)
    draw = ImageDraw.Draw(image)
    for k in range(-int(LOG2_RANGE), int(LOG2_RANGE) + 1, 2):
        x = left + (k / LOG2_RANGE + 1.0) * 0.5 * (right - left - 1)
        draw.line([(x, top + 12), (x, top + 15)], fill=(0, 0, 0))
        label = f"1/{2 ** -k}" if k < 0 else f"{2 ** k}"
        draw.text((x - 3 * len(label), top + 16), label, fill=(0, 0, 0))
    draw.text((left, top + 28), "pixels per texel (log): blue oversampled, red undersampled",
              fill=(0, 0, 0))
    return np.asarray(image)
