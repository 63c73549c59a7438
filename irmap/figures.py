"""Pictures: simulated scans (the analogues of paper A's Figures 3-7 and paper B's Figure 3)
and a feature map (:func:`map_png`).

Every function takes datasets, a :class:`~irmap.protocol.Lab` or a map and writes PNG files;
none of them feeds anything back into the simulation or the mapping.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from irmap_robot.world import TARGET_TYPES

from .dataset import ScanSet
from .drawing import (PATH_COLOR, TRUE_PATH_COLOR, TRUTH_COLOR, TYPE_COLORS, circles_m, ellipses_m, k_sigma,
                      wall_segments_m)
from .features import central_reading
from .mapper import LANDMARK_TYPES, LandmarkEstimate

__all__ = ["draw_paper_a_figures", "draw_dual_figure", "map_png", "FIGURE_FILES"]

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


def _mpl(rgb, alpha=1.0):
    return (*(c / 255.0 for c in rgb), alpha)


def map_png(landmarks: list[LandmarkEstimate], path: str | Path, truth=None, poses=None, *,
            true_poses=None, cylinder_radius_m: float = 0.048, probability: float = 0.95,
            title: str | None = None, size_in=(7.0, 6.0), dpi: int = 110) -> Path:
    """A feature map as a PNG of exactly ``size_in * dpi`` pixels, world frame, metres, y up.

    landmarks : the map (walls as segments over their extent, corners, edges and points as
    markers by type with their ``probability`` covariance ellipses, cylinders as circles of
    ``cylinder_radius_m`` with ellipses on their centres; tentative landmarks are faded);
    truth : a :class:`~irmap.truth.Truth` drawn in grey underneath; poses : (n, 3) the
    estimated path (x_m, y_m, heading_rad), its last pose as an arrow, or a list of such, one a
    robot (and the same for true_poses); true_poses : (n, 3) the
    true path when known. Returns ``path``.
    """
    plt = _pyplot()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=size_in, dpi=dpi)
    if truth is not None:
        for i, (a, b) in enumerate(truth.segments()):
            ax.plot([a[0], b[0]], [a[1], b[1]], color=_mpl(TRUTH_COLOR), lw=3, solid_capstyle="butt", zorder=1,
                    label=None if i else "truth")
        pts = [p for p in truth.points if p.type != "cylinder"]
        if pts:
            xy = np.array([p.position_m for p in pts])
            ax.scatter(xy[:, 0], xy[:, 1], s=40, marker="s", facecolors="none", edgecolors=_mpl(TRUTH_COLOR), zorder=1)
        for p in truth.points:
            if p.type == "cylinder":
                ring = circles_m(p.position_m, p.radius_m)[0]
                ax.fill(ring[:, 0], ring[:, 1], color=_mpl(TRUTH_COLOR, 0.6), lw=0, zorder=1)
    for label, tracks, color in (("true path", true_poses, TRUE_PATH_COLOR), ("path", poses, PATH_COLOR)):
        if tracks is None:
            continue
        for i, track in enumerate(tracks if isinstance(tracks, list) else [tracks]):   # one a robot
            if len(track) == 0:
                continue
            track = np.asarray(track, dtype=float).reshape(-1, 3)
            ax.plot(track[:, 0], track[:, 1], color=_mpl(color), lw=1.0, zorder=2, label=None if i else label)
            x, y, th = track[-1]
            ax.annotate("", xy=(x + 0.15 * math.cos(th), y + 0.15 * math.sin(th)), xytext=(x, y), zorder=5,
                        arrowprops={"arrowstyle": "-|>", "color": _mpl(color), "lw": 1.2})
    k = k_sigma(probability)
    for kind in LANDMARK_TYPES:
        group = [lm for lm in landmarks if lm.type == kind]
        if not group:
            continue
        alpha = np.where([lm.confirmed for lm in group], 1.0, 0.35)
        color = TYPE_COLORS[kind]
        n_label = f"{kind} ({len(group)})"
        if kind == "plane":
            segs = wall_segments_m([lm.mean for lm in group], [lm.extent_m for lm in group])
            for i, (seg, a) in enumerate(zip(segs, alpha)):
                ax.plot(seg[:, 0], seg[:, 1], color=_mpl(color, a), lw=2.2, zorder=3, label=None if i else n_label)
            continue
        mean = np.array([lm.mean for lm in group], dtype=float)
        rings = ellipses_m(mean, np.array([lm.covariance for lm in group], dtype=float), k)
        for ring, a in zip(rings, alpha):
            ax.plot(ring[:, 0], ring[:, 1], color=_mpl(color, a), lw=0.8, zorder=3)
        if kind == "cylinder":
            for i, (ring, a) in enumerate(zip(circles_m(mean, cylinder_radius_m), alpha)):
                ax.plot(ring[:, 0], ring[:, 1], color=_mpl(color, a), lw=1.6, zorder=4, label=None if i else n_label)
        else:
            ax.scatter(mean[:, 0], mean[:, 1], s=22, marker={"corner": "v", "edge": "^"}.get(kind, "o"),
                       color=[_mpl(color, a) for a in alpha], zorder=4, label=n_label)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(alpha=0.3)
    n_conf = sum(lm.confirmed for lm in landmarks)
    ax.set_title(title or f"feature map: {len(landmarks)} landmarks ({n_conf} confirmed), "
                          f"{probability:.0%} ellipses", fontsize=10)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)   # off the map
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path
