"""Figures of a plan: top view (like the paper's Fig. 4), coverage along t, joint paths."""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.patches import Circle, Polygon

from baseloc_core.environment import (
    BoxObstacle,
    CapsuleObstacle,
    CylinderObstacle,
    Environment,
    Footprint,
    MeshObstacle,
    PointCloudObstacle,
    SphereObstacle,
)
from baseloc_core.types import FloatArray, Plan, TaskPath

_GAP_COLOURS = {
    "out_of_reach": "#d62728",
    "collision": "#9467bd",
    "branch_break": "#ff7f0e",
    "base_infeasible": "#8c564b",
    "search_missed": "#7f7f7f",
}


def _save(fig: Any, out: Path, **kwargs: Any) -> None:
    """Save a figure through a temporary file and a rename, so an interrupted run never
    leaves a truncated PNG where a good one was."""
    tmp = out.with_name(f".{out.stem}.tmp{out.suffix}")
    fig.savefig(tmp, **kwargs)
    os.replace(tmp, out)


def _stage_colours(n: int) -> list[tuple[float, float, float, float]]:
    cmap = plt.get_cmap("tab10" if n <= 10 else "tab20")
    return [cmap(i % cmap.N) for i in range(max(n, 1))]


def _box_outline(box: BoxObstacle) -> FloatArray:
    """Top-view outline (convex hull of the projected corners) of an oriented box."""
    t = box.transform()
    half = np.asarray(box.size) / 2
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    pts = (corners * half) @ t[:3, :3].T + t[:3, 3]
    return _hull(pts[:, :2])


def _hull(pts: FloatArray) -> FloatArray:
    """Convex hull of 2-D points (monotone chain), counter-clockwise."""
    p = sorted(map(tuple, np.round(pts, 12)))
    if len(p) <= 2:
        return np.array(p)

    def cross(o: tuple[float, ...], a: tuple[float, ...], b: tuple[float, ...]) -> float:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list[tuple[float, ...]] = []
    for q in p:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], q) <= 0:
            lower.pop()
        lower.append(q)
    upper: list[tuple[float, ...]] = []
    for q in reversed(p):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], q) <= 0:
            upper.pop()
        upper.append(q)
    return np.array(lower[:-1] + upper[:-1])


def _draw_environment(ax: Axes, env: Environment) -> None:
    for i, ob in enumerate(env.obstacles):
        style = {"facecolor": "0.55", "edgecolor": "0.2", "alpha": 0.6, "zorder": 1}
        label_at: FloatArray | None = None
        top: float | None = None
        if isinstance(ob, BoxObstacle):
            outline = _box_outline(ob)
            ax.add_patch(Polygon(outline, closed=True, **style))
            label_at = outline.mean(axis=0)
            top = ob.center[2] + ob.size[2] / 2
        elif isinstance(ob, CylinderObstacle):
            ax.add_patch(Circle(ob.center[:2], ob.radius, **style))
            label_at = np.asarray(ob.center[:2])
            top = ob.center[2] + ob.length / 2
        elif isinstance(ob, SphereObstacle):
            ax.add_patch(Circle(ob.center[:2], ob.radius, **style))
            label_at = np.asarray(ob.center[:2])
            top = ob.center[2] + ob.radius
        elif isinstance(ob, CapsuleObstacle):
            a, b = np.asarray(ob.a), np.asarray(ob.b)
            ax.plot([a[0], b[0]], [a[1], b[1]], color="0.4", lw=2, solid_capstyle="round", zorder=1)
            label_at = (a[:2] + b[:2]) / 2
        elif isinstance(ob, MeshObstacle | PointCloudObstacle):
            ax.plot(*ob.position[:2], marker="s", color="0.3", zorder=1)
            label_at = np.asarray(ob.position[:2])
        if label_at is not None:
            name = env.obstacle_label(i)
            text = name if top is None else f"{name}\nz<={top:.2f}"
            ax.annotate(
                text,
                (float(label_at[0]), float(label_at[1])),
                ha="center",
                va="center",
                fontsize=6,
                color="0.1",
                zorder=2,
            )
    if env.floor_region is not None:
        ax.add_patch(
            Polygon(
                env.floor_region.polygon,
                closed=True,
                fill=False,
                linestyle=":",
                edgecolor="0.4",
                lw=1,
                zorder=0,
            )
        )


