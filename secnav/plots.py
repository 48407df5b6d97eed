"""Pictures of results, with matplotlib's Agg backend (headless, no display): PNGs written atomically.

- :func:`plot_trajectory`: the map around an episode's path (``secnav run`` writes it as ``trajectory.png``):
  corridor, hulls, reference, hazards, obstacles, landmarks, the true and estimated tracks and the fixes.
- :func:`plot_fix_error_along_paths`: LanBLoc's fix error against the arc length along the safe paths
  (``secnav eval-perception`` writes it as ``fix_error.png``), the views without a fix marked below the axis.
- :func:`plot_error_distributions`: box plots of the length error, ADE and FDE of a sweep's episodes per path class
  and approach (``secnav experiment paper-tables`` writes it as ``errors.png``).
- :func:`plot_ours_vs_paper`: grouped bars of our means (with 95 % intervals) beside a paper's values
  (``paper_vs_ours.png``).
"""

from __future__ import annotations

import io
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from secnav.description.catalog import scaled_footprint_radius_m
from secnav.files import atomic_write_bytes

if TYPE_CHECKING:
    from secnav.description.scenario import Scenario
    from secnav.guidance.safe_path import SafePathGeometry

__all__ = ["plot_error_distributions", "plot_fix_error_along_paths", "plot_ours_vs_paper", "plot_trajectory"]

TRUTH = "#28c846"
ESTIMATE = "#3c8cff"
FIX = "#ff9600"
HAZARD = "#e61e1e"
CORRIDOR = "#00a0a0"
PATH_CLASS_COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd")


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")  # before pyplot: never a display backend, whatever the environment says
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: str | Path, dpi: int) -> Path:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    _pyplot().close(fig)
    return atomic_write_bytes(path, buf.getvalue())


def _view_box(geometry: SafePathGeometry, points: Sequence[np.ndarray], pad_m: float) -> tuple[float, ...]:
    """The corridor's bounds and every finite point given, padded by ``pad_m``."""
    xmin, ymin, xmax, ymax = geometry.corridor.bounds
    for p in points:
        p = np.asarray(p, dtype=float).reshape(-1, 2)
        p = p[np.all(np.isfinite(p), axis=1)]
        if len(p):
            xmin, ymin = min(xmin, p[:, 0].min()), min(ymin, p[:, 1].min())
            xmax, ymax = max(xmax, p[:, 0].max()), max(ymax, p[:, 1].max())
    return xmin - pad_m, ymin - pad_m, xmax + pad_m, ymax + pad_m


def _draw_map(ax: Any, scenario: Scenario, geometry: SafePathGeometry, box: tuple[float, ...]) -> None:
    """Corridor, hulls, reference, hazards, obstacles and the landmarks inside ``box`` (labelled)."""
    from matplotlib.patches import Circle, Polygon

    ext = np.asarray(geometry.corridor.exterior.coords)
    ax.add_patch(Polygon(ext, closed=True, fc=CORRIDOR, alpha=0.12, ec=CORRIDOR, lw=1.2, label="corridor"))
    for seg in geometry.segments:
        ax.add_patch(Polygon(np.asarray(seg.hull), closed=True, fill=False, ec=CORRIDOR, lw=0.5, alpha=0.6))
    ax.plot(*geometry.reference.T, color="grey", lw=0.8, ls="--", label="reference")
    for i, h in enumerate(scenario.hazards):
        label = "hazard" if i == 0 else None
        ax.add_patch(Polygon(np.asarray(h.outline()), closed=True, fc=HAZARD, alpha=0.25, ec=HAZARD, label=label))
    for i, o in enumerate(scenario.obstacles):
        label = "obstacle" if i == 0 else None
        ax.add_patch(Polygon(np.asarray(o.outline()), closed=True, fc="0.45", ec="0.2", lw=0.5, label=label))
    xmin, ymin, xmax, ymax = box
    shown = False
    for lm in scenario.landmarks:
        x, y = lm.position
        if not (xmin <= x <= xmax and ymin <= y <= ymax):
            continue
        r = scaled_footprint_radius_m(lm.cls, lm.size)
        ax.add_patch(Circle((x, y), r, fc="#8c564b", ec="k", lw=0.5, label=None if shown else "landmark"))
        ax.text(x, y + r + 0.4, lm.id, ha="center", va="bottom", fontsize=7, clip_on=True)
        shown = True


