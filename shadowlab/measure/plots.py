"""Pictures of measurements: the figures and contact sheets of ``shadowlab compare`` and the
signed-error picture of ``shadowlab reference --shading``.

Every figure takes the result of :func:`shadowlab.measure.report.run_compare` and writes one
PNG atomically (the file names are chosen by :func:`shadowlab.measure.report.write_compare`).
matplotlib (the ``report`` extra) is imported only when a figure is drawn.
"""
from __future__ import annotations

import io
import math

import numpy as np

from ..vocab.constants import HARD_TECHNIQUES, SOFT_TECHNIQUES
from ..vocab.params import TECHNIQUE_PARAMS
from ..core.shading import shade, to_srgb8
from ..core.files import atomic_write_bytes
from . import metrics
from .masks import valid_pixels

#: Parameters whose sweeps go into the bias trade-off plot.
BIAS_KEYS = ("constant_bias", "slope_bias", "normal_offset", "linear_bias", "blocker_bias")
#: Parameters whose sweeps go into the error-against-taps plot, and how they map to taps.
TAP_KEYS = {"size": lambda v: v * v, "samples": lambda v: v, "filter_samples": lambda v: v,
            "blocker_samples": lambda v: v}
#: Width in pixels of one contact-sheet thumbnail, and thumbnails per row.
THUMB_WIDTH = 360
SHEET_COLUMNS = 4
#: Heat-map range of vis - reference.
ERROR_RANGE = 1.0
#: Colour of pixels the metrics exclude, in the heat maps.
EXCLUDED_GRAY = (0.6, 0.6, 0.6)


# ---------------------------------------------------------------------------------------
# Number formatting shared by the figures and report.md


def pct(x) -> str:
    """A fraction as a percentage with two decimals; '–' for None."""
    return "–" if x is None else f"{100 * x:.2f}"


def num(x, fmt=".4f") -> str:
    """A number in ``fmt``; '–' for None."""
    return "–" if x is None else format(x, fmt)


def line_text(line) -> str:
    """A profile line ((row0, col0), (row1, col1)) as text."""
    if line is None:
        return "(none found)"
    (r0, c0), (r1, c1) = line
    return f"(row, col) ({r0:.0f}, {c0:.0f}) -> ({r1:.0f}, {c1:.0f})"


# ---------------------------------------------------------------------------------------
# Pictures without matplotlib


def error_picture(error, mask, scale=None):
    """uint8 RGB picture of a signed error: red = positive, blue = negative, white = 0."""
    e = np.asarray(error, dtype=np.float64)
    m = np.asarray(mask, dtype=bool)
    s = scale or (float(np.abs(e[m]).max()) if m.any() else 0.0) or 1.0
    t = np.clip(e / s, -1.0, 1.0)
    rgb = np.ones(e.shape + (3,))
    pos, neg = np.clip(t, 0, 1), np.clip(-t, 0, 1)
    rgb[..., 1] -= pos + neg
    rgb[..., 2] -= pos
    rgb[..., 0] -= neg
    rgb[~m] = 0.2
    return np.round(np.clip(rgb, 0, 1) * 255).astype(np.uint8)


def _thumb(img, width=THUMB_WIDTH):
    """Nearest-neighbour downscale of an (H, W[, 3]) image to ``width`` columns."""
    h, w = img.shape[:2]
    if w <= width:
        return img
    rows = (np.arange(int(round(h * width / w))) * h * 1.0 / round(h * width / w)).astype(int)
    cols = (np.arange(width) * w / width).astype(int)
    return img[rows][:, cols]


# ---------------------------------------------------------------------------------------
# matplotlib figures


def pyplot():
    """matplotlib's pyplot on the Agg back end (no display needed); imported on first use."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path, dpi: int = 100):
    """``fig`` as a PNG at ``path`` (dots per inch ``dpi``), written atomically."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    atomic_write_bytes(path, buf.getvalue())


