"""Shading: Lambert times visibility plus a small ambient term, and image encoding.

``shade`` returns linear RGB; ``to_srgb8`` gamma-encodes it for PNG files.
"""
from __future__ import annotations

import numpy as np

from ..vocab.errors import ParameterError

# Fraction of the albedo seen in full shadow, so shadowed shapes stay readable.
AMBIENT = 0.15
BACKGROUND_RGB = (0.05, 0.05, 0.07)


def light_directions(light, position: np.ndarray) -> np.ndarray:
    """(H, W, 3) unit vectors from each world position towards the light."""
    if light.type == "directional":
        _, _, forward = light.basis()
        return np.broadcast_to(-forward, position.shape).astype(np.float64)
    to_light = np.asarray(light.position, dtype=np.float64) - position.astype(np.float64)
    length = np.linalg.norm(to_light, axis=-1, keepdims=True)
    return to_light / np.where(length > 0, length, 1.0)


def shade(scene, gb, vis: np.ndarray, ambient: float = AMBIENT) -> np.ndarray:
    """Lambert shading of the G-buffer under the scene's light, times ``vis``.

    Returns (H, W, 3) float32 linear RGB: albedo * (ambient + intensity * max(n.l, 0) * vis),
    and BACKGROUND_RGB where nothing was drawn.
    """
    vis = np.asarray(vis)
    if vis.shape != gb.mask.shape:
        raise ParameterError(f"visibility has shape {vis.shape}, the G-buffer {gb.mask.shape}")
    if not 0.0 <= ambient <= 1.0:
        raise ParameterError(f"ambient must be in [0, 1], got {ambient}")
    l_dir = light_directions(scene.light, gb.position)
    n_dot_l = np.clip(np.sum(gb.normal * l_dir, axis=-1), 0.0, None)
    radiance = ambient + scene.light.intensity * n_dot_l * vis
    image = gb.albedo * radiance[..., None]
    image[~gb.mask] = BACKGROUND_RGB
    return image.astype(np.float32)


def to_srgb8(linear: np.ndarray) -> np.ndarray:
    """Encode linear values in [0, 1] (any shape) with the sRGB transfer curve to uint8."""
    x = np.clip(np.asarray(linear, dtype=np.float64), 0.0, 1.0)
    srgb = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)
    return np.round(srgb * 255.0).astype(np.uint8)


def depth_to_gray8(depth: np.ndarray, empty=1.0) -> np.ndarray:
    """A viewable picture of a depth buffer: drawn depths stretched to [0, 255], empty = white."""
    d = np.asarray(depth, dtype=np.float64)
    drawn = np.isfinite(d) & (d != empty)
    out = np.full(d.shape, 255, dtype=np.uint8)
    if drawn.any():
        lo, hi = d[drawn].min(), d[drawn].max()
        out[drawn] = np.round(220.0 * (d[drawn] - lo) / (hi - lo if hi > lo else 1.0)).astype(np.uint8)
    return out
