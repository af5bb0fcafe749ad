"""Reference direct lighting with visibility inside the integral, against the split approximation.

The outgoing radiance towards the eye of a surface point p lit by an area light is

    L_full(p) = integral over the light of  f(w_i, w_o) L_e V(p, x) cos(theta_p) G(x) dx,

with the BRDF f, the light's radiance L_e, binary visibility V, the receiver cosine
cos(theta_p) = max(n . w_i, 0) (shading normal n) and the light-side factor G (for area
lights cos(theta_x) / |x - p|^2 per unit area; for a directional light, solid angle).
Real-time shadowing pulls visibility out of the integral:

    L_split(p) = [ (1/|light|) integral of V dx ]  x  integral of f L_e cos(theta_p) G dx
               = (normalised visibility)  x  (unshadowed shading).

The two agree exactly where V is constant over the light (fully lit or in umbra) and, in
the penumbra, when f cos G varies little over the light: a small light, a smooth diffuse
BRDF. They differ for a large light or a glossy BRDF, whose lobe weights the visible part
of the light differently from the hidden part. :func:`reference_shading` evaluates both
with the same light samples (so the difference is the approximation, not noise), and
:func:`approximation_summary` states the error per pixel class.

Samples are exactly those of :mod:`shadowlab.reference` (same stratified jittered grid,
counter-based hash, ray offset and behind-surface rule, imported from there), so the
normalised visibility returned here equals ``reference_visibility(scene, gb, samples,
seed)`` bit for bit.

Units and conventions: world space, world units; radiance per unit albedo (multiply by
the albedo for colour). Emission is calibrated from ``light.intensity`` I:

* spot: square of side ``size`` facing its target, L_e = I D^2 / size^2 with
  D = |target - position|, so a point at the target facing the light receives
  irradiance ~I (small light); size 0 = a point light of intensity I D^2;
* point: disk of diameter ``size`` facing p (as in reference.py), L_e = I / area, i.e.
  irradiance ~I at unit distance;
* directional: the square of directions of half-tangent t = tan(angular_size / 2), of
  solid angle 4 asin(t^2 / (1 + t^2)); L_e = I / solid angle, irradiance I head-on.

BRDFs: ``lambert`` f = 1/pi; ``blinn_phong`` f = (1 - ks)/pi + ks (m + 8)/(8 pi) (n.h)^m
(energy-normalised Blinn-Phong lobe, shininess m, specular weight ks = ``specular``).
"""
from __future__ import annotations

import math
import time

import numpy as np

from ..vocab.errors import ParameterError
from .raytrace import RayCaster
from .reference import RAY_OFFSET_REL, REFERENCE_CHUNK_RAYS, has_extent, light_params, trace_light_samples

BRDFS = ("lambert", "blinn_phong")
#: Default Blinn-Phong shininess m (a clearly glossy lobe) and specular weight ks.
DEFAULT_SHININESS = 64.0
DEFAULT_SPECULAR = 1.0
#: Reference visibility strictly between these bounds is penumbra (a fraction k/N of rays).
PENUMBRA_EPS = 1e-6
#: Radiance below this fraction of the image's largest unshadowed radiance is "black":
#: excluded from relative errors so near-zero denominators do not dominate.
DARK_REL = 1e-3


def _emission(lp, light):
    """Radiance L_e of the light and the measure (area or solid angle) of its sample domain."""
    intensity = float(getattr(light, "intensity", 1.0))
    if lp["type"] == "directional":
        t = lp["half_tan"]
        omega = 4.0 * math.asin(t * t / (1.0 + t * t)) if t > 0 else 0.0
        return (intensity / omega if omega > 0 else intensity), omega
    size = lp["size"]
    if lp["type"] == "spot":
        dist = float(np.linalg.norm(np.asarray(light.target, dtype=np.float64) - lp["position"]))
        area = size * size
        power = intensity * dist * dist
    else:
        area = math.pi * (0.5 * size) ** 2
        power = intensity
    return (power / area if area > 0 else power), area


