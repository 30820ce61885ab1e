"""The ``baseloc`` command line."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path

from baseloc_core import __version__
from baseloc_core.errors import (
    EXIT_BAD_INPUT,
    EXIT_INCOMPLETE,
    EXIT_INTERNAL,
    EXIT_OK,
    BaselocError,
    ConfigError,
    InternalError,
)

EXIT_CODES = f"""exit codes:
  {EXIT_OK}  success (run: the plan covers the whole path)
  {EXIT_INTERNAL}  internal error (a bug; please report it with the traceback)
  {EXIT_BAD_INPUT}  bad input: a missing or invalid file, field, plugin or argument
  {EXIT_INCOMPLETE}  run: a plan was written but it leaves gaps (see report.md)"""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        self.print_usage(sys.stderr)
        self.exit(EXIT_BAD_INPUT, f"baseloc: error: {message}. See '{self.prog} --help'.\n")


def _say(quiet: bool) -> Callable[[str], None]:
    start = time.perf_counter()

    def progress(msg: str) -> None:
        if not quiet:
            print(f"[{time.perf_counter() - start:6.2f} s] {msg}", file=sys.stderr, flush=True)

    return progress


def _output_folder(out_dir: Path, option: str) -> None:
    """Create ``out_dir`` (before any work is done) or say clearly why it cannot be."""
    if out_dir.exists() and not out_dir.is_dir():
        raise ConfigError(f"{option}: '{out_dir}' exists and is not a folder; give a folder path.")
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ConfigError(
            f"{option}: cannot create the output folder '{out_dir}': "
            f"{err.strerror or err}; give a folder you can write to."
        ) from err
    if not os.access(out_dir, os.W_OK):
        raise ConfigError(
            f"{option}: the output folder '{out_dir}' is not writable; give another --out."
        )


def _write_file(path_text: str, text: str, option: str) -> None:
    """Write a user-named output file through a temporary file and a rename."""
    from baseloc_core.results import write_atomic

    path = Path(path_text)
    if path.is_dir():
        raise ConfigError(f"{option}: '{path}' is a folder; give a file name.")
    if not path.parent.is_dir():
        raise ConfigError(
            f"{option}: the folder '{path.parent}' of '{path}' does not exist; create it "
            f"or give another path."
        )
    try:
        write_atomic(path, text)
    except OSError as err:
        raise ConfigError(f"{option}: cannot write '{path}': {err.strerror or err}.") from err


def _load(file: str | None):  # type: ignore[no-untyped-def]
    from baseloc_core.config import load_scenario
    from baseloc_core.scenario import load_builtin

    return load_builtin() if file is None else load_scenario(file)


def cmd_run(args: argparse.Namespace) -> int:
    from baseloc_core.results import (
        SUMMARY_HEADER,
        plan_to_dict,
        report_markdown,
        summary_rows,
        text_table,
        write_atomic,
        write_plan_json,
    )
    from baseloc_core.scenario import Run

    progress = _say(args.quiet)
    scenario = _load(args.file)
    out_dir = Path(args.out) if args.out else (scenario.output.dir or Path("out") / scenario.name)
    _output_folder(out_dir, "--out" if args.out else "output.dir")
    progress(f"scenario '{scenario.name}': building robot, collision world and task cells")
    t0 = time.perf_counter()
    run = Run.build(scenario)
    setup_s = time.perf_counter() - t0
    progress(f"{len(run.cells)} task cells over {run.cells.path_length:.2f} m; planning")
    plan = run.plan(progress)
    plan.statistics.setdefault("wall_time_s", {})["setup"] = setup_s
    t0 = time.perf_counter()
    verification = run.verify(plan)
    plan.statistics["wall_time_s"]["verification"] = time.perf_counter() - t0
    document = plan_to_dict(plan, scenario.name, scenario.model_dump(mode="json"), run.cells)
    document["verification"] = verification
    figures: list[str] = []
    if scenario.output.figures and not args.no_figures:
        from baseloc_core.plotting import plot_coverage, plot_joints, plot_plan

        progress("drawing figures")
        t0 = time.perf_counter()
        plot_plan(
            plan,
            run.path,
            scenario.environment,
            scenario.robot.footprint,
            run.solver.reach_h,
            scenario.name,
            out_dir / "plan.png",
        )
        plot_coverage(plan, scenario.name, out_dir / "coverage.png")
        figures = ["plan.png", "coverage.png"]
        if plan.stages:
            plot_joints(plan, run.cells.t_ref, scenario.name, out_dir / "joints.png")
            figures.append("joints.png")
        plan.statistics["wall_time_s"]["figures"] = time.perf_counter() - t0
    write_plan_json(out_dir / "plan.json", document)
    write_atomic(
        out_dir / "report.md", report_markdown(plan, scenario.name, scenario.description, figures)
    )
    print(text_table(SUMMARY_HEADER, summary_rows(plan)))
    status = "complete" if plan.complete else "INCOMPLETE"
    print(
        f"\n{scenario.name}: {status}, {100 * plan.coverage:.1f} % of "
        f"{plan.path_length:.2f} m in {len(plan.stages)} stops; verified: "
        f"{'yes' if verification['ok'] else 'NO'}; "
        f"{plan.statistics.get('cost_evaluations', 0)} cost evaluations."
    )
    for g in plan.gaps:
        print(f"  gap {g.t_start:.2f}-{g.t_end:.2f} m: {g.reason.label}: {g.detail}")
    print(f"wrote {out_dir}/plan.json, report.md" + (", " + ", ".join(figures) if figures else ""))
    if not verification["ok"]:
        raise InternalError(
            "the plan failed its own verification (see 'verification' in plan.json); "
            "this is a bug, please report it with the scenario file"
        )
    return EXIT_OK if plan.complete else EXIT_INCOMPLETE


def cmd_validate(args: argparse.Namespace) -> int:
    from baseloc_core.config import load_scenario
    from baseloc_core.scenario import Run

    scenario = load_scenario(args.file)
    cells = ""
    if not args.shape_only:
        run = Run.build(scenario)  # plugins set up, files read, collision world prepared
        cells = f"; {len(run.cells)} task cells over {run.cells.path_length:.2f} m"
    print(
        f"{args.file}: valid scenario '{scenario.name}' (robot {scenario.robot.plugin}, "
        f"collision {scenario.collision.plugin}, encoder {scenario.encoder.plugin}, "
        f"optimizer {scenario.optimizer.plugin}, planner {scenario.planner.kind}){cells}."
    )
    return EXIT_OK


def cmd_schema(args: argparse.Namespace) -> int:
    from baseloc_core.config import json_schema

    text = json.dumps(json_schema(), indent=2)
    if args.out:
        _write_file(args.out, text + "\n", "--out")
    else:
        print(text)
    return EXIT_OK


def cmd_plugins(args: argparse.Namespace) -> int:
    from baseloc_core.registry import GROUPS, describe_all

    infos = describe_all()
    broken = 0
    for group in GROUPS:
        print(group)
        rows = [i for i in infos if i.group == group]
        if not rows:
            print("  (none installed)")
        for info in rows:
            state = "ok" if info.error is None else "BROKEN"
            broken += info.error is not None
            print(f"  {info.name:24s} {state:7s} {info.target}  [{info.distribution}]")
            if info.error is not None:
                print(f"      {info.error}")
    if broken:
        print(f"\n{broken} plugin(s) failed to load; they cannot be used until fixed.")
    return EXIT_OK


def cmd_ik(args: argparse.Namespace) -> int:
    import numpy as np

    from baseloc_core.registry import load_plugin
    from baseloc_core.types import IKTargets, rpy_matrix

    if len(args.values) not in (3, 4):
        raise ConfigError(f"ik: give [FILE] X Y Z, not {len(args.values)} values.")
    file, coords = (
        (None, args.values) if len(args.values) == 3 else (args.values[0], args.values[1:])
    )
    try:
        x, y, z = (float(v) for v in coords)
    except ValueError as err:
        raise ConfigError(f"ik: X Y Z must be numbers in metres ({err}).") from err
    scenario = _load(file)
    robot = load_plugin("baseloc.kinematic_models", scenario.robot.plugin, scenario.robot.params)
    point = np.array([[x, y, z]])
    rot = None
    if robot.task_mode == "pose":
        rpy = args.rpy if args.rpy is not None else scenario.task.tool_rpy
        if rpy is None:
            raise ConfigError(
                f"robot '{robot.name}' is in pose mode: give the tool orientation with "
                f"--rpy ROLL PITCH YAW (radians, arm base frame)."
            )
        rot = rpy_matrix(rpy)[None]
    sols = robot.solve_ik(IKTargets(point, rot))
    valid = np.nonzero(sols.valid[0])[0]
    print(
        f"{len(valid)} IK solution(s) of {robot.name} at ({x:g}, {y:g}, {z:g}) m, arm base frame:"
    )
    sign = None
    if len(valid) and robot.tags().singularity_sign:
        sign = robot.singularity_sign(sols.q[0, valid])
    for n, j in enumerate(valid):
        q = sols.q[0, j]
        txt = "  ".join(f"{v:+.6f}" for v in q)
        extra = f"  sign(det J) {int(sign[n]):+d}" if sign is not None else ""
        print(f"  [{j}] q = {txt} rad{extra}")
    return EXIT_OK


def cmd_export_urdf(args: argparse.Namespace) -> int:
    from baseloc_core.registry import load_plugin

    scenario = _load(args.file)
    robot = load_plugin("baseloc.kinematic_models", scenario.robot.plugin, scenario.robot.params)
    if not robot.tags().exports_urdf:
        raise ConfigError(
            f"robot '{robot.name}' cannot describe itself as URDF; export-urdf works for "
            f"models such as analytic_3r."
        )
    desc = robot.urdf()
    if args.srdf and desc.srdf_xml is None:
        raise ConfigError(f"robot '{robot.name}' has no SRDF to write; drop --srdf.")
    if args.out:
        _write_file(args.out, desc.urdf_xml, "--out")
        print(f"wrote {args.out} (tool frame '{desc.tool_frame}')")
    else:
        print(desc.urdf_xml)
    if args.srdf:
        assert desc.srdf_xml is not None
        _write_file(args.srdf, desc.srdf_xml, "--srdf")
        print(f"wrote {args.srdf}")
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="baseloc",
        description="Plan where a mobile manipulator must stop, stop after stop, so its arm "
        "can follow a long continuous task path; and the joint path of every stop.",
        epilog=EXIT_CODES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"baseloc {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    parser.set_defaults(subparsers=sub.choices)

    def add(name: str, help_: str) -> argparse.ArgumentParser:
        return sub.add_parser(
            name,
            help=help_,
            description=help_,
            epilog=EXIT_CODES,
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )

    p = add(
        "run",
        "Plan a scenario (default: the built-in paper scenario) and write "
        "plan.json, plan.png, coverage.png, joints.png and report.md.",
    )
    p.add_argument(
        "file", nargs="?", help="scenario file (YAML or TOML); default: built-in paper_1996"
    )
    p.add_argument(
        "--out", help="output folder (default: output.dir of the scenario, or out/<name>)"
    )
    p.add_argument("--quiet", action="store_true", help="no progress messages")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.set_defaults(func=cmd_run)

    p = add(
        "validate",
        "Check a scenario file: its shape and every plugin's params, then set everything "
        "up as run would (plugins, robot and mesh files, task file, collision world, task "
        "cells) without planning.",
    )
    p.add_argument("file", help="scenario file (YAML or TOML)")
    p.add_argument(
        "--shape-only",
        action="store_true",
        help="check the file's fields and plugin params only (fast; loads no robot or mesh)",
    )
    p.set_defaults(func=cmd_validate)

    p = add("schema", "Print the JSON Schema of scenario files (installed plugins included).")
    p.add_argument("--out", help="write to this file instead of standard output")
    p.set_defaults(func=cmd_schema)

    p = add("plugins", "List every plugin group, every registered plugin and whether it loads.")
    p.set_defaults(func=cmd_plugins)

    p = add(
        "ik",
        "Print every IK solution of the scenario's robot at a point of its arm "
        "base frame (metres).",
    )
    p.add_argument(
        "values",
        nargs="+",
        metavar="[FILE] X Y Z",
        help="optional scenario file (default: built-in), then the point's x, y, z "
        "in metres, arm base frame",
    )
    p.add_argument(
        "--rpy",
        type=float,
        nargs=3,
        metavar=("ROLL", "PITCH", "YAW"),
        help="tool orientation for pose-mode robots, radians, arm base frame",
    )
    p.set_defaults(func=cmd_ik)

    p = add(
        "export-urdf",
        "Write the URDF of the scenario's robot (e.g. an analytic_3r arm with capsule links).",
    )
    p.add_argument("file", nargs="?", default=None, help="scenario file; default: built-in")
    p.add_argument("--out", help="URDF file to write (default: standard output)")
    p.add_argument("--srdf", help="also write the SRDF (self-collision pairs) to this file")
    p.set_defaults(func=cmd_export_urdf)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``baseloc`` console script; returns the exit code."""
    parser = build_parser()
    args, extra = parser.parse_known_args(list(sys.argv[1:] if argv is None else argv))
    if extra:  # the command's own usage, not the top-level one
        args.subparsers[args.command].error(f"unrecognized arguments: {' '.join(extra)}")
    try:
        code = int(args.func(args))
        sys.stdout.flush()
    except BrokenPipeError:
        # the reader went away (e.g. `baseloc export-urdf | head`): not an error of ours
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return EXIT_OK
    except BaselocError as err:
        print(f"baseloc: error: {err}", file=sys.stderr)
        return err.exit_code
    except KeyboardInterrupt:
        print("baseloc: interrupted", file=sys.stderr)
        return EXIT_INTERNAL
    except Exception:
        traceback.print_exc()
        print(
            "baseloc: internal error (a bug): please report the traceback above.", file=sys.stderr
        )
        return EXIT_INTERNAL
    return code


if __name__ == "__main__":
    sys.exit(main())
