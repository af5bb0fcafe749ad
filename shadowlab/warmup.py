"""Compile (or load from Numba's on-disk cache) every kernel before the first real render,
and say so whenever a command compiles one.

``warmup()`` runs each pass, each technique and the engine-filter lookups once on a tiny scene for every light type,
so a benchmark or a service pays the JIT cost up front, not inside its first timed render;
with ``progress`` it shows a tqdm bar over those steps (``shadowlab warmup``).

Numba compiles a kernel on its first call and caches the machine code on disk
(``cache=True``: ``NUMBA_CACHE_DIR``, else ``__pycache__`` beside the sources), so only the
first use of a kernel after an install or an upgrade waits. :func:`compile_notice` listens
to Numba's ``numba:compile`` events, which fire on a real compile only (a cache hit loads
without one), and prints one line on stderr at the first compile of a shadowlab kernel.
"""
from __future__ import annotations

import contextlib
import sys
import time
import warnings

from numba.core import event as numba_event

from .vocab.params import TECHNIQUE_PARAMS
from .core.scene import scene_from_dict
from .core.buffers import render_gbuffer, render_shadow_map
from .core.techniques import visibility
from .core.shading import shade
from .measure.aliasing import aliasing_map, aliasing_picture

LIGHTS = (
    {"type": "spot", "position": [1.0, 3.0, 1.0], "target": [0.0, 0.0, 0.0], "resolution": 16, "size": 0.2},
    {"type": "directional", "position": [1.0, 3.0, 1.0], "target": [0.0, 0.0, 0.0], "half_extent": 2.0,
     "resolution": 16, "angular_size_deg": 2.0},
    {"type": "point", "position": [0.3, 2.0, 0.2], "resolution": 8, "size": 0.2, "near": 0.1},
)
#: The pcf kernels whose code paths differ from the default one (box).
PCF_KERNELS = ("box", "bilinear", "vogel")

#: What a kernel's module compiles, in the words of the notice (longest module prefix wins).
KERNEL_GROUPS = {
    "shadowlab.core.raster": "the rasterizer",
    "shadowlab.core.raster_setup": "the rasterizer's triangle setup",
    "shadowlab.core.buffers": "the light and camera passes",
    "shadowlab.core.lightspace": "the light-space lookups",
    "shadowlab.core.techniques": "the buffer checks",
    "shadowlab.core.techniques.comparison": "the hard/bias/pcf technique",
    "shadowlab.core.techniques.second_depth": "the second_depth technique",
    "shadowlab.core.techniques.pcss": "the pcss technique",
    "shadowlab.core.techniques.filterable": "the vsm/esm techniques",
    "shadowlab.core.techniques.moments": "the evsm2/evsm4/msm techniques",
    "shadowlab.core.techniques.pyramid": "the pcss depth pyramid",
    "shadowlab.core.techniques.engine": "the engine-filter lookup",
    "shadowlab.core.techniques.engine_pcss": "the engine-filter pcss",
    "shadowlab.measure": "the ray-traced reference",
    "shadowlab.measure.aliasing_kernels": "the aliasing picture",
}


def kernel_group(module: str) -> str:
    """The notice's name for the kernels of ``module`` (a dotted module name): its entry in
    KERNEL_GROUPS (the longest prefix; a technique module not listed is named by itself)."""
    if module in KERNEL_GROUPS:
        return KERNEL_GROUPS[module]
    package, _, last = module.rpartition(".")
    if package == "shadowlab.core.techniques":
        return f"the {last} technique"
    best = ""
    for prefix in KERNEL_GROUPS:
        if module.startswith(prefix + ".") and len(prefix) > len(best):
            best = prefix
    return KERNEL_GROUPS[best] if best else f"the kernels of {module}"


def notice_line(module: str) -> str:
    """The one line printed at the first compile: what is compiled, and that it happens once."""
    return (f"shadowlab: compiling Numba kernels for {kernel_group(module)} and the rest this command needs "
            f"(first use only: later runs load them from Numba's cache; `shadowlab warmup` compiles all) ...")