def _placeholder(ax, text):
    ax.text(0.5, 0.5, text, ha="center", va="center", wrap=True, fontsize=11, transform=ax.transAxes)
    ax.set_axis_off()


def contact_sheet(res, runs, path, title):
    """Shaded images (top) and vis - reference heat maps (bottom) of the references and ``runs``."""
    plt = pyplot()
    import matplotlib

    scene, gb = res["scene"], res["gb"]
    cells = [("reference (hard, 1 ray)", res["reference_hard"], res["reference_hard"] - res["reference_soft"],
              "hard ref − soft ref"),
             (f"reference (soft, {res['samples']} rays)", res["reference_soft"], None, "")]
    valid, _ = valid_pixels(res["reference_soft"], res["reference_soft"], gb, res["sm"])
    cells[0] = cells[0][:2] + (np.where(valid, cells[0][2], np.nan),) + cells[0][3:]
    for r in runs:
        ref = res["reference_" + r["reference"]]
        m = r["metrics"]
        cells.append((r["label"], r["vis"], np.where(valid, r["vis"] - ref, np.nan),
                      f"vs {r['reference']}: acne {pct(m['acne'])}% leak {pct(m['leak'])}% MAE {num(m['mae'], '.3f')}"))
    cols = min(SHEET_COLUMNS, len(cells))
    rows = int(math.ceil(len(cells) / cols))
    h, w = gb.mask.shape
    cell_w = 4.0
    cell_h = cell_w * h / w
    fig, axes = plt.subplots(2 * rows, cols, figsize=(cols * cell_w, rows * (2 * cell_h + 0.9)), squeeze=False)
    cmap = matplotlib.colormaps["RdBu_r"].with_extremes(bad=EXCLUDED_GRAY)
    heat = None
    for i in range(rows * cols):
        ax_top, ax_bot = axes[2 * (i // cols), i % cols], axes[2 * (i // cols) + 1, i % cols]
        ax_top.axis("off")
        ax_bot.axis("off")
        if i >= len(cells):
            continue
        label, vis, err, caption = cells[i]
        ax_top.imshow(_thumb(to_srgb8(shade(scene, gb, np.nan_to_num(vis, nan=1.0)))))  # NaN: undefined
        ax_top.set_title(label, fontsize=10)
        if err is None:
            ax_bot.text(0.5, 0.5, f"the truth of the soft techniques\n({', '.join(SOFT_TECHNIQUES)})",
                        ha="center", va="center", fontsize=9, transform=ax_bot.transAxes)
        else:
            heat = ax_bot.imshow(_thumb(err), cmap=cmap, vmin=-ERROR_RANGE, vmax=ERROR_RANGE)
            ax_bot.set_title(caption, fontsize=8)
    fig.suptitle(title + "\nheat maps: vis − reference on measured pixels (blue = too dark, red = too bright; "
                         "gray = not measured: background, outside the light frustum or facing away)", fontsize=10)
    fig.tight_layout(rect=(0, 0, 0.93, 0.97))
    if heat is not None:
        cax = fig.add_axes([0.945, 0.3, 0.012, 0.4])
        fig.colorbar(heat, cax=cax, label="vis − reference")
    save_figure(fig, path)
    plt.close(fig)


def plot_bias_tradeoff(res, path):
    """Acne and leak fractions (left axis) and contact gap (right axis) against each bias sweep."""
    plt = pyplot()
    groups = {}
    for r in res["runs"]:
        if r["sweep"] and r["sweep"].split(".")[1] in BIAS_KEYS and r["technique"] in HARD_TECHNIQUES + ("pcf",):
            groups.setdefault(r["sweep"], []).append(r)
    n = max(1, len(groups))
    fig, axes = plt.subplots(1, n, figsize=(6.5 * n, 4.5), squeeze=False)
    if not groups:
        _placeholder(axes[0, 0], "no bias sweep ran\n(e.g. --sweep bias.constant_bias=0,0.001,0.01+slope_bias=0)")
    for ax, (sweep, rs) in zip(axes[0], groups.items()):
        x = np.array([float(r["value"]) for r in rs])
        acne = [100 * (r["metrics"]["acne"] or 0) for r in rs]
        leak = [100 * (r["metrics"]["leak"] or 0) for r in rs]
        ax.plot(x, acne, "o-", color="tab:blue", label="acne (lit pixels darkened)")
        ax.plot(x, leak, "s-", color="tab:red", label="leak (shadowed pixels lit)")
        ax.set_xscale("symlog", linthresh=max(min(v for v in x if v > 0) if (x > 0).any() else 1e-4, 1e-12))
        ax.set_xlabel(f"{sweep} ({TECHNIQUE_PARAMS[rs[0]['technique']][sweep.split('.')[1]].unit})")
        ax.set_ylabel("% of pixels")
        ax.grid(True, alpha=0.3)
        gaps = [r["contact_gap"]["gap_world"] if r["contact_gap"] and r["contact_gap"].get("foot_visible") is not False
                else None for r in rs]
        if any(g is not None for g in gaps):
            ax2 = ax.twinx()
            ax2.plot(x, [np.nan if g is None else g for g in gaps], "^--", color="tab:green",
                     label="contact gap (peter-panning)")
            ax2.set_ylabel("contact gap (world units)", color="tab:green")
            ax2.legend(loc="upper center", fontsize=8)
        ax.legend(loc="center right", fontsize=8)
        ax.set_title(f"bias trade-off: {sweep} (vs {rs[0]['reference']} reference)")
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)


def plot_penumbra_profile(res, path):
    """Visibility along the profile line: both references and each base technique."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8, 4.8))
    line = res["line"]
    if line is None:
        _placeholder(ax, "no shadow edge found for a profile line (give --line)")
    else:
        gb = res["gb"]
        for name, style in (("soft", dict(color="black", lw=2.5)), ("hard", dict(color="gray", lw=1.5, ls="--"))):
            d, v, _ = metrics.profile(res["reference_" + name], gb, line)
            ax.plot(d, v, label=f"reference ({name})", **style)
        for r in res["runs"]:
            if r["sweep"] is None:
                d, v, _ = metrics.profile(r["vis"], gb, line)
                ax.plot(d, v, lw=1.2, label=r["label"])
        ax.set_xlabel("distance along the line (world units)")
        ax.set_ylabel("visibility")
        ax.set_ylim(-0.05, 1.05)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, ncol=2)
        ax.set_title(f"penumbra profile {line_text(line)}")
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)


def plot_error_vs_samples(res, path):
    """MAE (overall and in the penumbra) against filter taps for PCF / PCSS sweeps."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.8))
    groups = {}
    for r in res["runs"]:
        if r["sweep"] and r["technique"] in ("pcf", "pcss") and r["sweep"].split(".")[1] in TAP_KEYS:
            groups.setdefault(r["sweep"], []).append(r)
    if not groups:
        _placeholder(ax, "no PCF/PCSS tap-count sweep ran\n(e.g. --sweep pcf.size=1,3,5,7 or "
                         "pcss.filter_samples=4,16,64)")
    for sweep, rs in groups.items():
        key = sweep.split(".")[1]
        taps = [TAP_KEYS[key](float(r["value"])) for r in rs]
        ax.plot(taps, [r["metrics"]["mae"] for r in rs], "o-", label=f"{sweep}: MAE")
        ax.plot(taps, [r["metrics"]["penumbra_mae"] for r in rs], "s--", label=f"{sweep}: penumbra MAE")
    if groups:
        ax.set_xscale("log", base=2)
        ax.set_xlabel("filter taps per pixel")
        ax.set_ylabel("error vs soft reference (visibility)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
        ax.set_title("error against sample count")
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)