def plot_plan(
    plan: Plan,
    path: TaskPath,
    env: Environment,
    footprint: Footprint,
    reach_m: float,
    title: str,
    out: Path,
) -> None:
    """Top view: obstacles, the path coloured by stage, bases with footprints and reach."""
    fig, ax = plt.subplots(figsize=(8, 7), dpi=110)
    _draw_environment(ax, env)
    colours = _stage_colours(len(plan.stages))
    pts = path.points
    ax.plot(
        pts[:, 0],
        pts[:, 1],
        color="0.75",
        lw=5,
        zorder=2,
        solid_capstyle="round",
        label="task path",
    )
    for g in plan.gaps:
        t = np.linspace(g.t_start, g.t_end, 40)
        p = path.point_at(t)
        ax.plot(
            p[:, 0],
            p[:, 1],
            color=_GAP_COLOURS.get(g.reason.label, "r"),
            lw=4,
            zorder=4,
            label=f"gap: {g.reason.label}",
        )
    for s, c in zip(plan.stages, colours, strict=False):
        t = np.linspace(s.t_start, s.t_end, max(2, int((s.t_end - s.t_start) * 20)))
        p = path.point_at(t)
        ax.plot(p[:, 0], p[:, 1], color=c, lw=2.2, zorder=3)
        b = s.base
        ax.add_patch(Circle((b.x, b.y), reach_m, fill=False, ls="--", lw=0.8, color=c, zorder=2))
        cy, sy = math.cos(b.yaw), math.sin(b.yaw)
        hl, hw = footprint.length_m / 2, footprint.width_m / 2
        corners = np.array([[hl, hw], [-hl, hw], [-hl, -hw], [hl, -hw]])
        rot = np.array([[cy, -sy], [sy, cy]])
        ax.add_patch(
            Polygon(
                corners @ rot.T + [b.x, b.y],
                closed=True,
                facecolor=c,
                edgecolor="k",
                lw=0.8,
                zorder=5,
            )
        )
        ax.annotate(
            str(s.index),
            (b.x, b.y),
            ha="center",
            va="center",
            fontsize=8,
            color="white",
            weight="bold",
            zorder=6,
        )
    handles, labels = ax.get_legend_handles_labels()
    unique = dict(zip(labels, handles, strict=True))
    ax.legend(unique.values(), unique.keys(), loc="best", fontsize=7)
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    status = "complete" if plan.complete else f"{100 * plan.coverage:.0f} % covered"
    ax.set_title(f"{title}: {len(plan.stages)} stops, {status}", fontsize=10)
    ax.grid(True, lw=0.3, alpha=0.5)
    fig.tight_layout()
    _save(fig, out, bbox_inches="tight", pad_inches=0.1)  # equal aspect leaves blank bands
    plt.close(fig)


def plot_coverage(plan: Plan, title: str, out: Path) -> None:
    """Stage intervals along the arc length t, gaps marked with their reasons."""
    n = len(plan.stages)
    fig, ax = plt.subplots(figsize=(8, 1.2 + 0.35 * max(n, 1)), dpi=110)
    colours = _stage_colours(n)
    for s, c in zip(plan.stages, colours, strict=False):
        ax.barh(s.index, s.t_end - s.t_start, left=s.t_start, color=c, edgecolor="k", lw=0.6)
        ax.annotate(
            f"{s.t_start:.1f}-{s.t_end:.1f}",
            (s.t_start + (s.t_end - s.t_start) / 2, s.index),
            ha="center",
            va="center",
            fontsize=7,
        )
    for g in plan.gaps:
        ax.axvspan(
            g.t_start,
            g.t_end,
            color=_GAP_COLOURS.get(g.reason.label, "r"),
            alpha=0.3,
            label=f"gap: {g.reason.label}",
        )
    ax.set_xlim(0, plan.path_length)
    ax.set_ylim(0.4, max(n, 1) + 0.6)
    ax.invert_yaxis()
    ax.set_yticks(range(1, n + 1))
    ax.set_xlabel("arc length t (m)")
    ax.set_ylabel("stage")
    if plan.gaps:
        handles, labels = ax.get_legend_handles_labels()
        unique = dict(zip(labels, handles, strict=True))
        ax.legend(unique.values(), unique.keys(), fontsize=7, loc="upper right")
    ax.set_title(
        f"{title}: coverage {100 * plan.coverage:.1f} % of {plan.path_length:.1f} m", fontsize=10
    )
    ax.grid(True, axis="x", lw=0.3)
    fig.tight_layout()
    _save(fig, out)
    plt.close(fig)


def plot_joints(plan: Plan, t_ref: FloatArray, title: str, out: Path) -> None:
    """Joint angles along t for every stage: the dense motion of the motion check as lines
    (what the arm executes), the cell points the planner checked as dots."""
    dof = plan.stages[0].joint_path.shape[1] if plan.stages else 1
    fig, axes = plt.subplots(
        dof, 1, figsize=(8, 1.3 * dof + 0.8), dpi=110, sharex=True, squeeze=False
    )
    colours = _stage_colours(len(plan.stages))
    for s, c in zip(plan.stages, colours, strict=False):
        t = t_ref[s.cells]
        for j in range(dof):
            if s.motion_t is not None and s.motion_q is not None:
                axes[j, 0].plot(s.motion_t, s.motion_q[:, j], color=c, lw=1.2)
                axes[j, 0].plot(t, s.joint_path[:, j], ".", color=c, ms=2.5)
            else:
                axes[j, 0].plot(t, s.joint_path[:, j], color=c, lw=1.4)
    for j in range(dof):
        axes[j, 0].ticklabel_format(axis="y", useOffset=False)  # a still joint stays readable
        lo, hi = axes[j, 0].get_ylim()
        if hi - lo < 0.1:  # near-constant joint: show at least 0.1 rad around it
            mid = 0.5 * (lo + hi)
            axes[j, 0].set_ylim(mid - 0.05, mid + 0.05)
        axes[j, 0].set_ylabel(f"q{j + 1} (rad)", fontsize=8)
        axes[j, 0].grid(True, lw=0.3)
    axes[-1, 0].set_xlabel("arc length t (m)")
    axes[0, 0].set_title(f"{title}: joint path per stage", fontsize=10)
    fig.tight_layout()
    _save(fig, out)
    plt.close(fig)