class _FirstCompile(numba_event.Listener):
    """Prints :func:`notice_line` once, when the first kernel of ``package`` compiles."""

    def __init__(self, file, package: str):
        self.file = file
        self.package = package
        self.compiled = []  # modules whose kernels compiled, in order (top-level compiles only)
        self.printed = False
        self._depth = 0

    def on_start(self, event):
        self._depth += 1
        dispatcher = event.data.get("dispatcher")
        module = getattr(getattr(dispatcher, "py_func", None), "__module__", "") or ""
        if self._depth != 1 or not (module == self.package or module.startswith(self.package + ".")):
            return
        if not self.printed and self.file is not None:
            print(notice_line(module), file=self.file, flush=True)
            self.printed = True
        self.compiled.append(module)

    def on_end(self, event):
        self._depth -= 1


@contextlib.contextmanager
def compile_notice(file=None, package: str = "shadowlab"):
    """While inside, the first compile of a kernel of ``package`` prints :func:`notice_line`
    on ``file`` (default stderr; None: print nothing). Yields the listener, whose
    ``compiled`` lists the modules of the kernels compiled meanwhile (cache hits not)."""
    listener = _FirstCompile(sys.stderr if file is None else file, package)
    _ACTIVE.append(listener)
    try:
        with numba_event.install_listener("numba:compile", listener):
            yield listener
    finally:
        _ACTIVE.remove(listener)


_ACTIVE: list = []  # the listeners of the compile_notice blocks now open


@contextlib.contextmanager
def no_compile_notice():
    """Silence any :func:`compile_notice` active around (``shadowlab warmup`` shows a bar)."""
    listeners = list(_ACTIVE)
    saved = [lst.file for lst in listeners]
    for lst in listeners:
        lst.file = None
    try:
        yield
    finally:
        for lst, file in zip(listeners, saved):
            lst.file = file


def _tiny_scene(light: dict):
    return scene_from_dict({
        "camera": {"eye": [2.0, 2.0, 2.0], "target": [0.0, 0.0, 0.0], "width": 8, "height": 6},
        "light": light,
        "meshes": [{"primitive": "plane", "size": 3}, {"primitive": "box", "extents": [0.5, 0.5, 0.5]}],
    })


def warmup_steps() -> list:
    """The steps of :func:`warmup`: (description, callable) pairs, in order."""
    steps = []
    for light in LIGHTS:
        state = {}
        kind = light["type"]

        def passes(state=state, light=light):
            state["scene"] = scene = _tiny_scene(light)
            state["sm"], state["gb"] = render_shadow_map(scene), render_gbuffer(scene)

        steps.append((f"{kind}: light and camera passes", passes))
        for name in TECHNIQUE_PARAMS:
            steps.append((f"{kind}: {name}", lambda s=state, n=name: _technique(s, n)))
        for kernel in PCF_KERNELS:
            steps.append((f"{kind}: pcf {kernel}", lambda s=state, k=kernel: _technique(s, "pcf", kernel=k)))
        steps.append((f"{kind}: engine filters", lambda s=state: _engines(s)))
        steps.append((f"{kind}: open casters, shading, aliasing picture", lambda s=state: _finish(s)))
    return steps


def _technique(state, name, **params):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        state["vis"] = visibility(state["gb"], state["sm"], name, **params)


def _engines(state):
    """The engine-filter kernels: one lookup for every preset and technique file, one [pcss]."""
    scene, gb = state["scene"], state["gb"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        visibility(gb, render_shadow_map(scene, faces="back"), "three-pcf")
        visibility(gb, render_shadow_map(scene, faces="front"), "babylon-pcss")


def _finish(state):
    _ = state["sm"].open_casters
    shade(state["scene"], state["gb"], state["vis"])
    aliasing_picture(aliasing_map(state["gb"], state["sm"]))  # render --pictures, the demo


def warmup(progress: bool = False) -> float:
    """Run every kernel once on tiny inputs; returns the seconds it took. ``progress``: a
    tqdm bar on stderr over the steps (light type x pass or technique)."""
    start = time.perf_counter()
    steps = warmup_steps()
    bar = None
    if progress:
        from tqdm.auto import tqdm  # only for the command line's bar

        bar = tqdm(total=len(steps), desc="compiling kernels", unit="step", dynamic_ncols=True)
    try:
        with no_compile_notice():
            for what, run in steps:
                if bar is not None:
                    bar.set_postfix_str(what, refresh=True)
                run()
                if bar is not None:
                    bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    return time.perf_counter() - start
