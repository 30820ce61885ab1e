"""The plan file (``plan.json``, versioned schema) and the Markdown report.

Schema ``baseloc.plan/1`` (lengths in metres, angles in radians, volumes in m^3)::

    {
      "schema": "baseloc.plan/1",
      "scenario": "<name>", "complete": bool, "coverage": float in [0, 1],
      "path_length_m": float, "covered_length_m": float, "planner": "dp" | "greedy",
      "stages": [{"index", "base": {"x", "y", "yaw"}, "t_start_m", "t_end_m",
                  "volume_m3", "cells": [int], "branch": [int],
                  "joint_path_rad": [[float] * dof],      # one row per cell
                  "cell_t_m": [float], "cell_target_m": [[x, y, z]],   # of those rows
                  "motion": {"t_m": [float], "q_rad": [[float] * dof]} | null}],
      "gaps": [{"t_start_m", "t_end_m", "reason", "detail"}],
      "dp_table": [{"stage", "state_m", "segment_start_m", "decision": {...},
                    "value", "stage_return", "output_state_m", "start_included",
                    "back_pointer", "n_evals"}],
      "statistics": {...}, "config": {resolved scenario}, "versions": {package: version},
      "verification": {"ok": bool, "stages": [...]}      # see baseloc_core.verify
    }

``joint_path_rad`` holds the arm's joint vector at each cell's representative point
(``cell_t_m`` along the path, world-frame point ``cell_target_m``); ``motion`` is the dense
re-tracking of the motion check, from ``t_start_m`` to ``t_end_m``, fine enough to execute.

Files are written to a temporary name and renamed, so an interrupted run never leaves a
half-written plan behind.
"""

from __future__ import annotations

import json
import os
import platform
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

from baseloc_core.types import BasePose, Plan, Stage, TaskCells

SCHEMA = "baseloc.plan/1"


def _base(b: BasePose) -> dict[str, float]:
    return {"x": b.x, "y": b.y, "yaw": b.yaw}


