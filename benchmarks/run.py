"""The baseloc benchmark suite: ``make bench`` (or ``python benchmarks/run.py``).

Writes ``benchmarks/results/results.json`` and ``results.md`` and refreshes the table in
``docs/performance.md``. Every timing is a median of repeated runs on one core
(``OMP_NUM_THREADS=1``, ``OPENBLAS_NUM_THREADS=1`` are set before numpy loads). Cases:

1. time per candidate-base evaluation as a search sees it: a walk of new bases 1 to 2 cm
   apart (``cases.base_walk``), seeded by the base before; fast evaluator vs the plain
   reference evaluator in the same process, their ratio and the peak memory of one
   evaluation: analytic_3r + primitives (1,000 cells x 4 branches x 10 boxes) and
   pinocchio UR5 in pose mode + coal meshes (1,000 cells x 8 branches x 10 boxes), plus
   the UR5 against a per-cell loop of plain Pinocchio calls; the same base evaluated
   again (seeded with its own solutions, a best case) as an extra row;
2. ``baseloc run`` on the paper scenario and on the two examples, end to end as a process
   (start-up included), and the paper scenario planned with the reference evaluator;
3. scaling: whole-plan time and peak memory over corridor paths of 25, 50, 100 and 200 m
   with the same clutter density, and the log-log slopes.

``--quick`` runs fewer repetitions, only the 25 and 50 m paths and no reference plan (a
smoke test).
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import functools
import itertools
import json
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))

TARGETS = {
    "analytic_ms": 5.0,
    "analytic_ratio": 100.0,
    "ur5_ms": 100.0,
    "ur5_ratio": 15.0,
    "paper_run_s": 3.0,
    "slope": 1.1,
}


EXAMPLES = ("examples/ur5_workbench_seam.yaml", "examples/panda_bench_seam.yaml")


def _median_time(fn: Any, repeat: int) -> float:
    """Median CPU time of ``repeat`` calls of ``fn``, seconds (the process's own time: the
    evaluation is single-threaded, so this is its time on one core, whatever else the
    machine runs)."""
    times = []
    for _ in range(repeat):
        t0 = time.process_time()
        fn()
        times.append(time.process_time() - t0)
    return statistics.median(times)


def _counts(cmap: Any) -> tuple[int, int]:
    return int(np.isfinite(cmap.q[..., 0]).sum()), int(cmap.free.sum())


def _peak_mb(fn: Any) -> float:
    """What tracemalloc sees allocated at the peak of one call of ``fn``, above what was
    allocated before it, MB."""
    import tracemalloc

    tracemalloc.start()
    try:
        before = tracemalloc.get_traced_memory()[0]
        tracemalloc.reset_peak()
        fn()
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    return (peak - before) / 2**20


def bench_evaluation(
    case_name: str, walk: int, repeat: int, ref_repeat: int, loop_repeat: int = 1
) -> dict[str, Any]:
    """Time the fast evaluator as a search uses it: at ``walk`` bases of ``base_walk``, each
    new (the evaluator's cache cannot answer) and seeded, for models that take seeds, by
    the solutions at the base before. Also: the same base ``repeat`` times (seeded with
    its own solutions, a best case), the reference evaluator and (UR5) the per-cell loop of
    Pinocchio calls at bases of the walk, and the peak memory of one evaluation."""
    from benchmarks import cases

    case = getattr(cases, case_name)()
    fast, ref, n = case.fast, case.reference, case.n_cells
    bases = cases.base_walk(case.base, walk + max(ref_repeat, loop_repeat) + 2)
    same_map = fast._evaluate(case.base, 0, n)  # a search's first evaluation, and seeds
    same_s = _median_time(lambda: fast._evaluate(case.base, 0, n), repeat)
    cpu, wall, counts = [], [], []
    for base in bases[:walk]:
        t0, c0 = time.perf_counter(), time.process_time()
        cmap = fast.evaluate(base, 0, n)
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - t0)
        counts.append(_counts(cmap))
    assert fast.n_evaluations == walk + repeat + 1, "a walk base was answered by the cache"
    peak = _peak_mb(lambda: fast.evaluate(bases[walk], 0, n))
    fast_s = statistics.median(cpu)
    rest = bases[walk + 1 :]
    ref_s = statistics.median(
        [_median_time(lambda b=b: ref.evaluate(b, 0, n), 1) for b in rest[:ref_repeat]]
    )
    valid, free = (int(statistics.median(c)) for c in zip(*counts, strict=True))
    same_valid, same_free = _counts(same_map)
    out = {
        "case": case.name,
        "cells": n,
        "branch_slots": case.branches,
        "obstacles": case.obstacles,
        "walk": {
            "evaluations": walk,
            "step_m": [0.01, 0.02],
            "within_m": 0.05,
            "cpu_ms": [1e3 * t for t in cpu],
        },
        "valid_solutions": valid,
        "free_solutions": free,
        "fast_ms": 1e3 * fast_s,
        "fast_wall_ms": 1e3 * statistics.median(wall),
        "reference_ms": 1e3 * ref_s,
        "reference_bases": ref_repeat,
        "ratio": ref_s / fast_s,
        "peak_memory_mb": peak,
        "same_base": {
            "valid_solutions": same_valid,
            "free_solutions": same_free,
            "fast_ms": 1e3 * same_s,
        },
    }
    loop = getattr(cases, case_name.replace("_case", "_pinocchio_loop"), None)
    if loop is not None:
        times = []
        for before, base in itertools.pairwise(rest[: loop_repeat + 1]):
            fast._evaluate(before, 0, n)  # the seeds the fast path would have
            times.append(_median_time(lambda b=base: loop(case, b), 1))
        loop_s = statistics.median(times)
        out["pinocchio_loop_ms"] = 1e3 * loop_s
        out["ratio_vs_pinocchio_loop"] = loop_s / fast_s
    return out


def bench_plan_run(scenario: str | None, repeat: int) -> dict[str, Any]:
    """``baseloc run [scenario] --quiet --out DIR`` as a process, ``repeat`` times: wall
    time and CPU time (the process's own, start-up and figures included), and what it
    planned. ``scenario`` ``None`` is the built-in paper scenario."""
    import resource

    exe = Path(sys.executable).with_name("baseloc")
    args = [] if scenario is None else [str(ROOT / scenario)]
    wall, cpu = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(repeat):
            used = resource.getrusage(resource.RUSAGE_CHILDREN)
            t0 = time.perf_counter()
            subprocess.run(
                [str(exe), "run", *args, "--quiet", "--out", f"{tmp}/run{i}"],
                check=True,
                capture_output=True,
            )
            wall.append(time.perf_counter() - t0)
            now = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpu.append(now.ru_utime + now.ru_stime - used.ru_utime - used.ru_stime)
        plan = json.loads(Path(f"{tmp}/run0/plan.json").read_text())
    phases = plan["statistics"].get("wall_time_s", {})
    return {
        "command": " ".join(
            ["baseloc run", *([scenario] if scenario else []), "--quiet --out DIR"]
        ),
        "scenario": plan["scenario"],
        "median_s": statistics.median(wall),
        "runs_s": wall,
        "median_cpu_s": statistics.median(cpu),
        "runs_cpu_s": cpu,
        "stops": len(plan["stages"]),
        "complete": plan["complete"],
        "verified": bool(plan.get("verification", {}).get("ok", False)),
        "cost_evaluations": plan["statistics"]["cost_evaluations"],
        "cells": plan["statistics"]["cells"],
        "phases_wall_s": phases,
    }


def paper_reference_plan() -> dict[str, Any]:
    """``reference_plan`` of the paper scenario."""
    from baseloc_core.scenario import load_builtin

    return reference_plan(load_builtin())


def corridor_reference_plan(length: float) -> dict[str, Any]:
    """``reference_plan`` of the scaling corridor of ``length`` metres."""
    from baseloc_core.config import parse_scenario
    from benchmarks.cases import corridor_scenario

    return reference_plan(parse_scenario(corridor_scenario(length), f"<corridor {length}>", ROOT))


def reference_plan(scenario: Any) -> dict[str, Any]:
    """A scenario planned in this process twice: with its fast evaluator and with the
    plain ``ReferenceCapabilityEvaluator`` computing every capability map (behind the
    same map cache, so both compute the same maps and the ratio is that of the
    evaluators). CPU times of ``Run.plan`` without the motion check (which uses no
    capability map), and whether both plans are the same."""
    from baseloc_core.capability import ReferenceCapabilityEvaluator
    from baseloc_core.scenario import Run

    out: dict[str, Any] = {}
    plans = {}
    no_motion = scenario.capability.model_copy(update={"motion_check": False})
    scenario = scenario.model_copy(update={"capability": no_motion})
    for kind in ("fast", "reference"):
        run = Run.build(scenario)
        if kind == "reference":  # the reference's loops on the same evaluator's set-up
            ev = run.evaluator
            ev._evaluate = functools.partial(  # type: ignore[method-assign]
                ReferenceCapabilityEvaluator.evaluate, ev
            )
        c0 = time.process_time()
        plan = run.plan()
        out[f"{kind}_cpu_s"] = time.process_time() - c0
        out[f"{kind}_maps"] = run.evaluator.n_evaluations
        plans[kind] = [(s.base.as_tuple(), s.t_start, s.t_end) for s in plan.stages]
    out["ratio"] = out["reference_cpu_s"] / out["fast_cpu_s"]
    out["same_plan"] = plans["fast"] == plans["reference"]
    return out


def scaling_worker(length: float, memory: bool) -> dict[str, Any]:
    """Plan one corridor (run in its own process so peak memory is its own)."""
    import resource
    import tracemalloc

    from baseloc_core.config import parse_scenario
    from baseloc_core.scenario import Run
    from benchmarks.cases import corridor_scenario

    scenario = parse_scenario(corridor_scenario(length), f"<corridor {length}>", ROOT)
    if memory:
        tracemalloc.start()
    t0, c0 = time.perf_counter(), time.process_time()
    run = Run.build(scenario)
    if memory:
        tracemalloc.reset_peak()  # the planning's own peak, not the set-up's
    plan = run.plan()
    elapsed, cpu = time.perf_counter() - t0, time.process_time() - c0
    peak = tracemalloc.get_traced_memory()[1] if memory else 0
    return {
        "length_m": length,
        "plan_s": elapsed,
        "plan_cpu_s": cpu,
        "peak_python_mb": peak / 2**20,
        "max_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "stops": len(plan.stages),
        "complete": plan.complete,
        "cells": len(run.cells),
        "cost_evaluations": plan.statistics["cost_evaluations"],
    }


def _worker(length: float, memory: bool) -> dict[str, Any]:
    proc = subprocess.run(
        [sys.executable, __file__, "--scaling-worker", str(length)]
        + (["--memory"] if memory else []),
        check=True,
        capture_output=True,
        text=True,
    )
    result: dict[str, Any] = json.loads(proc.stdout.strip().splitlines()[-1])
    return result


def bench_scaling(lengths: list[float], repeat: int) -> dict[str, Any]:
    # Repeats run in rounds over all lengths (not all repeats of one length in a row), so
    # a slow drift of the machine (other load, clock scaling) touches every length alike
    # instead of bending the slope.
    timings: dict[float, list[dict[str, Any]]] = {length: [] for length in lengths}
    for _ in range(repeat):
        for length in lengths:
            timings[length].append(_worker(length, memory=False))
    rows = []
    for length in lengths:
        timed = timings[length]
        mem = _worker(length, memory=True)
        row = dict(timed[0])
        row["plan_s"] = statistics.median(r["plan_s"] for r in timed)
        row["plan_cpu_s"] = statistics.median(r["plan_cpu_s"] for r in timed)
        row["peak_python_mb"] = mem["peak_python_mb"]
        rows.append(row)
    x = np.log([r["length_m"] for r in rows])
    slope_t = float(np.polyfit(x, np.log([r["plan_cpu_s"] for r in rows]), 1)[0])
    slope_wall = float(np.polyfit(x, np.log([r["plan_s"] for r in rows]), 1)[0])
    slope_m = float(np.polyfit(x, np.log([r["peak_python_mb"] for r in rows]), 1)[0])
    return {
        "rows": rows,
        "time_slope": slope_t,
        "wall_time_slope": slope_wall,
        "memory_slope": slope_m,
    }


def markdown(results: dict[str, Any]) -> str:
    ev = results["evaluation"]
    lines = [
        f"Measured {results['date']} on {results['machine']} (one thread), "
        f"`python benchmarks/run.py`{' --quick' if results['quick'] else ''}.",
        "",
        "| case | bases | cells | solutions (valid / free) | obstacles | fast (ms) "
        "| reference (ms) | ratio | peak memory (MB) | target |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for key, tgt in (("analytic", "≤ 5 ms, ≥ 100x"), ("ur5", "≤ 100 ms, ≥ 15x")):
        if key not in ev:
            continue
        e, same = ev[key], ev[key]["same_base"]
        walk = f"walk of {e['walk']['evaluations']}, 1–2 cm steps"
        lines.append(
            f"| {e['case']} | {walk} | {e['cells']} "
            f"| {e['valid_solutions']} / {e['free_solutions']} | {e['obstacles']} "
            f"| **{e['fast_ms']:.2f}** | {e['reference_ms']:.1f} | {e['ratio']:.0f}x "
            f"| {e['peak_memory_mb']:.1f} | {tgt} |"
        )
        if "pinocchio_loop_ms" in e:
            lines.append(
                f"| ... vs a per-cell loop of Pinocchio calls | walk | | | | {e['fast_ms']:.2f} "
                f"| {e['pinocchio_loop_ms']:.1f} | {e['ratio_vs_pinocchio_loop']:.0f}x | "
                f"| ≥ 15x |"
            )
        lines.append(
            f"| ... the same base again (seeded with its own solutions: a best case) "
            f"| same base | | {same['valid_solutions']} / {same['free_solutions']} | "
            f"| {same['fast_ms']:.2f} | | | | |"
        )
    lines += [
        "",
        "Fast and reference times are CPU time of the process per evaluation (single "
        "threaded, so time on one core), medians over the bases; each base of the walk is "
        "new, so the evaluator's cache cannot answer and the UR5's seeds are the solutions "
        "at the base before, as in a search. The reference and the Pinocchio loop run at "
        f"{results['evaluation'].get('ur5', {}).get('reference_bases', 3)} bases of the same "
        "walk (medians; they take seconds each). The Pinocchio loop follows the fast path's "
        "rule cell by cell (continue the seeds; multi-start only where no seed was given or "
        "a path neighbour holds more solutions), so the ratio measures batching, not a "
        "different search. Solutions are medians over the walk. Peak memory: what "
        "tracemalloc sees allocated during one evaluation at a new base.",
    ]
    runs = results.get("example_runs", [])
    if runs:
        lines += [
            "",
            "| `baseloc run` | cells | stops | complete, verified | cost evaluations "
            "| CPU time (s) | wall time (s) |",
            "|---|---|---|---|---|---|---|",
        ]
        for r in runs:
            lines.append(
                f"| {r['scenario']} | {r['cells']} | {r['stops']} "
                f"| {'yes' if r['complete'] else 'no'}, {'yes' if r['verified'] else 'no'} "
                f"| {r['cost_evaluations']} | {r['median_cpu_s']:.1f} | {r['median_s']:.1f} |"
            )
        lines += [
            "",
            f"Each a process (start-up, motion check, verification and figures included), "
            f"median of {len(runs[0]['runs_s'])}; CPU time is the process's own.",
        ]
    ref = results.get("paper_reference")
    if ref:
        lines += [
            "",
            f"Paper scenario planned with the plain `ReferenceCapabilityEvaluator` computing "
            f"every capability map (same maps: {ref['reference_maps']}, same plan: "
            f"{'yes' if ref['same_plan'] else 'no'}): **{ref['reference_cpu_s']:.1f} s** "
            f"against {ref['fast_cpu_s']:.2f} s with the fast evaluator, "
            f"**{ref['ratio']:.0f}x** (CPU time of `Run.plan` in one process, motion check "
            f"off; the DP and searches around the maps count in both).",
        ]
    cref = results.get("scaling_reference")
    if cref:
        lines += [
            "",
            f"The {cref['length_m']:g} m scaling corridor planned the same way with the "
            f"reference evaluator (same maps: {cref['reference_maps']}, same plan: "
            f"{'yes' if cref['same_plan'] else 'no'}): **{cref['reference_cpu_s']:.1f} s** "
            f"against {cref['fast_cpu_s']:.2f} s, **{cref['ratio']:.0f}x** (measured on the "
            f"shortest corridor only: the reference takes tens of seconds per 25 m).",
        ]
    run = results["paper_run"]
    lines += [
        "",
        f"`baseloc run` (paper scenario, process start-up and figures included): "
        f"**{run['median_s']:.2f} s** median of {len(run['runs_s'])} (target ≤ 3 s; CPU "
        f"time {run['median_cpu_s']:.2f} s); {run['stops']} stops, complete: "
        f"{run['complete']}.",
        "",
        "| path length (m) | cells | stops | cost evaluations | plan CPU time (s) "
        "| plan wall time (s) | peak memory while planning (MB) |",
        "|---|---|---|---|---|---|---|",
    ]
    sc = results["scaling"]
    for r in sc["rows"]:
        lines.append(
            f"| {r['length_m']:g} | {r['cells']} | {r['stops']} | {r['cost_evaluations']} "
            f"| {r['plan_cpu_s']:.2f} | {r['plan_s']:.2f} | {r['peak_python_mb']:.1f} |"
        )
    lines += [
        "",
        f"Log-log slope of plan CPU time over path length: **{sc['time_slope']:.3f}** "
        f"(wall time: {sc['wall_time_slope']:.3f}); of peak memory: "
        f"**{sc['memory_slope']:.3f}** (target ≤ 1.1 both). Times are medians of "
        f"{results['scaling_repeats']} runs, each in a fresh process, the repeats in rounds over "
        "the lengths; CPU time is the "
        f"process's own (the planner is single-threaded), which other load on the machine "
        f"disturbs less than wall time. Peak memory is what "
        f"tracemalloc sees allocated by Python and numpy during the planning, on top of the "
        f"set-up.",
    ]
    return "\n".join(lines) + "\n"


def update_docs(table: str) -> None:
    doc = ROOT / "docs" / "performance.md"
    if not doc.exists():
        return
    text = doc.read_text()
    start, end = "<!-- bench:start -->", "<!-- bench:end -->"
    if start in text and end in text:
        head, rest = text.split(start, 1)
        _, tail = rest.split(end, 1)
        doc.write_text(f"{head}{start}\n{table}{end}{tail}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repetitions, short paths")
    parser.add_argument("--out", default=str(HERE / "results"), help="results folder")
    parser.add_argument("--no-docs", action="store_true", help="do not touch docs/")
    parser.add_argument("--scaling-worker", type=float, help=argparse.SUPPRESS)
    parser.add_argument("--memory", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.scaling_worker is not None:
        print(json.dumps(scaling_worker(args.scaling_worker, args.memory)))
        return 0
    quick = args.quick
    results: dict[str, Any] = {
        "date": time.strftime("%Y-%m-%d"),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, Python "
        f"{platform.python_version()}",
        "quick": quick,
        "targets": TARGETS,
    }
    print("evaluation: analytic_3r + primitives", file=sys.stderr)
    results["evaluation"] = {
        "analytic": bench_evaluation(
            "analytic_case", walk=9 if quick else 31, repeat=5 if quick else 31, ref_repeat=3
        )
    }
    from benchmarks import cases

    if hasattr(cases, "ur5_case"):
        print("evaluation: pinocchio UR5 + coal", file=sys.stderr)
        results["evaluation"]["ur5"] = bench_evaluation(
            "ur5_case",
            walk=5 if quick else 31,
            repeat=3 if quick else 11,
            ref_repeat=1 if quick else 3,
            loop_repeat=1 if quick else 3,
        )
    print("baseloc run: paper scenario", file=sys.stderr)
    results["paper_run"] = bench_plan_run(None, 2 if quick else 5)
    results["example_runs"] = []
    for example in EXAMPLES:
        print(f"baseloc run: {example}", file=sys.stderr)
        results["example_runs"].append(bench_plan_run(example, 1 if quick else 3))
    if not quick:
        print("paper scenario planned with the reference evaluator", file=sys.stderr)
        results["paper_reference"] = paper_reference_plan()
        print("25 m corridor planned with the reference evaluator", file=sys.stderr)
        results["scaling_reference"] = {"length_m": 25.0, **corridor_reference_plan(25.0)}
    lengths = [25.0, 50.0] if quick else [25.0, 50.0, 100.0, 200.0]
    print(f"scaling over {lengths} m", file=sys.stderr)
    results["scaling_repeats"] = 1 if quick else 5
    results["scaling"] = bench_scaling(lengths, results["scaling_repeats"])
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(results, indent=1) + "\n")
    table = markdown(results)
    (out / "results.md").write_text(table)
    if not args.no_docs and not quick:
        update_docs(table)
    print(table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
