"""three.js r170 in headless Chromium: a real engine rendering shadowlab's exported scene.

:func:`render_threejs` serves tests/threejs/ (page.html, render.js, the npm-pinned three in
node_modules) and the export folder from a local HTTP server, runs Debian's chromium headless
with SwiftShader (WebGL 2 on the CPU; /work/shared/notes/threejs-headless.md), and returns the
float buffers the page posts back: camera window depth and the lit / unlit linear radiance,
each (H, W), and three's own shadow map (its RGBA8 packed depth, unpacked here), (R, R); all
with row 0 at the top (flipped from WebGL's readback).
"""
from __future__ import annotations

import http.server
import json
import shutil
import subprocess
import tempfile
import threading
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent / "threejs"
CHROMIUM_FLAGS = ["--headless=new", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                  "--no-first-run", "--disable-extensions", "--mute-audio"]
TYPES = {".html": "text/html", ".js": "text/javascript", ".json": "application/json",
         ".glb": "model/gltf-binary"}


def chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


def available() -> str | None:
    """None when the engine can run here, else why not."""
    if chromium() is None:
        return "Debian's chromium is not installed (apt-get install chromium; .ci/run does it)"
    if not (HERE / "node_modules" / "three" / "build" / "three.module.js").is_file():
        return "three is not installed: npm ci --prefix tests/threejs (.ci/run does it)"
    return None


def render_threejs(export_dir, shadow_type: str, bias: float = 0.0, timeout: float = 180.0, samples: int = 0) -> dict:
    """Render the export in ``export_dir`` with three's ``shadow_type`` ('BasicShadowMap',
    'PCFShadowMap', 'PCFSoftShadowMap') and shadow.bias ``bias``; returns {'depth', 'lit',
    'unlit'} float64 arrays (H, W) (lit / unlit: the red channel of white-albedo Lambert) and
    'shadow_map', the light pass of the lit render: (R, R) float64 window depth unpacked from
    three's RGBA8 map (1.0 where nothing was drawn), row 0 at the top as shadowlab's."""
    export_dir = Path(export_dir)
    cameras = json.loads((export_dir / "cameras.json").read_text())
    width, height = cameras["camera"]["width"], cameras["camera"]["height"]
    size = cameras["light"]["poses"]["threejs"]["shadow"]["mapSize"]
    config = json.dumps({"width": width, "height": height, "shadow_type": shadow_type, "bias": bias, "samples": samples,
                         "light": cameras["light"]}).encode()
    results, done, errors = {}, threading.Event(), []

    class Handler(http.server.BaseHTTPRequestHandler):
        def log_message(self, *args):  # quiet
            pass

        def do_GET(self):
            path = self.path.split("?")[0]
            if path == "/":
                path = "/page.html"
            if path == "/config.json":
                body = config
            elif path == "/scene.glb":
                body = (export_dir / "scene.glb").read_bytes()
            else:
                file = (HERE / path.lstrip("/")).resolve()
                if HERE not in file.parents or not file.is_file():
                    self.send_error(404)
                    return
                body = file.read_bytes()
            self.send_response(200)
            self.send_header("Content-Type", TYPES.get(Path(path).suffix, "application/octet-stream"))
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def do_POST(self):
            body = self.rfile.read(int(self.headers.get("Content-Length", 0)))
            name = self.path.rsplit("/", 1)[-1]
            if self.path == "/error":
                errors.append(body.decode(errors="replace"))
                done.set()
            elif name == "done":
                done.set()
            elif name == "shadow_map":
                results[name] = np.frombuffer(body, dtype=np.uint8).reshape(size, size, 4)
            else:
                results[name] = np.frombuffer(body, dtype=np.float32).reshape(height, width, 4)
            self.send_response(200)
            self.send_header("Content-Length", "0")
            self.end_headers()

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    with tempfile.TemporaryDirectory() as profile:
        proc = subprocess.Popen([chromium(), *CHROMIUM_FLAGS, f"--user-data-dir={profile}",
                                 f"http://127.0.0.1:{server.server_port}/"],
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        try:
            finished = done.wait(timeout)
        finally:
            proc.terminate()
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
            server.shutdown()
    if errors:
        raise RuntimeError(f"three.js page failed: {errors[0]}")
    if not finished:
        raise RuntimeError(f"three.js page did not finish in {timeout:g} s")
    # WebGL reads row 0 at the bottom: flip to shadowlab's row 0 at the top.
    return {"depth": np.flipud(results["depth"][..., 0]).astype(np.float64),
            "lit": np.flipud(results["lit"][..., 0]).astype(np.float64),
            "unlit": np.flipud(results["unlit"][..., 0]).astype(np.float64),
            "position": np.flipud(results["position"][..., :3]).astype(np.float64),
            "shadow_map": np.flipud(unpack_rgba_depth(results["shadow_map"]))}


# three r170's unpackRGBAToDepth (ShaderChunk/packing.glsl.js): dot(rgba / 255, UnpackFactors4),
# UnpackFactors4 = (255/256) / (1, 256, 256^2) and 1 / 256^3; most significant byte in r.
UNPACK_FACTORS = np.array([255.0 / 256.0, 255.0 / 256.0 / 256.0, 255.0 / 256.0 / 65536.0, 1.0 / 16777216.0])


def unpack_rgba_depth(packed: np.ndarray) -> np.ndarray:
    """(R, R) float64 window depth of three's (R, R, 4) uint8 packed shadow map (packDepthToRGBA;
    cleared to white = 1.0, nothing drawn)."""
    return (packed.astype(np.float64) / 255.0) @ UNPACK_FACTORS