def plot_trajectory(
    scenario: Scenario,
    geometry: SafePathGeometry,
    truth: np.ndarray,
    estimate: np.ndarray,
    fixes: np.ndarray,
    path: str | Path,
    *,
    title: str = "",
    pad_m: float = 8.0,
    dpi: int = 110,
) -> Path:
    """The map around the path with the true and estimated tracks and the fixes, as a PNG at ``path``.

    ``truth``/``estimate``: ``(n, >=2)`` positions per tick; ``fixes``: ``(n, 2)`` with NaN where no fix came.
    """
    plt = _pyplot()
    truth = np.asarray(truth, dtype=float)[:, :2]
    estimate = np.asarray(estimate, dtype=float)[:, :2]
    fixes = np.asarray(fixes, dtype=float).reshape(-1, 2)
    fixes = fixes[np.all(np.isfinite(fixes), axis=1)]
    box = _view_box(geometry, [truth, estimate], pad_m)
    width, height = box[2] - box[0], box[3] - box[1]
    fig_h = 7.0
    fig_w = float(np.clip(fig_h * width / height + 1.5, 4.5, 12.0))
    fig, ax = plt.subplots(figsize=(fig_w, fig_h))
    _draw_map(ax, scenario, geometry, box)
    ax.scatter(fixes[:, 0], fixes[:, 1], s=5, color=FIX, alpha=0.6, lw=0, label=f"fixes ({len(fixes)})", zorder=3)
    ax.plot(*truth.T, color=TRUTH, lw=3.5, label="truth", zorder=4)  # wide: the estimate lies on it
    ax.plot(*estimate.T, color=ESTIMATE, lw=1.0, label="estimate", zorder=5)
    if len(truth):
        ax.plot(*truth[0], "o", color="k", ms=4, zorder=6)
        ax.plot(*truth[-1], "s", color="k", ms=4, zorder=6)
    ax.set_xlim(box[0], box[2])
    ax.set_ylim(box[1], box[3])
    ax.set_aspect("equal")
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")
    ax.set_title(title or geometry.path_id, fontsize=9)
    ax.legend(loc="best", fontsize=7, framealpha=0.8)
    ax.grid(True, lw=0.3, alpha=0.5)
    fig.tight_layout()
    return _save(fig, path, dpi)


