"""``fragments_3d.png``: the whole cap at the end of a run as the paper's Figs. 6-7 show it.

Two views with axes in mm: the plan (x, y), looking down the cap's axis, and the side (x, z).
Material points of fragments of at least two points are coloured by fragment (a qualitative
palette cycled over the fragment ids, largest fragment first); failed points still on the body
are drawn small and light grey, so the eroded centre and the cracks read as gaps in the cap;
single-point fragments are left out, as in the paper's Fig. 7. Matplotlib (Agg), so it needs
no OpenGL.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .rundir import atomic_path

#: qualitative colours cycled over fragment ids (matplotlib's tab20)
_PALETTE = "tab20"


def plot_fragments(path, x, volume, labels, failed, discarded, time_s: float,
                   title: str = "") -> Path:
    """Write the two views of the material points ``x`` (M, 3) [m] to ``path``.

    volume (M,) [m^3] sizes the markers; labels (M,) fragment id per point (-1 for failed
    points; ids numbered largest first); failed, discarded (M,) bool.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = np.asarray(x) * 1e3
    labels = np.asarray(labels)
    sizes = np.bincount(labels[labels >= 0], minlength=1) if np.any(labels >= 0) else np.zeros(1)
    shown = (labels >= 0) & (sizes[np.maximum(labels, 0)] >= 2)
    debris = np.asarray(failed) & ~np.asarray(discarded)
    fig, axes = plt.subplots(1, 2, figsize=(14, 6.5), gridspec_kw={"width_ratios": [1, 1.25]})
    # marker area ~ the point's cross-section in points^2 of a 6.5-inch panel over the cap's span
    span = max(np.ptp(x[:, :2], axis=0).max(), 1e-6) if len(x) else 1.0
    scale = (6.5 * 72 / span) ** 2
    area = np.pi * np.cbrt(3 * np.asarray(volume) * 1e9 / (4 * np.pi)) ** 2 * scale
    cmap = matplotlib.colormaps[_PALETTE]
    for ax, (i, j), name in ((axes[0], (0, 1), "plan"), (axes[1], (0, 2), "side")):
        ax.scatter(x[debris, i], x[debris, j], s=0.3 * area[debris], c="0.85", linewidths=0,
                   rasterized=True, label="failed, still on the body")
        ax.scatter(x[shown, i], x[shown, j], s=area[shown], c=cmap(labels[shown] % cmap.N),
                   linewidths=0, rasterized=True)
        ax.set_xlabel(f"{'xyz'[i]} [mm]")
        ax.set_ylabel(f"{'xyz'[j]} [mm]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(f"{name} view")
    n_shown = int(len(np.unique(labels[shown])))
    fig.suptitle(f"{title}t = {time_s * 1e6:.1f} µs: {n_shown} fragments of ≥ 2 points "
                 f"(coloured), {int(debris.sum())} failed points still on the body (grey)")
    fig.tight_layout()
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return path
