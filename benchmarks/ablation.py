"""Which obstacles of the paper scenario change its plan? Plan it with each one removed.

    python benchmarks/ablation.py            # prints the table and refreshes docs/paper_scenario.md

Each row plans the built-in scenario without one obstacle (same seed, same settings) and
compares the plan with the full one: number of stops, which stage bases moved (by more
than 1 cm), coverage. The table goes between ``<!-- ablation:start -->`` and
``<!-- ablation:end -->`` in docs/paper_scenario.md.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "paper_scenario.md"


def _plan(scenario):  # type: ignore[no-untyped-def]
    from baseloc_core.scenario import Run

    return Run.build(scenario).plan()


def _describe(plan, full) -> tuple[str, str]:  # type: ignore[no-untyped-def]
    moved = []
    for a, b in zip(full.stages, plan.stages, strict=False):
        if abs(a.base.x - b.base.x) > 0.01 or abs(a.base.y - b.base.y) > 0.01:
            moved.append(str(b.index))
    if len(plan.stages) != len(full.stages):
        change = f"**{len(plan.stages)} stops** instead of {len(full.stages)}"
    elif moved:
        change = f"same stops; base of stage {', '.join(moved)} moves"
    else:
        change = "identical plan"
    bases = "; ".join(f"({s.base.x:.2f}, {s.base.y:.2f})" for s in plan.stages)
    return change, bases


def table() -> str:
    from baseloc_core.scenario import load_builtin

    sc = load_builtin()
    full = _plan(sc)
    rows = [
        "| removed | stops | complete | effect on the plan | stage bases (x, y) m |",
        "|---|---|---|---|---|",
        f"| nothing (the built-in scenario) | {len(full.stages)} | {full.complete} | — | "
        + "; ".join(f"({s.base.x:.2f}, {s.base.y:.2f})" for s in full.stages)
        + " |",
    ]
    obstacles = sc.environment.obstacles
    variants = [(ob.name, [o for o in obstacles if o is not ob]) for ob in obstacles]
    variants.append(("all obstacles", []))
    for name, kept in variants:
        env = sc.environment.model_copy(update={"obstacles": kept})
        plan = _plan(sc.model_copy(update={"environment": env}))
        change, bases = _describe(plan, full)
        rows.append(f"| {name} | {len(plan.stages)} | {plan.complete} | {change} | {bases} |")
        print(f"  without {name}: {change}", file=sys.stderr)
    return "\n".join(rows) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--no-docs", action="store_true", help="print only")
    args = parser.parse_args()
    text = table()
    print(text)
    if not args.no_docs:
        doc = DOC.read_text(encoding="utf-8")
        start, end = "<!-- ablation:start -->", "<!-- ablation:end -->"
        if start in doc and end in doc:
            head, rest = doc.split(start, 1)
            _, tail = rest.split(end, 1)
            DOC.write_text(f"{head}{start}\n{text}{end}{tail}", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