def package_versions() -> dict[str, str]:
    """Versions of baseloc and of the libraries that shape its results."""
    out = {"python": platform.python_version()}
    for pkg in ("baseloc", "numpy", "scipy", "pin", "coal", "example-robot-data", "pydantic"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            out[pkg] = "not installed"
    return out


def _motion(s: Stage) -> dict[str, Any] | None:
    if s.motion_t is None or s.motion_q is None:
        return None
    return {"t_m": s.motion_t.tolist(), "q_rad": s.motion_q.tolist()}


def plan_to_dict(
    plan: Plan, scenario_name: str, config: dict[str, Any], cells: TaskCells | None = None
) -> dict[str, Any]:
    """The JSON document of a plan (see the module docstring); ``cells`` adds each joint
    path row's arc length and target point."""
    return {
        "schema": SCHEMA,
        "scenario": scenario_name,
        "complete": plan.complete,
        "coverage": plan.coverage,
        "path_length_m": plan.path_length,
        "covered_length_m": plan.covered_length,
        "planner": plan.planner,
        "stages": [
            {
                "index": s.index,
                "base": _base(s.base),
                "t_start_m": s.t_start,
                "t_end_m": s.t_end,
                "volume_m3": s.volume,
                "cells": s.cells.tolist(),
                "branch": s.branch.tolist(),
                "joint_path_rad": s.joint_path.tolist(),
                **(
                    {
                        "cell_t_m": cells.t_ref[s.cells].tolist(),
                        "cell_target_m": cells.points[s.cells].tolist(),
                    }
                    if cells is not None
                    else {}
                ),
                "motion": _motion(s),
            }
            for s in plan.stages
        ],
        "gaps": [
            {
                "t_start_m": g.t_start,
                "t_end_m": g.t_end,
                "reason": g.reason.label,
                "detail": g.detail,
            }
            for g in plan.gaps
        ],
        "dp_table": [
            {
                "stage": e.stage,
                "state_m": e.state,
                "segment_start_m": e.segment_start,
                "decision": _base(e.decision),
                "value": e.value,
                "stage_return": e.stage_return,
                "output_state_m": e.output_state,
                "start_included": e.start_included,
                "back_pointer": e.back_pointer,
                "n_evals": e.n_evals,
            }
            for e in plan.dp_table
        ],
        "statistics": plan.statistics,
        "config": config,
        "versions": package_versions(),
    }


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and a rename."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def write_plan_json(path: Path, document: dict[str, Any]) -> None:
    """Write a plan document as indented JSON."""
    write_atomic(path, json.dumps(document, indent=1, allow_nan=False) + "\n")


def summary_rows(plan: Plan) -> list[list[str]]:
    """Rows of the stage summary table: stage, base, interval, length, volume."""
    rows = []
    for s in plan.stages:
        rows.append(
            [
                str(s.index),
                f"({s.base.x:.2f}, {s.base.y:.2f})",
                f"{s.base.yaw:.2f}",
                f"{s.t_start:.2f} - {s.t_end:.2f}",
                f"{s.t_end - s.t_start:.2f}",
                f"{s.volume:.3f}",
                str(len(s.cells)),
            ]
        )
    return rows


SUMMARY_HEADER = [
    "stage",
    "base (x, y) m",
    "yaw rad",
    "t-interval m",
    "length m",
    "volume m3",
    "cells",
]


def markdown_table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def text_table(header: list[str], rows: list[list[str]]) -> str:
    widths = [
        max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(header)
    ]
    fmt = "  ".join(f"{{:>{w}}}" for w in widths)
    return "\n".join(
        [fmt.format(*header), fmt.format(*("-" * w for w in widths))]
        + [fmt.format(*r) for r in rows]
    )


def report_markdown(plan: Plan, scenario_name: str, description: str, figures: list[str]) -> str:
    """The human-readable report: summary, stages, gaps, DP transient table, statistics."""
    status = "complete" if plan.complete else "INCOMPLETE"
    out = [
        f"# baseloc plan: {scenario_name}",
        "",
        description.strip(),
        "",
        f"- Coverage: **{status}**, {100 * plan.coverage:.1f} % of "
        f"{plan.path_length:.2f} m with **{len(plan.stages)} stops** (planner: {plan.planner}).",
        f"- Cost evaluations: {plan.statistics.get('cost_evaluations', 0)}; task cells: "
        f"{plan.statistics.get('cells', '?')}.",
        "",
    ]
    out += [f"![{f}]({f})" for f in figures]
    out += ["", "## Stages", "", markdown_table(SUMMARY_HEADER, summary_rows(plan)), ""]
    out += ["## Gaps", ""]
    if plan.gaps:
        out.append(
            markdown_table(
                ["t-interval m", "reason", "detail"],
                [[f"{g.t_start:.2f} - {g.t_end:.2f}", g.reason.label, g.detail] for g in plan.gaps],
            )
        )
    else:
        out.append("None: every cell of the path is covered by a continuous branch.")
    if plan.dp_table:
        out += [
            "",
            "## DP transient table (paper section 4.1)",
            "",
            "Per stage and input state s: the optimal decision d* (base), the accumulated "
            "value f, the stage return r (volume, m^3, minus the penalty when the segment "
            "start is missed, plus a tie-break smaller than one cell's volume that favours "
            "bases reaching further along t), the output state s~ and the back-pointer to the "
            "predecessor state (row of the previous stage).",
            "",
        ]
        rows = []
        for e in plan.dp_table:
            rows.append(
                [
                    str(e.stage),
                    f"{e.state:.2f}",
                    f"{e.segment_start:.2f}",
                    f"({e.decision.x:.2f}, {e.decision.y:.2f})",
                    f"{e.value:.3f}",
                    f"{e.stage_return:.3f}",
                    f"{e.output_state:.2f}",
                    "yes" if e.start_included else "no",
                    str(e.back_pointer),
                    str(e.n_evals),
                ]
            )
        out.append(
            markdown_table(
                ["stage", "s m", "start m", "d* m", "f", "r", "s~ m", "start in", "back", "evals"],
                rows,
            )
        )
    times = plan.statistics.get("wall_time_s", {})
    if times:
        out += [
            "",
            "## Time",
            "",
            markdown_table(["phase", "seconds"], [[k, f"{v:.3f}"] for k, v in times.items()]),
        ]
    return "\n".join(out) + "\n"
