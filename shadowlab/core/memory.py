"""Memory: what this machine has available, and what a render and a scene's triangles need.

Every allocation that grows with the input is checked against the available memory before
it is made (ResourceError, one line with the amount): a render's buffers
(:func:`shadowlab.core.buffers.check_memory`), a rasterization pass, a scene's triangles
(:func:`check_triangles`, before any mesh is built) and another renderer's buffer file
(its declared size, before it is decoded).

The per-pixel and per-texel sizes of the buffers are in :mod:`shadowlab.core.buffers`; the
per-triangle sizes below were measured as the peak resident memory (ru_maxrss) of building
an icosphere scene and rendering it, divided by its triangles (tests/test_scene_memory.py).
"""
from __future__ import annotations

import os

from ..vocab.constants import MAX_TRIANGLES, MEMORY_FRACTION
from ..vocab.errors import ResourceError

#: Bytes per triangle a Scene keeps: its meshes (world vertices, faces, normals) and the
#: triangle soup the passes read (corner positions and normals, float64, and mesh ids).
SCENE_BYTES_PER_TRIANGLE = 200
#: Peak bytes per triangle while a scene is built, what it keeps included (creating the
#: primitive, the transform and degeneracy test, trimesh's welding and vertex normals, the k-d
#: tree mapping normals back, then the soup's concatenation): measured 800-820.
BUILD_BYTES_PER_TRIANGLE = 850
#: Peak bytes per triangle of one rasterization pass (per-triangle counts and offsets, the
#: clipped sub-triangles, their binning): 16 + 68 + 8 (raster_setup.SUB_TRIANGLE_BYTES), on top
#: of the scene, with every triangle in the view.
RASTER_BYTES_PER_TRIANGLE = 92


def available_memory_bytes() -> int:
    """Memory available to this process (MemAvailable on Linux), or a large number if unknown."""
    # Read as bytes in one call (a pass checks three times: 11 us each, against 35 us line by line).
    try:
        fd = os.open("/proc/meminfo", os.O_RDONLY)
        try:
            data = os.read(fd, 1 << 16)
        finally:
            os.close(fd)
        start = data.index(b"MemAvailable:") + len(b"MemAvailable:")
        return int(data[start:data.index(b"kB", start)]) * 1024
    except (OSError, ValueError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return 1 << 62


def check_bytes(need: int, what: str, have: int | None = None) -> None:
    """ResourceError unless ``need`` bytes fit in MEMORY_FRACTION of the available memory."""
    have = available_memory_bytes() if have is None else have
    if need > MEMORY_FRACTION * have:
        raise ResourceError(f"{what} would need {need / 2**30:.1f} GiB, more than {MEMORY_FRACTION:.0%} of the "
                            f"{have / 2**30:.1f} GiB available")


def triangle_bytes(count: int) -> int:
    """Peak bytes of a scene of ``count`` triangles: building it, or keeping it during a pass."""
    return int(count) * max(BUILD_BYTES_PER_TRIANGLE, SCENE_BYTES_PER_TRIANGLE + RASTER_BYTES_PER_TRIANGLE)


def check_triangles(count: int, where: str) -> None:
    """ResourceError before a scene of ``count`` triangles is built, if they would not fit
    (``where`` names the mesh that brings the scene to ``count``)."""
    if count > MAX_TRIANGLES:
        raise ResourceError(f"{where}: the scene would have {count:,} triangles, more than the {MAX_TRIANGLES:,} "
                            f"triangle ids (int32) can name")
    check_bytes(triangle_bytes(count), f"{where}: the scene's {count:,} triangles")
