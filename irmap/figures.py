"""Pictures of simulated scans: the analogues of paper A's Figures 3-7 and paper B's Figure 3.

Every function takes datasets or a :class:`~irmap.protocol.Lab` and writes PNG files; none of
them feeds anything back into the simulation.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from irmap_robot.world import TARGET_TYPES

from .dataset import ScanSet
from .features import central_reading

__all__ = ["draw_paper_a_figures", "draw_dual_figure", "FIGURE_FILES"]

FIGURE_FILES = {
    "plane": "fig3_plane_scans.png",
    "corner": "fig4_corner_scans.png",
    "edge": "fig5_edge_scans.png",
    "cylinder": "fig6_cylinder_scans.png",
    "central": "fig7_central_intensity.png",
    "dual": "paper_b_fig3_dual_scans.png",
}
_WINDOW_DEG = {"plane": 90.0, "corner": 120.0, "edge": 90.0, "cylinder": 90.0}   # as paper A plots them


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def draw_paper_a_figures(refs: ScanSet, out_dir: str | Path, every_cm: float = 5.0) -> list[Path]:
    """Figures 3-6 (scans of each type at several distances) and Figure 7 (central intensity
    against distance) from one-sensor reference scans."""
    plt = _pyplot()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    angles_deg = np.degrees(refs.scan_angle_rad)
    seed = refs.meta.get("seed")
    written = []
    for kind in TARGET_TYPES:
        idx = np.nonzero(refs.truth_type == kind)[0]
        ranges_cm = refs.truth_range_m[idx] * 100
        keep = idx[np.isclose(np.mod(ranges_cm - ranges_cm.min() + 1e-6, every_cm), 0, atol=1e-3)]
        fig, ax = plt.subplots(figsize=(7.5, 4.2), dpi=110)
        cmap = plt.get_cmap("viridis")
        for n, i in enumerate(keep):
            ax.plot(angles_deg, refs.intensity_v[i, 0], lw=1.0, color=cmap(n / max(len(keep) - 1, 1)),
                    label=f"{refs.truth_range_m[i] * 100:.0f} cm")
        w = _WINDOW_DEG[kind]
        ax.set_xlim(-w, w)
        ax.set_ylim(0, 12)
        ax.set_xlabel("scan angle (deg)")
        ax.set_ylabel("intensity (V)")
        ax.set_title(f"{kind}: scans at azimuth 0, {ranges_cm.min():.0f}-{ranges_cm.max():.0f} cm (simulated, seed {seed})")
        ax.legend(fontsize=7, ncol=2, loc="upper right")
        ax.grid(alpha=0.3)
        fig.tight_layout()
        path = out_dir / FIGURE_FILES[kind]
        fig.savefig(path)
        plt.close(fig)
        written.append(path)

    fig, ax = plt.subplots(figsize=(7.5, 4.2), dpi=110)
    for kind, marker in zip(TARGET_TYPES, "o^sd"):
        idx = np.nonzero(refs.truth_type == kind)[0]
        prom = 0.02 * max(float(refs.intensity_v[idx].max()), 1e-9)
        c = [central_reading(refs.intensity_v[i, 0], kind == "corner", prom) for i in idx]
        ax.plot(refs.truth_range_m[idx] * 100, c, marker=marker, ms=4, lw=1, label=kind)
    sat = refs.meta.get("simulator", {}).get("sensor", {}).get("electronics", {}).get("saturation_v")
    if sat:
        ax.axhline(sat, color="grey", ls=":", lw=1)
    ax.axhline(refs.meta.get("detection_floor_v", 0.3), color="grey", ls="--", lw=1)
    ax.set_xlabel("distance (cm)")
    ax.set_ylabel("central intensity (V)")
    ax.set_title("central intensity (maximum; dip for a corner) against distance")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path = out_dir / FIGURE_FILES["central"]
    fig.savefig(path)
    plt.close(fig)
    written.append(path)
    return written


def draw_dual_figure(tests: ScanSet, out_dir: str | Path) -> Path:
    """Paper B's Figure 3: left and right scans of each type (the first scan of each)."""
    plt = _pyplot()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    angles_deg = np.degrees(tests.scan_angle_rad)
    fig, axes = plt.subplots(2, 2, figsize=(9, 6), dpi=110, sharex=True)
    for ax, kind in zip(axes.ravel(), TARGET_TYPES):
        idx = np.nonzero(tests.truth_type == kind)[0]
        if idx.size == 0:
            continue
        i = idx[np.argmin(np.abs(tests.truth_azimuth_rad[idx]))]
        for j, (name, color) in enumerate(zip(tests.sensor_names, ("tab:blue", "tab:red"))):
            ax.plot(angles_deg, tests.intensity_v[i, j], lw=1, color=color, label=name)
        ax.axvline(math.degrees(tests.truth_azimuth_rad[i]), color="grey", ls=":", lw=1)
        ax.set_title(f"{kind}, {tests.truth_range_m[i] * 100:.1f} cm, "
                     f"{math.degrees(tests.truth_azimuth_rad[i]):.1f} deg", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    for ax in axes[1]:
        ax.set_xlabel("scan angle (deg)")
    for ax in axes[:, 0]:
        ax.set_ylabel("intensity (V)")
    fig.suptitle(f"two sensors, {tests.separation_m * 100:.0f} cm apart (simulated, seed {tests.meta.get('seed')})",
                 fontsize=10)
    fig.tight_layout()
    path = out_dir / FIGURE_FILES["dual"]
    fig.savefig(path)
    plt.close(fig)
    return path
