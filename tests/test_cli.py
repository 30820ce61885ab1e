"""The command line: every command, its help, its exit codes, and bad input without tracebacks."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from .conftest import EXAMPLES, ROOT

BASELOC = [sys.executable, "-m", "baseloc_core.cli"]


def run(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*BASELOC, *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        env={**os.environ},
        timeout=600,
    )


def assert_clean_error(proc: subprocess.CompletedProcess[str], *fragments: str) -> None:
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr and "Traceback" not in proc.stdout
    for fragment in fragments:
        assert fragment in proc.stderr, proc.stderr


def test_version() -> None:
    proc = run("--version")
    assert proc.returncode == 0 and proc.stdout.startswith("baseloc 0.")


@pytest.mark.parametrize(
    "command", ["", "run", "validate", "schema", "plugins", "ik", "export-urdf"]
)
def test_help_documents_exit_codes(command: str) -> None:
    proc = run(*([command] if command else []), "--help")
    assert proc.returncode == 0
    assert "exit codes:" in proc.stdout and "bad input" in proc.stdout


def test_validate_good_file() -> None:
    proc = run("validate", str(EXAMPLES / "paper_1996.yaml"))
    assert proc.returncode == 0, proc.stderr
    assert "valid scenario 'paper_1996'" in proc.stdout


def test_validate_bad_files(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\ntask: {polyline: [[0, 0, 1], [1, 0, 1]]}\nplanner: {n_states: 0}\n")
    assert_clean_error(
        run("validate", str(bad)),
        f"{bad}: invalid scenario: planner.n_states: Input should be greater than or equal to 1",
    )
    typo = tmp_path / "typo.yaml"
    typo.write_text(
        "name: x\ntask: {polyline: [[0, 0, 1], [1, 0, 1]]}\nrobot: {plugin: analytic3r}\n"
    )
    assert_clean_error(run("validate", str(typo)), "Did you mean 'analytic_3r'?")
    assert_clean_error(run("validate", str(tmp_path / "absent.yaml")), "does not exist")


def test_bad_arguments_exit_2() -> None:
    proc = run("frobnicate")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert_clean_error(run("ik", "1", "2"), "ik: give [FILE] X Y Z, not 2 values.")


def test_schema_is_json() -> None:
    proc = run("schema")
    assert proc.returncode == 0
    schema = json.loads(proc.stdout)
    assert {"robot", "task", "planner"} <= set(schema["properties"])
    # a section without 'plugin' means its default plugin, in the schema as in the loader
    variants = {
        v["properties"]["plugin"]["const"]: v for v in schema["$defs"]["RobotSection"]["oneOf"]
    }
    assert "required" not in variants["analytic_3r"]
    assert variants["pinocchio"]["required"] == ["plugin"]


def test_ik_prints_every_solution() -> None:
    proc = run("ik", "2.5", "0", "0.5")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("4 IK solution(s) of analytic_3r at (2.5, 0, 0.5) m")
    assert "+0.172703  -0.329358  -1.878354" in proc.stdout  # Wenger's reference solution


def test_export_urdf(tmp_path: Path) -> None:
    out = tmp_path / "arm.urdf"
    proc = run("export-urdf", str(EXAMPLES / "paper_1996.yaml"), "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert out.read_text().lstrip().startswith("<")


def test_run_default_scenario(tmp_path: Path) -> None:
    out = tmp_path / "out"
    proc = run("run", "--out", str(out), cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    for name in ("plan.json", "plan.png", "coverage.png", "report.md"):
        assert (out / name).stat().st_size > 0, name
    doc = json.loads((out / "plan.json").read_text())
    assert doc["schema"] == "baseloc.plan/1" and doc["complete"] is True
    assert doc["verification"]["ok"] is True
    assert "stage 1:" in proc.stderr  # progress while it searches
    assert "paper_1996: complete" in proc.stdout
    assert "DP transient table" in (out / "report.md").read_text()


def test_failed_run_leaves_previous_results_alone(tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "plan.json").write_text('{"old": true}')
    bad = tmp_path / "bad.yaml"
    bad.write_text(
        "name: x\ntask: {polyline: [[0, 0, 1], [1, 0, 1]]}\nencoder: {params: {cell_size_m: -1}}\n"
    )
    assert_clean_error(run("run", str(bad), "--out", str(out)), "encoder.params.cell_size_m")
    assert (out / "plan.json").read_text() == '{"old": true}'


def test_out_is_a_file(tmp_path: Path) -> None:
    target = tmp_path / "file"
    target.write_text("keep me")
    assert_clean_error(run("run", "--out", str(target)), "exists and is not a folder")
    assert target.read_text() == "keep me"


def test_bad_output_paths_are_input_errors(tmp_path: Path) -> None:
    missing = tmp_path / "nodir"
    assert_clean_error(
        run("schema", "--out", str(missing / "s.json")), f"the folder '{missing}' of"
    )
    assert_clean_error(
        run("export-urdf", "--out", str(missing / "a.urdf")), f"the folder '{missing}' of"
    )
    blocker = tmp_path / "afile"
    blocker.write_text("keep me")
    proc = run("run", "--quiet", "--out", str(blocker / "sub"))
    assert_clean_error(proc, "cannot create the output folder")
    assert "task cells" not in proc.stderr  # refused before any planning
    assert blocker.read_text() == "keep me"


def test_unknown_option_shows_the_commands_usage() -> None:
    proc = run("run", "--bogus")
    assert_clean_error(proc, "usage: baseloc run", "unrecognized arguments: --bogus")


@pytest.mark.parametrize(
    ("content", "fragment"),
    [
        (b"\xff\xfe\x00name: x\n", "not a text file in UTF-8"),
        (b"   \n", "the file is empty"),
        (
            b"name: x\nname: y\ntask: {polyline: [[0, 0, 1], [1, 0, 1]]}\n",
            "key 'name' appears twice in one mapping (first on line 1)",
        ),
        (
            b"name: x\ntask: {polyline: [[0, 0, 1], [1, 0, .nan]]}\n",
            "task.polyline[1][2]: nan is not a finite number",
        ),
    ],
)
def test_unreadable_files(tmp_path: Path, content: bytes, fragment: str) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_bytes(content)
    assert_clean_error(run("validate", str(bad)), f"{bad}: ", fragment)


def test_validate_sets_up_what_run_would(tmp_path: Path) -> None:
    """Problems that only plugin set-up or file loading find are reported by validate
    too, with the scenario file and the section."""
    task = tmp_path / "missing_task.yaml"
    task.write_text("name: x\ntask: {file: nothere.csv}\n")
    assert_clean_error(run("validate", str(task)), f"{task}: task.file: ", "does not exist")
    mesh = tmp_path / "mesh.yaml"
    mesh.write_text(
        "name: x\ntask: {polyline: [[0, 0, 1], [1, 0, 1]]}\n"
        "environment: {obstacles: [{kind: mesh, file: part.stl}]}\n"
    )
    assert_clean_error(
        run("validate", str(mesh)), f"{mesh}: environment: ", "primitives collision backend"
    )
    proc = run("validate", "--shape-only", str(mesh))
    assert proc.returncode == 0, proc.stderr
