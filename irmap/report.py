"""What a session leaves behind: its output folder and the summary table.

``write_outputs`` writes the map (landmark JSON with full covariances, GeoJSON, nav2
occupancy) and, when the truth is known, ``metrics.json``; ``summary`` is the table printed
at the end of ``irmap run`` and ``irmap replay``.
"""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

from irmap_robot.world import TARGET_TYPES

from . import export
from .metrics import format_metric
from .session import Step

__all__ = ["write_map", "write_outputs", "summary"]


def write_map(out: Path, landmarks, stem: str = "map") -> list[Path]:
    """``map.json``, ``map.geojson`` and the nav2 ``map.pgm`` + ``map.yaml`` of confirmed landmarks."""
    out.mkdir(parents=True, exist_ok=True)
    confirmed = [lm for lm in landmarks if lm.confirmed]
    paths = [export.write_json(out / f"{stem}.json", export.to_json(confirmed)),
             export.write_json(out / f"{stem}.geojson", export.to_geojson(confirmed))]
    if confirmed:
        grid, origin = export.occupancy(confirmed)
        paths += list(export.write_nav2(out / stem, grid, 0.05, origin))
    return paths


def write_outputs(out: Path, steps: list[Step], metrics: dict | None) -> list[Path]:
    paths = write_map(out, steps[-1].landmarks if steps else [])
    if metrics is not None:
        p = out / "metrics.json"
        p.write_text(json.dumps(metrics, indent=2) + "\n", encoding="utf-8")
        paths.append(p)
    return paths


def summary(steps: list[Step], metrics: dict | None, seconds: float) -> str:
    """The end-of-session table: poses, detections and landmarks per type, and the scores
    (``n/a`` for a figure that had nothing to measure it on: no matched point, no matched wall)."""
    det = Counter(d.type for s in steps for d in s.detections)
    lms = Counter(lm.type for lm in (steps[-1].landmarks if steps else []) if lm.confirmed)
    kinds = list(TARGET_TYPES)
    lines = [f"poses {len(steps)}   time {seconds:.1f} s",
             f"{'':<12}" + "".join(f"{k:>10}" for k in kinds + ["undecided"]),
             f"{'detections':<12}" + "".join(f"{det.get(k, 0):>10}" for k in kinds + ["undecided"]),
             f"{'landmarks':<12}" + "".join(f"{lms.get(k, 0):>10}" for k in kinds) + f"{'':>10}"]
    if metrics:
        def pct(x):
            return format_metric(None if x is None else 100 * x, "%", ".1f")

        def cm(key):                   # an error figure: "n/a" when there was nothing to measure
            return format_metric(metrics.get(key), "cm")

        def deg(key):
            return format_metric(metrics.get(key), "deg")

        lines += [
            "against the ground truth:",
            f"  recall {pct(metrics['recall'])} of {metrics['features_in_reach']} features in reach, "
            f"precision {pct(metrics['precision'])}, type accuracy {pct(metrics['type_accuracy'])}",
            f"  points RMS {cm('point_rmse_cm')} (single scans {cm('single_point_rmse_cm')}), "
            f"walls rho {cm('wall_rho_mae_cm')} / phi {deg('wall_phi_mae_deg')} "
            f"(single scans {cm('single_wall_rho_mae_cm')} / {deg('single_wall_phi_mae_deg')})",
            f"  single scans placed with the true poses: points {cm('single_true_pose_point_rmse_cm')}, "
            f"walls {cm('single_true_pose_wall_rho_mae_cm')} / {deg('single_true_pose_wall_phi_mae_deg')}",
        ]
        if "final_pose_error_cm" in metrics:
            nees = metrics.get("pose_nees_mean")
            lines.append(f"  final pose error {cm('final_pose_error_cm')}, {deg('final_heading_error_deg')}"
                         + (f"; mean pose NEES {nees:.2f} (3 expected)" if nees is not None else ""))
        if metrics.get("final_pose_error_cm_per_robot"):
            lines.append("  per robot: " + "; ".join(
                f"{k}: final {format_metric(f, 'cm')}, {format_metric(h, 'deg')}, mean {format_metric(m, 'cm')}"
                for k, (f, h, m) in enumerate(zip(metrics["final_pose_error_cm_per_robot"],
                                                  metrics["final_heading_error_deg_per_robot"],
                                                  metrics["mean_pose_error_cm_per_robot"])))
                         + " (the final pose error above is the worst robot's)")
        if metrics.get("mean_pose_error_cm") is not None:
            lines.append(f"  mean pose error over the session {cm('mean_pose_error_cm')}")
        if "relocalised_at" in metrics:
            found = metrics["relocalised_at"]
            lines.append(f"  localisation: relocalised at stop{'s' if len(found) != 1 else ''} "
                         f"{', '.join(map(str, found))}" if found else "  localisation: never lost")
            if metrics["lost_at_end"]:
                lines.append("  localisation: LOST at the end: no pose in the map explains the last scans")
        if metrics.get("surfaces_without_references"):
            lines.append(f"  out of reach for want of references: every feature of "
                         f"{', '.join(metrics['surfaces_without_references'])}")
    return "\n".join(lines)
