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
