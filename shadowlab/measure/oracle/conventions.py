"""Another renderer's conventions and their conversion into shadowlab's.

A :class:`Convention` says how a buffer is stored (row order, depth range, reversed-Z,
linear depth, inverted visibility, channel); :func:`parse_convention` reads it from
``--convention`` tokens, :func:`to_shadowlab` undoes it and :func:`plausible_conventions`
lists the ones ``--auto`` tries. shadowlab's own conventions are in the package docstring.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ...vocab.errors import ParameterError, closest
from ...vocab.transforms import window_depth_from_view_depth
from .files import CHANNEL_NAMES, BufferFileError


@dataclass(frozen=True)
class Convention:
    """How another renderer stores a buffer; :func:`to_shadowlab` undoes each difference.

    rows: 'top' (row 0 at the top, shadowlab) or 'bottom' (GL readback, glReadPixels).
    depth_range: '01' (window depth in [0, 1]) or 'ndc' (z_ndc in [-1, 1]: d = 0.5 z + 0.5).
    reversed_z: depth stored as 1 - d (near = 1, far = 0; reversed-Z with the same near/far).
    encoding: 'window' (non-linear window depth), 'linear' (distance along the view axis,
        world units) or 'linear01' ((distance - near) / (far - near)).
    inverted: visibility stored as shadow, 1 = in shadow: v = 1 - stored.
    channel: which channel of an RGB(A) image holds the value (0..3 = R, G, B, A); None =
        the only one, or any of R, G, B when they are equal (a grey image).
    """

    rows: str = "top"
    depth_range: str = "01"
    reversed_z: bool = False
    encoding: str = "window"
    inverted: bool = False
    channel: int | None = None

    def tokens(self) -> list:
        """The ``--convention`` tokens that give this convention (empty for shadowlab's own)."""
        out = []
        if self.rows != "top":
            out.append(f"rows={self.rows}")
        if self.depth_range != "01":
            out.append(f"range={self.depth_range}")
        if self.reversed_z:
            out.append("reversed-z")
        if self.encoding != "window":
            out.append(f"encoding={self.encoding}")
        if self.inverted:
            out.append("inverted")
        if self.channel is not None:
            out.append(f"channel={CHANNEL_NAMES[self.channel]}")
        return out


CONVENTION_KEYS = {"rows": ("top", "bottom"), "range": ("01", "ndc"), "reversed-z": ("true", "false"),
                   "encoding": ("window", "linear", "linear01"), "inverted": ("true", "false"),
                   "channel": ("R", "G", "B", "A", "0", "1", "2", "3")}


CONVENTION_ALIASES = {"gl": ("rows", "bottom"), "flip": ("rows", "bottom"), "ndc": ("range", "ndc"),
                      "reversed": ("reversed-z", "true"), "reversed-z": ("reversed-z", "true"),
                      "reversed_z": ("reversed-z", "true"), "inverted": ("inverted", "true"),
                      "linear": ("encoding", "linear"), "linear01": ("encoding", "linear01")}


_FIELD_OF_KEY = {"rows": "rows", "range": "depth_range", "reversed-z": "reversed_z", "encoding": "encoding",
                 "inverted": "inverted", "channel": "channel"}


def _token_value(key, value) -> str:
    """A field's value as a --convention token writes it."""
    if key == "channel":
        return CHANNEL_NAMES[value]
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


def parse_convention(items) -> tuple[Convention, frozenset]:
    """``--convention`` tokens (repeatable, or comma-separated) -> (Convention, fields given).

    Tokens: ``rows=top|bottom``, ``range=01|ndc``, ``reversed-z[=true|false]``,
    ``encoding=window|linear|linear01``, ``inverted[=true|false]``, ``channel=R|G|B|A|0..3``;
    shorthands ``gl`` (rows=bottom), ``ndc``, ``reversed``, ``linear``, ``linear01``.
    """
    values, given = {}, set()
    for item in items or []:
        for token in str(item).split(","):
            token = token.strip()
            if not token:
                continue
            if "=" in token:
                key, value = (s.strip() for s in token.split("=", 1))
            elif token in CONVENTION_ALIASES:
                key, value = CONVENTION_ALIASES[token]
            else:
                raise ParameterError(f"unknown convention '{token}'{closest(token, list(CONVENTION_ALIASES))}; "
                                     f"use key=value with keys {', '.join(CONVENTION_KEYS)}")
            key = {"reversed_z": "reversed-z", "depth_range": "range"}.get(key, key)
            if key not in CONVENTION_KEYS:
                raise ParameterError(f"unknown convention key '{key}'{closest(key, CONVENTION_KEYS)}; "
                                     f"keys: {', '.join(CONVENTION_KEYS)}")
            norm = value.upper() if key == "channel" else value.lower()
            if norm not in CONVENTION_KEYS[key]:
                raise ParameterError(f"convention {key} must be one of {', '.join(CONVENTION_KEYS[key])}, "
                                     f"got '{value}'")
            name = _FIELD_OF_KEY[key]
            if key in ("reversed-z", "inverted"):
                value = norm == "true"
            elif key == "channel":
                value = int(norm) if norm.isdigit() else CHANNEL_NAMES.index(norm)
            else:
                value = norm
            if name in values and values[name] != value:
                raise ParameterError(f"contradictory conventions: {key} is given as both "
                                     f"'{_token_value(key, values[name])}' and '{_token_value(key, value)}'")
            values[name] = value
            given.add(name)
    return Convention(**values), frozenset(given)


@dataclass
class DepthFrame:
    """The projection a depth buffer was rendered with (for linear encodings): clip_from_view
    (4, 4) and near/far (world units)."""

    clip_from_view: np.ndarray
    near: float
    far: float


def has_channels(data: np.ndarray, kind: str) -> bool:
    if data.ndim == 4:
        return True
    return data.ndim == 3 and data.shape[-1] <= len(CHANNEL_NAMES) and not (kind == "shadow_map" and
                                                                              data.shape[0] == 6)


def select_channel(data: np.ndarray, channel: int | None, kind: str = "visibility", path: str = "") -> np.ndarray:
    """One channel of an (..., C) image: ``channel``, the only one, or R of a grey image (equal
    R, G, B; an alpha channel is ignored). BufferFileError if the choice is ambiguous."""
    if not has_channels(data, kind):
        if channel is not None:
            raise BufferFileError(f"{path}: convention channel={CHANNEL_NAMES[channel]} given, but the buffer "
                                  f"has no channels (shape {data.shape})")
        return data
    count = data.shape[-1]
    if channel is not None:
        if channel >= count:
            raise BufferFileError(f"{path}: channel {CHANNEL_NAMES[channel]} requested, but the image has "
                                  f"{count} channel(s)")
        return data[..., channel]
    if count == 1:
        return data[..., 0]
    colour = min(count, 3) if count != 2 else 1  # grey + alpha: one colour channel
    if all(np.array_equal(data[..., 0], data[..., k], equal_nan=True) for k in range(1, colour)):
        return data[..., 0]
    raise BufferFileError(f"{path}: {count}-channel image whose colour channels differ: choose one with "
                          f"--convention channel=R|G|B|A")


def to_shadowlab(data: np.ndarray, convention: Convention, kind: str, frame: DepthFrame | None = None,
                 path: str = "") -> np.ndarray:
    """Convert a loaded buffer from ``convention`` into shadowlab's (see the module docstring).

    Steps, in order: channel selection; rows=bottom flips every image (each cube face) top to
    bottom; visibility: inverted -> 1 - v; depth: linear encodings -> window depth through
    ``frame`` (values <= 0 or not finite, and linear01 >= 1, are empty = 1.0), else
    range=ndc -> 0.5 z + 0.5, then reversed_z -> 1 - d.
    Returns float64 (H, W) or (F, R, R).
    """
    c = convention
    out = np.array(select_channel(data, c.channel, kind, path), dtype=np.float64)
    if c.rows == "bottom":
        out = out[..., ::-1, :].copy()
    if kind == "visibility":
        if c.depth_range != "01" or c.reversed_z or c.encoding != "window":
            raise ParameterError("depth conventions (range, reversed-z, encoding) do not apply to --kind visibility")
        return 1.0 - out if c.inverted else out
    if c.inverted:
        raise ParameterError(f"convention 'inverted' applies to --kind visibility, not {kind}")
    if c.encoding in ("linear", "linear01"):
        if c.depth_range != "01" or c.reversed_z:
            raise ParameterError("range=ndc and reversed-z apply to window depth, not encoding=" + c.encoding)
        if frame is None:
            raise ParameterError("a linear depth encoding needs the projection (near, far)")
        z = out if c.encoding == "linear" else frame.near + out * (frame.far - frame.near)
        empty = ~np.isfinite(z) | (z <= 0.0)
        if c.encoding == "linear01":
            empty |= out >= 1.0
        with np.errstate(divide="ignore", invalid="ignore"):
            window = window_depth_from_view_depth(np.where(empty, 1.0, z), frame.clip_from_view)
        return np.where(empty, 1.0, window)
    if c.depth_range == "ndc":
        out = 0.5 * out + 0.5
    if c.reversed_z:
        out = 1.0 - out
    return out


def plausible_conventions(kind: str, base: Convention, fixed: frozenset, channels: int) -> list:
    """The conventions ``--auto`` tries: every combination of the fields not fixed by the user."""
    rows = [base.rows] if "rows" in fixed else ["top", "bottom"]
    chans = [base.channel] if "channel" in fixed or channels <= 1 else [None] + list(range(channels))
    out = []
    if kind == "visibility":
        inverted = [base.inverted] if "inverted" in fixed else [False, True]
        for r in rows:
            for inv in inverted:
                for ch in chans:
                    out.append(dataclasses.replace(base, rows=r, inverted=inv, channel=ch))
    else:
        depth_fields = {"depth_range", "reversed_z", "encoding"}
        if depth_fields & fixed:
            depths = [(base.depth_range, base.reversed_z, base.encoding)]
        else:
            depths = [("01", False, "window"), ("ndc", False, "window"), ("01", True, "window"),
                      ("01", False, "linear"), ("01", False, "linear01")]
        for r in rows:
            for rng, rev, enc in depths:
                for ch in chans:
                    out.append(dataclasses.replace(base, rows=r, depth_range=rng, reversed_z=rev, encoding=enc,
                                                   channel=ch))
    # The user's convention first, so ties keep it.
    out.sort(key=lambda c: c != base)
    return out