def _brdf(kind, n, wi, wo, shininess, specular):
    """BRDF value per sample: n, wo (P, 1, 3), wi (P, S, 3) unit vectors."""
    diffuse = 1.0 / math.pi
    if kind == "lambert":
        return np.full(wi.shape[:2], diffuse)
    h = wi + wo  # wi = -wo gives h = 0: the lobe is 0 there
    hl = np.linalg.norm(h, axis=-1, keepdims=True)
    h = h / np.where(hl > 0, hl, 1.0)
    ndh = np.clip(np.sum(n * h, axis=-1), 0.0, 1.0)
    lobe = (shininess + 8.0) / (8.0 * math.pi) * ndh ** shininess
    return (1.0 - specular) * diffuse + specular * lobe


def reference_shading(scene, gb, samples: int = 64, seed: int = 0, brdf: str = "lambert",
                      shininess: float = DEFAULT_SHININESS, specular: float = DEFAULT_SPECULAR, *,
                      caster: RayCaster | None = None, chunk_rays: int | None = None, stats: dict | None = None):
    """Direct lighting with visibility inside the integral and the split approximation.

    Args:
        scene: the scene (``triangles()``, ``scale``, ``light``); gb: its G-buffer
            (``position``, ``normal``, ``geometric_normal``, ``mask``, ``eye``).
        samples: light samples per pixel (1 = the light centre only); seed: jitter seed.
        brdf: 'lambert' or 'blinn_phong'; shininess: Blinn-Phong exponent m >= 0;
        specular: Blinn-Phong weight ks in [0, 1].
        caster: a prebuilt RayCaster of ``scene.triangles()``; stats: filled with ``rays``,
            ``seconds``, ``rays_per_second`` (trace only).
    Returns:
        dict of (H, W) float32 arrays (0 on background): ``full`` (visibility inside),
        ``split`` (normalised visibility x unshadowed), ``unshadowed``, ``visibility``
        (normalised, = the soft reference), ``error`` = split - full.
    """
    if brdf not in BRDFS:
        raise ParameterError(f"brdf must be one of {', '.join(BRDFS)}, got {brdf!r}")
    if not (shininess >= 0 and math.isfinite(shininess)):
        raise ParameterError(f"shininess must be a finite number >= 0, got {shininess!r}")
    if not 0.0 <= specular <= 1.0:
        raise ParameterError(f"specular must be in [0, 1], got {specular!r}")
    n_req = int(samples)
    if n_req != samples or n_req < 1:
        raise ParameterError(f"samples must be an integer >= 1, got {samples!r}")
    t_start = time.perf_counter()
    light = scene.light
    lp = light_params(light)
    soft = n_req > 1 and has_extent(lp)
    n = n_req if soft else 1
    l_e, measure = _emission(lp, light)
    mask = np.asarray(gb.mask, dtype=bool)
    h, w = mask.shape
    flat = np.flatnonzero(mask.ravel())
    p_all = np.asarray(gb.position).reshape(-1, 3)[flat].astype(np.float64)
    ng_all = np.asarray(gb.geometric_normal).reshape(-1, 3)[flat].astype(np.float64)
    ns_all = np.asarray(gb.normal).reshape(-1, 3)[flat].astype(np.float64)
    eye = np.asarray(gb.eye, dtype=np.float64)
    if caster is None:
        caster = RayCaster(scene.triangles())
    offset = RAY_OFFSET_REL * float(scene.scale)
    outs = {k: np.zeros(h * w, dtype=np.float64) for k in ("full", "unshadowed", "visibility")}
    outs["visibility"][:] = 1.0
    traced = {}
    for c in trace_light_samples(caster, lp, p_all, ng_all, flat, n, seed, soft, offset,
                                 int(chunk_rays or REFERENCE_CHUNK_RAYS), stats=traced):
        p, ns, pix, visible = p_all[c.lo:c.hi], ns_all[c.lo:c.hi], c.pixels, c.visible
        is_dir, to_light = c.is_direction, c.to_light
        # Light-side factor per sample (the integrand without BRDF, V and cos_p).
        if is_dir:
            back = -lp["forward"]
            cz = to_light @ back
            cu = (to_light @ lp["right"]) / cz
            cv = (to_light @ lp["up"]) / cz
            jac = (1.0 + cu * cu + cv * cv) ** -1.5        # d(omega) / (du dv)
            wi = to_light
            if soft:
                weight, l_scale = jac * (4.0 * lp["half_tan"] ** 2) / n, l_e
            else:                                          # one direction: irradiance I head-on
                weight, l_scale = np.ones_like(jac), float(getattr(light, "intensity", 1.0))
        else:
            r2 = np.sum(to_light * to_light, axis=-1)
            r = np.sqrt(r2)
            wi = to_light / np.where(r > 0, r, 1.0)[..., None]
            if lp["type"] == "spot":
                emitter_n = lp["forward"]
                cos_x = np.clip(-(wi @ emitter_n), 0.0, None)
            else:
                cos_x = np.ones_like(r)                    # the disk faces p
            weight = cos_x / np.where(r2 > 0, r2, np.inf) * (measure / n if soft else 1.0)
            l_scale = l_e if soft else l_e * (measure if measure > 0 else 1.0)
        wo = eye - p
        wo = (wo / np.linalg.norm(wo, axis=1, keepdims=True))[:, None, :]
        cos_p = np.clip(np.einsum("pk,psk->ps", ns, wi), 0.0, None)
        f = _brdf(brdf, ns[:, None, :], wi, wo, float(shininess), float(specular))
        integrand = l_scale * f * cos_p * weight
        outs["unshadowed"][pix] = integrand.sum(axis=1)
        outs["full"][pix] = (integrand * visible).sum(axis=1)
        outs["visibility"][pix] = visible.sum(axis=1) / n
    result = {k: v.reshape(h, w) for k, v in outs.items()}
    result["split"] = result["visibility"] * result["unshadowed"]
    result["error"] = result["split"] - result["full"]
    for key in ("full", "split", "unshadowed", "error"):
        result[key][~mask] = 0.0
    result = {k: v.astype(np.float32) for k, v in result.items()}
    if stats is not None:
        rays, trace = traced.get("rays", 0), traced.get("trace_seconds", 0.0)
        stats.update(rays=rays, seconds=time.perf_counter() - t_start, trace_seconds=trace,
                     rays_per_second=rays / trace if trace > 0 else float("nan"))
    return result


