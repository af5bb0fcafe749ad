"""Recycled buffers: the passes' big arrays are handed out again once nothing holds them.

A 4096^2 light pass writes 256 MB of maps and its setup another ~100 MB of scratch. Fresh
memory of that size comes from the operating system page by page, and a page the process
freed a while ago (returned to the OS, in a VM possibly to the host) costs a fault again:
measured 50-300 ms of the heavy benchmark's light pass at one thread, more than the maps'
whole clearing. :func:`take` returns an array of a pooled buffer that no one references any
more (its reference count is the pool's own; one a little larger serves too, so the camera
pass reuses the light pass's scratch), else a new one that joins the pool.

The arrays are uninitialised, as ``np.empty``'s: every caller writes each element it hands
on (the kernels clear their own bands), so results do not depend on reuse. A buffer is only
reused when no Python object refers to it any more: not the result it was part of, not a
view of it (a view holds its base), not an exported buffer (memoryview, ``np.frombuffer``).
Free buffers beyond :data:`POOL_FREE_BYTES` are dropped, oldest first; :func:`release` drops
every free buffer (:func:`check_bytes` does before refusing an allocation for lack of memory).
"""
from __future__ import annotations

import math
import sys
import threading

import numpy as np

from ..vocab.errors import ResourceError
from . import memory

# At most this many bytes of free buffers are kept (a heavy scene's light and camera passes
# with their scratch, twice: the result of the previous call is still alive during the next).
POOL_FREE_BYTES = 1 << 30
# Smaller arrays come from np.empty: the allocator keeps such memory itself.
POOL_MIN_BYTES = 1 << 20

_lock = threading.Lock()
_buffers: list = []  # 1-D uint8 owners, oldest first


def _refs(buffers, i) -> int:
    return sys.getrefcount(buffers[i])


# The reference count of a pooled buffer that nothing else holds, as _refs sees it.
_FREE_REFS = _refs([np.empty(1, dtype=np.uint8)], 0)


def _free(i) -> bool:
    return _refs(_buffers, i) == _FREE_REFS


def take(shape, dtype) -> np.ndarray:
    """An uninitialised C-contiguous array of ``shape`` and ``dtype`` (as ``np.empty``), on the
    smallest free pooled buffer of at least its size and at most twice it (the most recently
    used of equals: its pages are the warmest), else on a new one that joins the pool. Arrays
    under POOL_MIN_BYTES are plain ``np.empty``."""
    dtype = np.dtype(dtype)
    shape = tuple(int(s) for s in (shape if isinstance(shape, tuple) else (shape,)))
    nbytes = math.prod(shape) * dtype.itemsize  # not np.prod: 10 us a call, 15 calls a camera pass
    if nbytes < POOL_MIN_BYTES:
        return np.empty(shape, dtype=dtype)
    with _lock:
        best = -1
        for i in range(len(_buffers) - 1, -1, -1):
            size = _buffers[i].shape[0]
            if nbytes <= size <= 2 * nbytes and (best < 0 or size < _buffers[best].shape[0]) and _free(i):
                best = i
        if best >= 0:
            buf = _buffers.pop(best)
        else:
            buf = np.empty(nbytes, dtype=np.uint8)
            _trim()
        _buffers.append(buf)
        return buf[:nbytes].view(dtype).reshape(shape)


def _trim() -> None:
    """Drop the oldest free buffers beyond POOL_FREE_BYTES or a quarter of the available memory
    (under the lock: the pool never holds much of what a technique's scratch may need)."""
    free = [i for i in range(len(_buffers)) if _free(i)]
    total = sum(_buffers[i].shape[0] for i in free)
    limit = min(POOL_FREE_BYTES, memory.available_memory_bytes() // 4) if total else 0
    drop = set()
    for i in free:
        if total <= limit:
            break
        total -= _buffers[i].shape[0]
        drop.add(i)
    if drop:
        _buffers[:] = [b for i, b in enumerate(_buffers) if i not in drop]


def free_bytes() -> int:
    """Bytes of pooled buffers nothing holds (kept for reuse)."""
    with _lock:
        return sum(_buffers[i].shape[0] for i in range(len(_buffers)) if _free(i))


def release() -> int:
    """Drop every free pooled buffer (its memory goes back to the allocator); returns the bytes."""
    with _lock:
        keep, freed = [], 0
        for i in range(len(_buffers)):
            if _free(i):
                freed += _buffers[i].shape[0]
            else:
                keep.append(_buffers[i])
        _buffers[:] = keep
        return freed


def check_bytes(need: int, what: str) -> None:
    """:func:`shadowlab.core.memory.check_bytes` against the available memory, counting the
    pool's free buffers as available (they are released first if ``need`` would not fit otherwise)."""
    try:
        memory.check_bytes(need, what)
    except ResourceError:
        if not release():
            raise
        memory.check_bytes(need, what)
