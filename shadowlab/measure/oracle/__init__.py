"""shadowlab as an oracle for other renderers: export what it renders, check what they render.

Export (:func:`export_scene`) writes the exact triangle soup shadowlab rasterizes
(``scene.glb``, float32 as glTF requires, and ``scene.obj`` with 17 significant digits, so
float64 round-trips exactly) and ``cameras.json`` with every matrix, viewport, depth range,
technique parameter (with units) and sample pattern, so another renderer can draw the same
thing. Nothing else is needed to reproduce shadowlab's buffers.

Check (:func:`run_check`) loads another renderer's buffer (:func:`load_buffer`: ``.npy``,
``.npz``, 8/16-bit PNG, TIFF, OpenEXR), converts it from that renderer's conventions into
shadowlab's (:class:`Convention`, :func:`to_shadowlab`), compares it with shadowlab's
buffer of the same kind (``visibility`` of a technique, camera ``depth``, light
``shadow_map``) and with the ray-traced reference where one exists, and explains the
difference: where the differing pixels are (:func:`regions`) and which recognisable
mistake explains them (:func:`likely_causes`: flipped rows, half-texel shift, NDC depth,
reversed-Z, linear depth, inverted visibility, bias too small or too large, ...).

shadowlab's conventions (what every converted buffer follows):

* Images and maps are indexed ``[row, col]`` with **row 0 at the top**; pixel (row, col)
  has its centre at window ``(col + 0.5, row + 0.5)`` measured from the top-left corner.
* Depth is **window depth in [0, 1]** of an OpenGL projection (``0.5 * z_ndc + 0.5``,
  glDepthRange(0, 1)), 1.0 where nothing was drawn; the near plane is 0.
* Visibility is in [0, 1] with **1 = lit**; background pixels are 1.
* Matrices are for column vectors, ``p' = M @ [x, y, z, 1]``, listed row-major
  (``M[row][col]``).

Modules, one concern each, each importing only the ones listed before it:

* ``files``: reading their buffer file (:func:`load_buffer`, :class:`LoadedBuffer`,
  :class:`BufferFileError`);
* ``conventions``: their conventions and the conversion into shadowlab's;
* ``difference``: the per-pixel difference of two buffers (:func:`buffer_difference`);
* ``inputs``: their don't-care mask and visibility from a shaded pair (lit / unlit);
* ``renders``: shadowlab's buffer of each kind and the sub-texel-shifted alternatives;
* ``msaa``: the standard MSAA sample positions, shadowlab's camera buffers rendered at them
  and resolved, and the continuous sub-pixel shift search;
* ``lightcam``: their light camera (``--their-light``) and the light cameras engines fit;
* ``export``: scene.glb, scene.obj and cameras.json;
* ``where``: where the differing pixels are (:func:`regions`, from the masks of
  ``shadowlab.measure.masks``);
* ``causes``: the likely causes;
* ``verdict``: :class:`CheckResult` and the printed verdict;
* ``pictures``: check.json and check.png;
* ``check``: :func:`run_check`, which ties them together.

May import: ``shadowlab.vocab``, ``shadowlab.core`` and ``shadowlab.measure`` (the masks and
the ray-traced reference); never front ends. Nothing in the package imports this
``__init__``: it only re-exports the public names.
"""
from __future__ import annotations

from .causes import likely_causes
from .check import (DEFAULT_MAX_FRACTION, DEFAULT_REFERENCE_SAMPLES, DEFAULT_TOLERANCE, KINDS, run_check,
                    their_visibility)
from .conventions import Convention, DepthFrame, parse_convention, plausible_conventions, select_channel, to_shadowlab
from .difference import buffer_difference
from .export import export_description, export_scene, load_exported_triangles, sample_patterns
from .files import BufferFileError, LoadedBuffer, buffer_from_array, load_buffer
from .inputs import ENCODINGS, load_mask, parse_encoding, to_linear, visibility_from_shaded
from .lightcam import LightFileError, fit_near_far, load_their_light
from .msaa import SAMPLE_COUNTS, STANDARD_SAMPLE_POSITIONS, CameraSamples, Sampling, find_shift, parse_sampling
from .pictures import check_image, write_check
from .where import regions, where_summary
from .renders import our_buffer, shift_matrix, shifted_shadow_map
from .verdict import CheckResult, verdict_lines

__all__ = ["export_scene", "export_description", "load_exported_triangles", "sample_patterns", "load_buffer",
           "LoadedBuffer", "Convention", "parse_convention", "to_shadowlab", "select_channel", "DepthFrame",
           "buffer_difference", "regions", "where_summary", "likely_causes", "run_check", "CheckResult",
           "verdict_lines", "write_check", "check_image", "BufferFileError", "shift_matrix", "shifted_shadow_map",
           "our_buffer", "plausible_conventions", "DEFAULT_MAX_FRACTION", "DEFAULT_REFERENCE_SAMPLES",
           "DEFAULT_TOLERANCE", "KINDS", "their_visibility", "buffer_from_array", "ENCODINGS", "load_mask",
           "parse_encoding", "to_linear", "visibility_from_shaded", "LightFileError", "fit_near_far",
           "load_their_light", "SAMPLE_COUNTS", "STANDARD_SAMPLE_POSITIONS", "CameraSamples", "Sampling",
           "find_shift", "parse_sampling"]
