"""Recycled buffers (shadowlab.core.pool): reused only when nothing holds them, and the passes
write every element they hand on (a recycled buffer full of garbage gives the same buffers)."""
from __future__ import annotations

import numpy as np

import shadowlab as sl
from shadowlab.core import pool
from shadowlab.core.buffers import render_gbuffer, render_shadow_map
from shadowlab.demo import demo_scene

SIZE = (512, 1024)  # 2 MiB of float32: above POOL_MIN_BYTES


def test_a_buffer_is_reused_only_when_nothing_holds_it():
    a = pool.take(SIZE, np.float32)
    base = id(a.base)  # not the buffer itself: holding it would keep it from reuse
    view = a[3]
    del a
    b = pool.take(SIZE, np.float32)
    assert id(b.base) != base  # a view still holds it
    del view
    c = pool.take(SIZE, np.float32)
    assert id(c.base) == base and c.shape == SIZE and c.dtype == np.float32 and c.flags.c_contiguous
    exported = memoryview(c)
    del c
    assert id(pool.take(SIZE, np.float32).base) != base  # an exported buffer holds it too
    del exported, b
    assert pool.free_bytes() >= 2 * 4 * SIZE[0] * SIZE[1]
    pool.release()
    assert pool.free_bytes() == 0


def test_small_arrays_are_not_pooled():
    a = pool.take(16, np.int64)
    assert a.base is None and a.shape == (16,)


def _scribble_free_buffers():
    """Fill every free pooled buffer with garbage, as a recycled buffer may hold."""
    for i in range(len(pool._buffers)):
        if pool._free(i):
            pool._buffers[i].fill(0xA5)


def test_recycled_buffers_give_the_same_passes():
    scene = demo_scene(width=400, height=300, resolution=512)
    pool.release()
    fresh_sm, fresh_gb = render_shadow_map(scene), render_gbuffer(scene)
    fresh_sm = {n: getattr(fresh_sm, n).copy() for n in ("depth", "second_depth", "linear_depth", "triangle_id")}
    fresh_gb = {n: getattr(fresh_gb, n).copy() for n in ("position", "normal", "geometric_normal", "albedo", "depth",
                                                         "linear_depth", "triangle_id", "mesh_id", "mask")}
    for _ in range(2):
        _scribble_free_buffers()
        sm = render_shadow_map(scene)
        assert sm.depth.base is not None and sm.depth.base.dtype == np.uint8  # a pooled buffer
        for name, value in fresh_sm.items():
            np.testing.assert_array_equal(getattr(sm, name), value)
        del sm
        _scribble_free_buffers()
        gb = render_gbuffer(scene)
        for name, value in fresh_gb.items():
            np.testing.assert_array_equal(getattr(gb, name), value)
        del gb


def test_release_buffers_gives_the_free_memory_back_and_keeps_held_results():
    scene = demo_scene(width=400, height=300, resolution=512)
    kept = render_shadow_map(scene)
    depth = kept.depth.copy()
    dropped = render_shadow_map(scene)
    del dropped
    free = pool.free_bytes()
    assert free >= 512 * 512 * 4  # the dropped result's maps at least
    assert sl.release_buffers() == free and pool.free_bytes() == 0
    np.testing.assert_array_equal(kept.depth, depth)  # a held result is never released or reused
    render_gbuffer(scene)
    np.testing.assert_array_equal(kept.depth, depth)