def approximation_summary(result: dict, gb, valid=None) -> dict:
    """Summary of the split approximation's error over the covered (or ``valid``) pixels.

    Returns a dict with:
        ``penumbra_pixels``: pixels with 0 < visibility < 1 (elsewhere the error is 0 exactly);
        ``relative_l1``: sum |split - full| / sum full over all pixels (the image-level error);
        ``penumbra_mean_rel``, ``penumbra_p95_rel``, ``penumbra_max_rel``: per-pixel
        |split - full| / unshadowed in the penumbra (fraction of the unshadowed radiance);
        ``penumbra_mean_signed_rel``: signed mean (split - full) / unshadowed (> 0: the
        approximation is too bright);
        ``max_abs_error`` (radiance per unit albedo) and ``max_error_outside_penumbra``
        (should be ~0: a check of the identity V in {0, 1} => split == full).
    Relative values skip pixels whose unshadowed radiance is below DARK_REL of the maximum.
    """
    mask = np.asarray(gb.mask, dtype=bool) if valid is None else np.asarray(valid, dtype=bool)
    v = result["visibility"].astype(np.float64)
    full = result["full"].astype(np.float64)
    unsh = result["unshadowed"].astype(np.float64)
    err = result["error"].astype(np.float64)
    bright = unsh > DARK_REL * (unsh[mask].max() if mask.any() else 0.0)
    pen = mask & (v > PENUMBRA_EPS) & (v < 1.0 - PENUMBRA_EPS)
    rel_sel = pen & bright
    rel = np.abs(err[rel_sel]) / unsh[rel_sel]
    signed = err[rel_sel] / unsh[rel_sel]
    total = full[mask].sum()
    return {
        "pixels": int(mask.sum()),
        "penumbra_pixels": int(pen.sum()),
        "relative_l1": float(np.abs(err[mask]).sum() / total) if total > 0 else None,
        "penumbra_mean_rel": float(rel.mean()) if rel.size else None,
        "penumbra_p95_rel": float(np.percentile(rel, 95)) if rel.size else None,
        "penumbra_max_rel": float(rel.max()) if rel.size else None,
        "penumbra_mean_signed_rel": float(signed.mean()) if signed.size else None,
        "max_abs_error": float(np.abs(err[mask]).max()) if mask.any() else None,
        "max_error_outside_penumbra": float(np.abs(err[mask & ~pen]).max()) if (mask & ~pen).any() else 0.0,
    }
