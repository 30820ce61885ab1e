"""Scenario files: good ones load, bad ones give one clear paragraph naming file and field."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from baseloc_core.config import json_schema, load_scenario, load_task_path
from baseloc_core.errors import ConfigError
from baseloc_core.scenario import builtin_scenario_path, load_builtin

from .conftest import EXAMPLES


def _write(tmp_path: Path, doc: object, name: str = "s.yaml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(doc) if name.endswith(".yaml") else str(doc))
    return path


def _paper() -> dict:  # type: ignore[type-arg]
    return yaml.safe_load(builtin_scenario_path().read_text())


@pytest.mark.parametrize("path", sorted(EXAMPLES.glob("*.yaml")), ids=lambda p: p.name)
def test_examples_validate(path: Path) -> None:
    scenario = load_scenario(path)
    assert scenario.name


def test_builtin_equals_example() -> None:
    assert builtin_scenario_path().read_text() == (EXAMPLES / "paper_1996.yaml").read_text()
    assert load_builtin().name == "paper_1996"


def test_toml(tmp_path: Path) -> None:
    path = tmp_path / "s.toml"
    path.write_text(
        'name = "t"\n[task]\npolyline = [[0, 0, 1], [3, 0, 1]]\n'
        '[robot]\nplugin = "analytic_3r"\nparams = {preset = "wenger_orthogonal"}\n'
    )
    scenario = load_scenario(path)
    assert scenario.robot.params == {"preset": "wenger_orthogonal"}
    assert load_task_path(scenario.task).length == pytest.approx(3.0)


@pytest.mark.parametrize(
    ("mutate", "expected"),
    [
        (
            lambda d: d.update(robots=1),
            r"robots: unknown field; allowed fields here: version, name",
        ),
        (
            lambda d: d["planner"].update(n_state=3),
            r"planner.n_state: unknown field; allowed fields here: kind, first_states_m",
        ),
        (
            lambda d: d["environment"]["obstacles"][0].update(colour="red"),
            r"environment.obstacles\[0\].colour: unknown field; allowed fields here: name, "
            r"kind, center, size, rpy",
        ),
        (
            lambda d: d["environment"]["obstacles"][1].update(radius=-1),
            r"environment.obstacles\[1\].radius: Input should be greater than 0, given -1 "
            r"\[this field: Radius, metres\]",
        ),
        (
            lambda d: d["optimizer"]["params"].update(n_starts=0),
            r"optimizer.params.n_starts: Input should be greater than or equal to 1, given 0",
        ),
        (
            lambda d: d["optimizer"]["params"].update(restarts=2),
            r"optimizer.params.restarts: unknown field; allowed fields here: n_starts",
        ),
        (
            lambda d: d["encoder"]["params"].update(cell_size_m="big"),
            r"encoder.params.cell_size_m: Input should be a valid number",
        ),
        (
            lambda d: d["optimizer"].update(plugin="nelder_meed"),
            r"optimizer.plugin: No plugin named 'nelder_meed' in group "
            r"'baseloc.stage_optimizers'. Did you mean 'nelder_mead'\?",
        ),
        (
            lambda d: d["task"].update(file="p.csv"),
            r"task: give exactly one of 'polyline' and 'file'",
        ),
        (lambda d: d.pop("name"), r"name: this field is required \[this field: Short name"),
        (
            lambda d: d["environment"]["obstacles"][0].update(center=[1.0, 2.0]),
            r"environment.obstacles\[0\].center: expected 3 numbers \[this field: Centre of the "
            r"box in the world frame, metres\], given \[1.0, 2.0\]",
        ),
        (
            lambda d: d["planner"].update(yaw_rad=float("inf")),
            r"planner.yaw_rad: inf is not a finite number",
        ),
        (
            lambda d: d["environment"]["obstacles"][1].update(center=[1.0, float("nan"), 0.0]),
            r"environment.obstacles\[1\].center\[1\]: nan is not a finite number",
        ),
        (
            lambda d: d["environment"].update(
                floor_region={"polygon": [[0, 0], [4, 0], [1, 3], [3, -1]]}
            ),
            r"environment.floor_region: edges 0-1 and 2-3 of the polygon cross",
        ),
        (
            lambda d: d["environment"].update(
                floor_region={"polygon": [[17, 18], [53, 39], [53, 18], [17, 39]]}
            ),
            r"environment.floor_region: the polygon encloses no area",
        ),
        (
            lambda d: d["planner"].update(first_states_m=[]),
            r"planner.first_states_m: List should have at least 1 item",
        ),
        (
            lambda d: d["planner"].update(first_states_m=[4.0, -1.0]),
            r"planner.first_states_m\[1\]: Input should be greater than 0, given -1.0",
        ),
        (
            lambda d: (
                d["optimizer"]["params"].update(n_starts=0),
                d["encoder"]["params"].update(bogus=1),
            ),
            r"encoder.params.bogus: unknown field.* optimizer.params.n_starts: Input should be",
        ),
        (
            lambda d: d["planner"].update(alpha_min_m=5.0, alpha_max_m=4.0),
            r"planner: alpha_min_m must not exceed alpha_max_m",
        ),
        (
            lambda d: d["environment"]["obstacles"][0].update(kind="cube"),
            r"environment.obstacles\[0\]: Input tag 'cube' found using 'kind' does not match",
        ),
    ],
)
def test_bad_files_name_file_and_field(tmp_path: Path, mutate, expected: str) -> None:  # type: ignore[no-untyped-def]
    doc = _paper()
    mutate(doc)
    path = _write(tmp_path, doc)
    with pytest.raises(ConfigError, match=rf"^{tmp_path}/s.yaml: .*{expected}"):
        load_scenario(path)


def test_missing_file() -> None:
    with pytest.raises(ConfigError, match=r"Scenario file 'nope.yaml' does not exist"):
        load_scenario("nope.yaml")


def test_yaml_syntax_error(tmp_path: Path) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text("name: x\ntask: [1, 2\n")
    with pytest.raises(ConfigError, match=r"bad.yaml: not valid YAML at line \d+, column \d+"):
        load_scenario(path)


def test_not_a_mapping(tmp_path: Path) -> None:
    path = tmp_path / "list.yaml"
    path.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match=r"a scenario must be a mapping of sections"):
        load_scenario(path)


def test_unknown_extension(tmp_path: Path) -> None:
    path = tmp_path / "s.json"
    path.write_text("{}")
    with pytest.raises(ConfigError, match=r"unknown scenario format '.json'"):
        load_scenario(path)


def test_task_file_relative_to_scenario(tmp_path: Path) -> None:
    (tmp_path / "path.csv").write_text("# x y z\n0,0,1\n2,0,1\n2,3,1\n")
    doc = _paper()
    doc["task"] = {"file": "path.csv"}
    scenario = load_scenario(_write(tmp_path, doc))
    assert scenario.task.file == tmp_path / "path.csv"
    assert load_task_path(scenario.task).length == pytest.approx(5.0)


def test_task_file_bad_shape(tmp_path: Path) -> None:
    (tmp_path / "path.csv").write_text("0 0\n1 1\n")
    doc = _paper()
    doc["task"] = {"file": "path.csv"}
    scenario = load_scenario(_write(tmp_path, doc))
    with pytest.raises(ConfigError, match=r"has shape \(2, 2\); expected \(n, 3\) or \(n, 6\)"):
        load_task_path(scenario.task)


def test_every_numeric_field_states_its_unit() -> None:
    schema = json_schema()
    units = ("metre", "m^3", "radian", "count", "second", "rad", "unitless")
    missing = []

    def walk(node: object, where: str) -> None:
        if isinstance(node, dict):
            props = node.get("properties", {})
            for key, sub in props.items():
                kinds = {sub.get("type")} | {a.get("type") for a in sub.get("anyOf", [])}
                if kinds & {"number", "integer"} or ("items" in sub and "prefixItems" in str(sub)):
                    desc = sub.get("description", "")
                    if not any(u in desc.lower() for u in units):
                        missing.append(f"{where}.{key}")
            for key, sub in node.items():
                walk(sub, f"{where}.{key}")
        elif isinstance(node, list):
            for i, sub in enumerate(node):
                walk(sub, f"{where}[{i}]")

    walk(schema, "schema")
    assert not missing, f"numeric fields without a unit in their description: {missing}"


def test_schema_lists_plugin_params() -> None:
    schema = json_schema()
    variants = schema["$defs"]["OptimizerSection"]["oneOf"]
    names = {v["properties"]["plugin"]["const"] for v in variants}
    assert {"nelder_mead", "grid", "differential_evolution"} <= names
