"""The baseloc benchmark suite: ``make bench`` (or ``python benchmarks/run.py``).

Writes ``benchmarks/results/results.json`` and ``results.md`` and refreshes the table in
``docs/performance.md``. Every timing is the median of repeated runs on one core
(``OMP_NUM_THREADS=1``, ``OPENBLAS_NUM_THREADS=1`` are set before numpy loads). Cases:

1. time per candidate-base evaluation, fast evaluator vs the plain reference evaluator in
   the same process, and their ratio: analytic_3r + primitives (1,000 cells x 4 branches x
   10 boxes) and pinocchio UR5 in pose mode + coal meshes (1,000 cells x 8 branches x 10
   boxes), plus the UR5 against a per-cell loop of plain Pinocchio calls;
2. ``baseloc run`` on the paper scenario, end to end as a process (start-up included);
3. scaling: whole-plan time and peak memory over corridor paths of 25, 50, 100 and 200 m
   with the same clutter density, and the log-log slopes.

``--quick`` runs fewer repetitions and only the 25 and 50 m paths (a smoke test).
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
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


def _median_time(fn: Any, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def bench_evaluation(case_name: str, repeat: int, ref_repeat: int) -> dict[str, Any]:
    from benchmarks import cases

    case = getattr(cases, case_name)()
    fast, ref, base = case.fast, case.reference, case.base
    n = case.n_cells
    cmap = fast._evaluate(base, 0, n)  # warm up, and the numbers of the scene
    fast_s = _median_time(lambda: fast._evaluate(base, 0, n), repeat)
    ref_s = _median_time(lambda: ref.evaluate(base, 0, n), ref_repeat)
    valid = int(np.isfinite(cmap.q[..., 0]).sum())
    out = {
        "case": case.name,
        "cells": n,
        "branch_slots": case.branches,
        "valid_solutions": valid,
        "free_solutions": int(cmap.free.sum()),
        "obstacles": case.obstacles,
        "fast_ms": 1e3 * fast_s,
        "reference_ms": 1e3 * ref_s,
        "ratio": ref_s / fast_s,
    }
    loop = getattr(cases, case_name.replace("_case", "_pinocchio_loop"), None)
    if loop is not None:
        loop_s = _median_time(lambda: loop(case), max(1, ref_repeat))
        out["pinocchio_loop_ms"] = 1e3 * loop_s
        out["ratio_vs_pinocchio_loop"] = loop_s / fast_s
    return out


def bench_paper_run(repeat: int) -> dict[str, Any]:
    exe = Path(sys.executable).with_name("baseloc")
    times = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(repeat):
            t0 = time.perf_counter()
            subprocess.run(
                [str(exe), "run", "--quiet", "--out", f"{tmp}/run{i}"],
                check=True,
                capture_output=True,
            )
            times.append(time.perf_counter() - t0)
        plan = json.loads(Path(f"{tmp}/run0/plan.json").read_text())
    return {
        "command": "baseloc run --quiet --out DIR (figures included)",
        "median_s": statistics.median(times),
        "runs_s": times,
        "stops": len(plan["stages"]),
        "complete": plan["complete"],
    }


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
        "| case | cells | solutions (valid / free) | obstacles | fast (ms) | reference (ms) "
        "| ratio | target |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for key, tgt in (("analytic", "≤ 5 ms, ≥ 100x"), ("ur5", "≤ 100 ms, ≥ 15x")):
        if key not in ev:
            continue
        e = ev[key]
        lines.append(
            f"| {e['case']} | {e['cells']} | {e['valid_solutions']} / {e['free_solutions']} "
            f"| {e['obstacles']} | {e['fast_ms']:.2f} | {e['reference_ms']:.1f} "
            f"| {e['ratio']:.0f}x | {tgt} |"
        )
        if "pinocchio_loop_ms" in e:
            lines.append(
                f"| ... vs a per-cell loop of Pinocchio calls | | | | {e['fast_ms']:.2f} "
                f"| {e['pinocchio_loop_ms']:.1f} | {e['ratio_vs_pinocchio_loop']:.0f}x "
                f"| ≥ 15x |"
            )
    run = results["paper_run"]
    lines += [
        "",
        f"`baseloc run` (paper scenario, process start-up and figures included): "
        f"**{run['median_s']:.2f} s** median of {len(run['runs_s'])} (target ≤ 3 s); "
        f"{run['stops']} stops, complete: {run['complete']}.",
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
        "analytic": bench_evaluation("analytic_case", 5 if quick else 31, 1 if quick else 3)
    }
    from benchmarks import cases

    if hasattr(cases, "ur5_case"):
        print("evaluation: pinocchio UR5 + coal", file=sys.stderr)
        results["evaluation"]["ur5"] = bench_evaluation("ur5_case", 3 if quick else 11, 1)
    print("baseloc run: paper scenario", file=sys.stderr)
    results["paper_run"] = bench_paper_run(2 if quick else 5)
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
