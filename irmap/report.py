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
    """The end-of-session table: poses, detections and landmarks per type, and the scores."""
    det = Counter(d.type for s in steps for d in s.detections)
    lms = Counter(lm.type for lm in (steps[-1].landmarks if steps else []) if lm.confirmed)
    kinds = list(TARGET_TYPES)
    lines = [f"poses {len(steps)}   time {seconds:.1f} s",
             f"{'':<12}" + "".join(f"{k:>10}" for k in kinds + ["undecided"]),
             f"{'detections':<12}" + "".join(f"{det.get(k, 0):>10}" for k in kinds + ["undecided"]),
             f"{'landmarks':<12}" + "".join(f"{lms.get(k, 0):>10}" for k in kinds) + f"{'':>10}"]
    if metrics:
        def pct(x):
            return f"{100 * x:.1f} %"

        lines += [
            "against the ground truth:",
            f"  recall {pct(metrics['recall'])} of {metrics['features_in_reach']} features in reach, "
            f"precision {pct(metrics['precision'])}, type accuracy {pct(metrics['type_accuracy'])}",
            f"  points RMS {metrics['point_rmse_cm']:.2f} cm (single scans {metrics['single_point_rmse_cm']:.2f} cm), "
            f"walls rho {metrics['wall_rho_mae_cm']:.2f} cm / phi {metrics['wall_phi_mae_deg']:.2f} deg "
            f"(single scans {metrics['single_wall_rho_mae_cm']:.2f} cm / {metrics['single_wall_phi_mae_deg']:.2f} deg)",
            f"  single scans placed with the true poses: points {metrics['single_true_pose_point_rmse_cm']:.2f} cm, "
            f"walls {metrics['single_true_pose_wall_rho_mae_cm']:.2f} cm / "
            f"{metrics['single_true_pose_wall_phi_mae_deg']:.2f} deg",
        ]
        if "final_pose_error_cm" in metrics:
            nees = metrics.get("pose_nees_mean")
            lines.append(f"  final pose error {metrics['final_pose_error_cm']:.2f} cm, "
                         f"{metrics['final_heading_error_deg']:.2f} deg"
                         + (f"; mean pose NEES {nees:.2f} (3 expected)" if nees is not None else ""))
    return "\n".join(lines)