def plot_fix_error_along_paths(
    scenario: Scenario,
    poses: Sequence[Sequence[float]],
    fixes: Sequence[Sequence[float] | None],
    path: str | Path,
    *,
    dpi: int = 110,
) -> Path:
    """Fix error (m) of each view against its arc length along the nearest safe path, one colour per path
    class; views without a fix are ticks under the axis. Returns ``path``."""
    from secnav.guidance.safe_path import build_safe_path

    plt = _pyplot()
    geos = [(p.path_class, build_safe_path(p)) for p in scenario.safe_paths]
    fig, ax = plt.subplots(figsize=(8, 4))
    rows: dict[int, list[tuple[float, float | None]]] = {}
    for pose, fix in zip(poses, fixes, strict=True):
        xy = np.asarray(pose[:2], dtype=float)
        (s, _), cls = min(((g.project(xy), c) for c, g in geos), key=lambda v: abs(v[0][1]))
        err = None if fix is None else float(np.hypot(*(np.asarray(fix, dtype=float) - xy)))
        rows.setdefault(cls, []).append((s, err))
    top = 0.0
    for cls in sorted(rows):
        colour = PATH_CLASS_COLOURS[(cls - 1) % len(PATH_CLASS_COLOURS)]
        ok = np.array([(s, e) for s, e in rows[cls] if e is not None]).reshape(-1, 2)
        bad = np.array([s for s, e in rows[cls] if e is None])
        n = len(rows[cls])
        ax.scatter(ok[:, 0], ok[:, 1], s=8, color=colour, alpha=0.7, label=f"class {cls}: {len(ok)}/{n} fixes")
        if len(bad):
            ax.plot(bad, np.zeros_like(bad), "|", color=colour, ms=10, transform=ax.get_xaxis_transform())
        if len(ok):
            top = max(top, float(np.percentile(ok[:, 1], 99)))
    ax.set_ylim(0.0, max(0.5, 1.1 * top))
    ax.set_xlabel("arc length along the view's safe path (m)")
    ax.set_ylabel("fix error (m)")
    ax.set_title("LanBLoc fix error along the safe paths (ticks under the axis: views without a fix)", fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(True, lw=0.3, alpha=0.5)
    fig.tight_layout()
    return _save(fig, path, dpi)


Interval = tuple[float, float, float]
"""A mean and its interval: (mean, low, high)."""

ERROR_METRICS = (("length_error_pct", "length error (%)"), ("ade_m", "ADE (m)"), ("fde_m", "FDE (m)"))


def plot_error_distributions(
    rows: Sequence[Mapping[str, Any]],
    path: str | Path,
    *,
    approaches: Sequence[str] = ("lanbloc", "ekf"),
    dpi: int = 90,
) -> Path:
    """Box plots of each episode's length error, ADE and FDE (``results.csv`` rows), grouped by path class with
    one box per approach, as a PNG at ``path``. Returns ``path``."""
    plt = _pyplot()
    classes = sorted({int(r["path_class"]) for r in rows})
    fig, axes = plt.subplots(1, len(ERROR_METRICS), figsize=(10, 3.2))
    width = 0.8 / max(1, len(approaches))
    for ax, (metric, label) in zip(axes, ERROR_METRICS, strict=True):
        for j, ap in enumerate(approaches):
            mine = [r for r in rows if r["approach"] == ap]
            data = [[float(r[metric]) for r in mine if int(r["path_class"]) == c] for c in classes]
            keep = [i for i, d in enumerate(data) if d]
            if not keep:
                continue
            pos = [i + 1 + (j - (len(approaches) - 1) / 2) * width for i in keep]
            colour = PATH_CLASS_COLOURS[j % len(PATH_CLASS_COLOURS)]
            box = ax.boxplot([data[i] for i in keep], positions=pos, widths=width * 0.9, patch_artist=True)
            for patch in box["boxes"]:
                patch.set(facecolor=colour, alpha=0.5)
            ax.plot([], [], "s", color=colour, alpha=0.5, label=ap)
        ax.set_xticks(range(1, len(classes) + 1), [f"class {c}" for c in classes])
        ax.set_ylabel(label)
        ax.grid(True, axis="y", lw=0.3, alpha=0.5)
    axes[0].legend(fontsize=7)
    fig.suptitle("error per episode, by path class and approach", fontsize=9)
    fig.tight_layout()
    return _save(fig, path, dpi)


def plot_ours_vs_paper(
    panels: Sequence[tuple[str, Mapping[str, Mapping[str, Interval]], Mapping[str, Mapping[str, float]]]],
    path: str | Path,
    *,
    dpi: int = 90,
) -> Path:
    """One panel per ``(y label, ours, paper)``: for each group label (e.g. a path class) and approach, our mean with
    its interval ``ours[approach][label] = (mean, low, high)`` as a solid bar and ``paper[approach][label]`` as a
    hatched bar beside it. Labels missing from one side are left out there. Returns ``path``."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(panels), figsize=(4.5 * len(panels), 3.2), squeeze=False)
    for ax, (ylabel, ours, paper) in zip(axes[0], panels, strict=True):
        approaches = list(dict.fromkeys([*ours, *paper]))
        labels = list(dict.fromkeys([k for ap in approaches for k in (*paper.get(ap, {}), *ours.get(ap, {}))]))
        width = 0.8 / (2 * len(approaches))
        for j, ap in enumerate(approaches):
            colour = PATH_CLASS_COLOURS[j % len(PATH_CLASS_COLOURS)]
            named: set[str] = set()  # one legend entry per approach and side

            def legend(side: str, ap: str = ap, named: set[str] = named) -> str | None:
                first = side not in named
                named.add(side)
                return f"{ap} {side}" if first else None

            for k, label in enumerate(labels):
                x = k + (2 * j - len(approaches) + 0.5) * width
                if label in ours.get(ap, {}):
                    m, lo, hi = ours[ap][label]
                    ax.bar(x, m, width, color=colour, yerr=[[m - lo], [hi - m]], capsize=2, label=legend("ours"))
                if label in paper.get(ap, {}):
                    ax.bar(
                        x + width,
                        paper[ap][label],
                        width,
                        color="white",
                        edgecolor=colour,
                        hatch="//",
                        label=legend("paper"),
                    )
        ax.set_xticks(range(len(labels)), labels)
        ax.set_ylabel(ylabel)
        ax.set_ylim(top=ax.get_ylim()[1] * 1.35)  # room for the legend above the bars
        ax.grid(True, axis="y", lw=0.3, alpha=0.5)
        ax.legend(fontsize=7, ncols=2, loc="upper center")
    fig.tight_layout()
    return _save(fig, path, dpi)


def stanford_diagram(
    hpl: np.ndarray,
    error: np.ndarray,
    alert_limit: np.ndarray,
    path: str | Path,
    *,
    title: str = "Stanford diagram",
    bins: int = 120,
    dpi: int = 90,
) -> Path:
    """The Stanford diagram of integrity monitoring as a PNG at ``path``: per epoch the true horizontal error
    (x) against the protection level (y), both divided by that epoch's alert limit (so the alert limit is 1 on
    both axes although it varies along the corridor). A 2-D histogram with a log colour scale (≥ 10⁵ epochs stay
    legible); the diagonal error = PL and the lines at 1 bound the regions; the legend gives the shares of
    :func:`secnav.metrics.integrity_stats` (MI, HMI, availability). Epochs with AL ≤ 0 (the estimate outside the
    corridor) are counted but drawn at the top edge. Returns ``path``."""
    from matplotlib.colors import LogNorm

    from secnav.metrics import STANFORD_TOP, integrity_stats, stanford_normalised

    plt = _pyplot()
    stats = integrity_stats(hpl, error, alert_limit)
    x, y = stanford_normalised(hpl, error, alert_limit)
    top = STANFORD_TOP
    fig, ax = plt.subplots(figsize=(5.6, 4.8))
    if len(x):
        h = ax.hist2d(x, y, bins=bins, range=[[0, top], [0, top]], norm=LogNorm(), cmap="viridis", cmin=1)
        fig.colorbar(h[3], ax=ax, label="epochs")
    _stanford_frame(ax, stats.epochs, stats.available, stats.misleading, stats.hazardous, title)
    fig.tight_layout()
    return _save(fig, path, dpi)


def stanford_diagram_counts(
    counts: np.ndarray,
    regions: Mapping[str, int],
    path: str | Path,
    *,
    title: str = "Stanford diagram",
    dpi: int = 90,
) -> Path:
    """The Stanford diagram of pre-binned epochs (:func:`secnav.metrics.stanford_histogram`, summed over episodes)
    as a PNG at ``path``; ``regions``: the exact ``epochs``, ``available``, ``misleading`` and ``hazardous`` counts
    (a sweep's rows add them up; the bins cannot give them, the alert limit varies per epoch). Returns ``path``."""
    from matplotlib.colors import LogNorm

    from secnav.metrics import STANFORD_TOP

    plt = _pyplot()
    c = np.asarray(counts, dtype=float)
    fig, ax = plt.subplots(figsize=(5.6, 4.8))
    if c.sum() > 0:
        edges = np.linspace(0, STANFORD_TOP, c.shape[0] + 1)
        shown = np.where(c > 0, c, np.nan).T  # pcolormesh: rows are y
        mesh = ax.pcolormesh(edges, edges, shown, norm=LogNorm(vmin=1, vmax=c.max()), cmap="viridis")
        fig.colorbar(mesh, ax=ax, label="epochs")
    r = regions
    _stanford_frame(ax, r["epochs"], r["available"], r["misleading"], r["hazardous"], title)
    fig.tight_layout()
    return _save(fig, path, dpi)


def _stanford_frame(ax: Any, epochs: int, available: int, misleading: int, hazardous: int, title: str) -> None:
    """The Stanford diagram's lines, region labels with their shares, axes and title."""
    top = 2.0
    ax.plot([0, top], [0, top], "k-", lw=0.8)
    ax.axvline(1.0, color="k", lw=0.8, ls="--")
    ax.axhline(1.0, color="k", lw=0.8, ls="--")
    n = max(epochs, 1)
    availability = available / epochs if epochs else 0.0
    ax.text(0.03, 1.85, f"system unavailable (PL ≥ AL): {1 - availability:.2%}", fontsize=7)
    ax.text(0.55, 0.15, f"MI (error > PL, PL < AL): {misleading} ({misleading / n:.2e})", fontsize=7)
    ax.text(1.05, 0.55, f"HMI (error > AL > PL):\n{hazardous} ({hazardous / n:.2e})", fontsize=7)
    ax.text(0.03, 0.85, f"nominal ({epochs} epochs,\navailability {availability:.2%})", fontsize=7)
    ax.set_xlabel("true horizontal error / alert limit")
    ax.set_ylabel("horizontal protection level / alert limit")
    ax.set_xlim(0, top)
    ax.set_ylim(0, top)
    ax.set_title(title, fontsize=9)


APPROACH_COLOURS = {"lanbloc": "#d62728", "ekf": "#1f77b4", "dead-reckoning": "#9467bd", "oracle": "#2ca02c"}


def plot_class_tracks(
    scenario: Scenario,
    path_class: int,
    tracks: Mapping[tuple[str, str], Sequence[np.ndarray]],
    path: str | Path,
    *,
    title: str = "",
    dpi: int = 110,
) -> Path:
    """One path class: its paths' corridors and references, and sample true tracks per approach.

    ``tracks[(path_id, approach)]``: (n, >=2) true positions of each sampled trial. Returns ``path``.
    """
    from matplotlib.patches import Polygon

    from secnav.guidance.safe_path import build_safe_path

    plt = _pyplot()
    paths = [p for p in scenario.safe_paths if p.path_class == path_class]
    geos = {p.id: build_safe_path(p) for p in paths}
    fig, ax = plt.subplots(figsize=(8, 8))
    for i, h in enumerate(scenario.hazards):
        ax.add_patch(Polygon(np.asarray(h.outline()), closed=True, fc=HAZARD, alpha=0.2, ec=HAZARD,
                             label="hazard" if i == 0 else None))  # fmt: skip
    for pid, g in geos.items():
        ext = np.asarray(g.corridor.exterior.coords)
        ax.add_patch(Polygon(ext, closed=True, fc=CORRIDOR, alpha=0.08, ec=CORRIDOR, lw=0.8))
        ax.plot(*g.reference.T, color="grey", lw=0.6, ls="--")
        ax.text(*g.reference[-1], pid, fontsize=7, ha="left", va="bottom")
    shown: set[str] = set()
    for (pid, ap), runs in tracks.items():
        if pid not in geos:
            continue
        for tr in runs:
            tr = np.asarray(tr, dtype=float)
            ax.plot(tr[:, 0], tr[:, 1], color=APPROACH_COLOURS.get(ap, "k"), lw=0.6, alpha=0.5,
                    label=None if ap in shown else ap)  # fmt: skip
            shown.add(ap)
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")
    ax.set_title(title or f"path class {path_class}", fontsize=9)
    ax.legend(loc="best", fontsize=7, framealpha=0.8)
    ax.grid(True, lw=0.3, alpha=0.5)
    fig.tight_layout()
    return _save(fig, path, dpi)


def plot_error_along_paths(
    curves: Mapping[tuple[int, str], tuple[np.ndarray, np.ndarray]],
    path: str | Path,
    *,
    ylabel: str = "distance of the true track from the reference (m)",
    title: str = "",
    dpi: int = 110,
) -> Path:
    """Mean error against the fraction of the path done, one panel per path class, one line per approach.

    ``curves[(path_class, approach)] = (fraction (k,), mean error (k,))``. Returns ``path``.
    """
    plt = _pyplot()
    classes = sorted({c for c, _ in curves})
    fig, axes = plt.subplots(1, len(classes), figsize=(4.2 * len(classes), 3.6), squeeze=False, sharey=True)
    for ax, cls in zip(axes[0], classes, strict=True):
        for (c, ap), (x, y) in curves.items():
            if c == cls:
                ax.plot(x, y, color=APPROACH_COLOURS.get(ap, "k"), lw=1.2, label=ap)
        ax.set_title(f"path class {cls}", fontsize=9)
        ax.set_xlabel("fraction of the path (arc length)")
        ax.grid(True, lw=0.3, alpha=0.5)
    axes[0][0].set_ylabel(ylabel, fontsize=8)
    axes[0][-1].legend(fontsize=7)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return _save(fig, path, dpi)


def plot_robustness_fault(
    strengths: Sequence[str],
    series: Sequence[str],
    shares: Mapping[str, Sequence[float]],
    path: str | Path,
    *,
    title: str = "",
    dpi: int = 90,
) -> Path:
    """One fault of the robustness sweep as a PNG: one panel per entry of ``shares`` (e.g. fully inside, goal,
    safe stop, ends outside), each the share of trials per strength (x) for each series (approach and defences).
    Point ``i`` of every panel is ``(strengths[i], series[i], shares[panel][i])``. Returns ``path``."""
    plt = _pyplot()
    order = list(dict.fromkeys(strengths))
    names = list(dict.fromkeys(series))
    cols = 2
    rows = math.ceil(len(shares) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(7.6, 2.4 * rows + 0.9), sharex=True, sharey=True, squeeze=False)
    for ax, (panel, values) in zip(axes.flat, shares.items(), strict=False):
        for k, name in enumerate(names):
            idx = [i for i, s in enumerate(series) if s == name]
            x = [order.index(strengths[i]) + (k - 1.5) * 0.04 for i in idx]  # a nudge: equal points stay visible
            ax.plot(x, [values[i] for i in idx], "o-", color=f"C{k}", ms=4, label=name)
        ax.set_title(panel, fontsize=8)
        ax.set_ylim(-0.05, 1.05)
        ax.set_xticks(range(len(order)), order, fontsize=6, rotation=12)
        ax.tick_params(labelsize=7)
    for ax in axes.flat[len(shares) :]:
        ax.set_visible(False)
    for ax in axes[:, 0]:
        ax.set_ylabel("share of trials", fontsize=7)
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, fontsize=7, ncols=len(names), loc="lower center")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    return _save(fig, path, dpi)
