"""Scenario files: pydantic models, loading from YAML or TOML, and readable errors.

A scenario file has the sections ``robot``, ``collision``, ``environment``, ``task``,
``encoder``, ``capability``, ``optimizer``, ``planner`` and ``output``. Plugin sections
are ``{plugin: NAME, params: {...}}``; validation runs in two phases: first the file's
shape (unknown keys are errors), then each plugin's ``params`` against that plugin's own
``Params`` model. Every error names the file, the dotted path of the field, what was
given and what is expected. Units: metres, radians, seconds.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pydantic
import yaml
from pydantic import BaseModel, ConfigDict, Field, PositiveFloat, PrivateAttr, model_validator

from baseloc_core.environment import Environment, Footprint, MeshObstacle, PointCloudObstacle
from baseloc_core.errors import ConfigError, PluginError
from baseloc_core.types import TaskPath, rpy_matrix
from baseloc_core.validation import describe, dotted

Vec3 = tuple[float, float, float]

SCHEMA_VERSION = 1


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class PluginSection(_Section):
    """A plugin chosen by its registered name, with its parameters."""

    plugin: str = Field(description="Registered name of the plugin (see `baseloc plugins`).")
    params: dict[str, Any] = Field(
        default_factory=dict, description="Parameters, validated against the plugin's Params."
    )


class RobotSection(PluginSection):
    """The arm (a kinematic model plugin) and the mobile base it stands on."""

    plugin: str = Field("analytic_3r", description="Kinematic model plugin.")
    footprint: Footprint = Field(default_factory=Footprint, description="The mobile base body.")


class CollisionSection(PluginSection):
    plugin: str = Field("primitives", description="Collision backend plugin.")


class EncoderSection(PluginSection):
    plugin: str = Field("octree", description="Space encoder plugin.")


class OptimizerSection(PluginSection):
    plugin: str = Field("nelder_mead", description="Stage optimizer plugin.")


class ExecutorSection(PluginSection):
    plugin: str = Field("serial", description="Executor plugin for independent DP states.")


class TaskSection(_Section):
    """The continuous task path, world frame. Give ``polyline`` or ``file``."""

    polyline: list[Vec3] | None = Field(
        None, description="Vertices (x, y, z) of the path, metres, world frame."
    )
    file: Path | None = Field(
        None,
        description="CSV (comma or whitespace separated) or NPY file of path vertices: "
        "columns x, y, z in metres, optionally followed by roll, pitch, yaw in radians "
        "(the tool orientation at each vertex). Relative to the scenario folder.",
    )
    tool_rpy: Vec3 | None = Field(
        None,
        description="A tool orientation fixed in the world frame (roll, pitch, yaw, "
        "radians) for pose tasks; e.g. [3.14159, 0, 0] points the tool z axis down.",
    )

    @model_validator(mode="after")
    def _one_source(self) -> TaskSection:
        if (self.polyline is None) == (self.file is None):
            raise ValueError("give exactly one of 'polyline' and 'file'")
        if self.polyline is not None and len(self.polyline) < 2:
            raise ValueError("'polyline' needs at least 2 vertices")
        return self


class CapabilitySection(_Section):
    """How task capability is evaluated (paper eq. 1)."""

    continuity_gain_rad_per_m: float = Field(
        4.0,
        gt=0,
        description="Continuity bound: two IK solutions of neighbouring cells are joined when "
        "no joint differs by more than this gain times the cell size (rad per metre).",
    )
    use_singularity_sign: bool = Field(
        True,
        description="Refuse joins across a change of the Jacobian determinant's sign (a "
        "singularity lies between), when the model reports it.",
    )
    motion_check: bool = Field(
        True,
        description="After planning, re-track every stage densely between its cell points "
        "(IK and collision checks at sub-steps) and cut its interval to what passes; what "
        "no stage covers any more becomes a gap. The planner itself, like the paper, checks "
        "one point per cell.",
    )
    motion_step_rad: float = Field(
        0.05,
        gt=0,
        le=0.5,
        description="Largest joint motion between two samples of the motion check, radians.",
    )


class PlannerSection(_Section):
    """The multistage planner (paper section 3) or the greedy baseline.

    State values left empty are derived from the arm's horizontal reach R at the path:
    first states R x (1, 0.89, 0.78, 0.67), alpha_min = 0.78 R, alpha_max = R. For the
    paper's arm (4.5 m span, reach 4.662 m; R = 4.675 m, its certified ``reach_m`` at
    shoulder height) these are 4.67/4.16/3.64/3.12 m and 3.64/4.67 m; the paper scenario
    sets the paper's 4.5/4.0/3.5/3.0 m and 3.5/4.5 m explicitly.
    """

    kind: Literal["dp", "greedy"] = Field("dp", description="Multistage DP or greedy stages.")
    first_states_m: list[PositiveFloat] | None = Field(
        None,
        min_length=1,
        description="Stage-1 input states (segment ends), metres of arc length, each > 0.",
    )
    alpha_min_m: float | None = Field(
        None, gt=0, description="Smallest increment of next states over max output, metres."
    )
    alpha_max_m: float | None = Field(
        None, gt=0, description="Largest increment of next states over max output, metres."
    )
    n_states: int = Field(4, ge=1, le=16, description="Input states per stage (count).")
    penalty_lambda: float | None = Field(
        None,
        gt=0,
        description="Penalty (m^3) when a stage misses its segment start (eq. 13); "
        "default: the task's total cell volume.",
    )
    max_stages: int = Field(40, ge=1, description="Give up after this many stages (count).")
    evaluations_per_state: int = Field(
        60, ge=1, description="Cost evaluations the optimizer may spend per state (count)."
    )
    screening_points: int = Field(
        24,
        ge=1,
        description="Candidate bases evaluated per stage to choose start points (count).",
    )
    optimize_yaw: bool = Field(False, description="Search the base heading too.")
    yaw_rad: float = Field(0.0, description="Base heading when it is not searched, radians.")
    executor: ExecutorSection = Field(
        default_factory=lambda: ExecutorSection(plugin="serial"),
        description="Where independent DP states are optimised.",
    )

    @model_validator(mode="after")
    def _alphas(self) -> PlannerSection:
        if (
            self.alpha_min_m is not None
            and self.alpha_max_m is not None
            and self.alpha_min_m > self.alpha_max_m
        ):
            raise ValueError("alpha_min_m must not exceed alpha_max_m")
        return self


class OutputSection(_Section):
    dir: Path | None = Field(
        None, description="Folder for plan.json, figures and report; default out/<name>."
    )
    figures: bool = Field(True, description="Write plan.png and coverage.png.")


class Scenario(_Section):
    """A whole planning problem and how to solve it."""

    version: Literal[1] = Field(
        1, description="Scenario file format version (an integer, unitless; only 1 exists)."
    )
    name: str = Field(description="Short name of the scenario (used for output folders).")
    description: str = Field("", description="Free text.")
    seed: int = Field(
        0,
        ge=0,
        description="Seed of every random choice (an integer, unitless): same seed, same plan.",
    )
    robot: RobotSection = Field(default_factory=RobotSection)
    collision: CollisionSection = Field(default_factory=CollisionSection)
    environment: Environment = Field(default_factory=Environment)
    task: TaskSection
    encoder: EncoderSection = Field(default_factory=EncoderSection)
    capability: CapabilitySection = Field(default_factory=CapabilitySection)
    optimizer: OptimizerSection = Field(default_factory=OptimizerSection)
    planner: PlannerSection = Field(default_factory=PlannerSection)
    output: OutputSection = Field(default_factory=OutputSection)

    _source: str = PrivateAttr("<scenario>")

    @property
    def source(self) -> str:
        """Where the scenario came from (its file name), for error messages."""
        return self._source


PLUGIN_SECTIONS: dict[str, str] = {
    "robot": "baseloc.kinematic_models",
    "collision": "baseloc.collision_backends",
    "encoder": "baseloc.space_encoders",
    "optimizer": "baseloc.stage_optimizers",
    "planner.executor": "baseloc.executors",
}
"""Dotted path of every plugin section and the entry-point group it names."""

_SECTION_MODELS: dict[str, type[PluginSection]] = {
    "robot": RobotSection,
    "collision": CollisionSection,
    "encoder": EncoderSection,
    "optimizer": OptimizerSection,
    "planner.executor": ExecutorSection,
}


# ------------------------------------------------------------------------------ errors


def format_validation_error(
    err: pydantic.ValidationError,
    source: str,
    prefix: tuple[int | str, ...] = (),
    model: type[BaseModel] | None = None,
) -> str:
    """One paragraph naming the file, the dotted path, what was given and what is expected."""
    return f"{source}: invalid scenario: {describe(err, prefix, model)}"


# ------------------------------------------------------------------------------ loading


class _UniqueKeyLoader(yaml.SafeLoader):
    """A safe YAML loader that refuses a key given twice in one mapping (plain PyYAML
    keeps the last one silently)."""


def _construct_mapping(loader: yaml.SafeLoader, node: yaml.MappingNode) -> dict[Any, Any]:
    seen: dict[Any, int] = {}
    for key_node, _ in node.value:
        key = loader.construct_object(key_node)
        try:
            hashable = key in seen
        except TypeError:
            continue  # an unhashable key fails in construct_mapping with its own message
        if hashable:
            raise yaml.constructor.ConstructorError(
                None,
                None,
                f"key '{key}' appears twice in one mapping (first on line {seen[key]}); keep one",
                key_node.start_mark,
            )
        seen[key] = key_node.start_mark.line + 1
    return loader.construct_mapping(node)


_UniqueKeyLoader.add_constructor(
    yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG,
    _construct_mapping,
)


def read_yaml(text: str) -> Any:
    """Parse YAML text with the safe loader, refusing duplicate keys."""
    return yaml.load(text, Loader=_UniqueKeyLoader)  # a SafeLoader subclass: safe


def _read_document(path: Path) -> Any:
    if not path.is_file():
        raise ConfigError(
            f"Scenario file '{path}' does not exist or is not a file; give the path of a "
            f"YAML (.yaml, .yml) or TOML (.toml) scenario, e.g. examples/paper_1996.yaml."
        )
    suffix = path.suffix.lower()
    if suffix not in (".yaml", ".yml", ".toml"):
        raise ConfigError(f"{path}: unknown scenario format '{suffix}'; use .yaml, .yml or .toml.")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as err:
        raise ConfigError(
            f"{path}: not a text file in UTF-8 (byte {err.start} cannot be decoded); a "
            f"scenario is a YAML or TOML text file."
        ) from err
    except OSError as err:
        raise ConfigError(f"{path}: cannot be read: {err.strerror or err}.") from err
    if not text.strip():
        raise ConfigError(
            f"{path}: the file is empty; a scenario needs at least 'name' and 'task' "
            f"(see examples/paper_1996.yaml)."
        )
    try:
        if suffix == ".toml":
            return tomllib.loads(text)
        return read_yaml(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(err, "problem", None) or str(err)
        raise ConfigError(
            f"{path}: not valid YAML{where}: {problem}. Fix the syntax and try again."
        ) from err
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path}: not valid TOML: {err}. Fix the syntax and try again.") from err


Loc = tuple[int | str, ...]


def _non_finite(data: Any, loc: Loc = ()) -> tuple[Loc, float] | None:
    """The location and value of the first infinite or NaN number in a document."""
    if isinstance(data, float) and not np.isfinite(data):
        return loc, data
    if isinstance(data, dict):
        items: Any = data.items()
    elif isinstance(data, list | tuple):
        items = enumerate(data)
    else:
        return None
    for key, value in items:
        found = _non_finite(value, (*loc, key))
        if found is not None:
            return found
    return None


def parse_scenario(data: Any, source: str, base_dir: Path) -> Scenario:
    """Validate a scenario document (both phases) and resolve its relative file names."""
    if not isinstance(data, dict):
        raise ConfigError(
            f"{source}: a scenario must be a mapping of sections (robot, task, ...), "
            f"not {type(data).__name__}."
        )
    bad = _non_finite(data)
    if bad is not None:
        raise ConfigError(
            f"{source}: invalid scenario: {dotted(bad[0])}: {bad[1]} is not a finite number; "
            f"every number in a scenario must be finite (metres, radians, counts)."
        )
    try:
        scenario = Scenario.model_validate(data)
    except pydantic.ValidationError as err:
        raise ConfigError(format_validation_error(err, source, model=Scenario)) from err
    scenario = _resolve_files(scenario, base_dir)
    scenario._source = source
    validate_plugin_params(scenario, source)
    return scenario


def load_scenario(path: str | Path) -> Scenario:
    """Read, validate and resolve a scenario file (YAML or TOML)."""
    path = Path(path)
    return parse_scenario(_read_document(path), str(path), path.parent)


def _resolve_files(scenario: Scenario, base_dir: Path) -> Scenario:
    def resolve(p: Path) -> Path:
        return p if p.is_absolute() else (base_dir / p).resolve()

    obstacles = [
        ob.model_copy(update={"file": resolve(ob.file)})
        if isinstance(ob, MeshObstacle | PointCloudObstacle)
        else ob
        for ob in scenario.environment.obstacles
    ]
    env = scenario.environment.model_copy(update={"obstacles": obstacles})
    task = scenario.task
    if task.file is not None:
        task = task.model_copy(update={"file": resolve(task.file)})
    robot = scenario.robot
    params = dict(robot.params)
    for key in ("urdf", "srdf"):
        if isinstance(params.get(key), str) and params[key]:
            params[key] = str(resolve(Path(params[key])))
    if isinstance(params.get("package_dirs"), list):
        params["package_dirs"] = [str(resolve(Path(p))) for p in params["package_dirs"]]
    robot = robot.model_copy(update={"params": params})
    return scenario.model_copy(update={"environment": env, "task": task, "robot": robot})


def section(scenario: Scenario, dotted: str) -> PluginSection:
    """The plugin section at a dotted path such as ``"planner.executor"``."""
    obj: Any = scenario
    for part in dotted.split("."):
        obj = getattr(obj, part)
    assert isinstance(obj, PluginSection)
    return obj


def validate_plugin_params(scenario: Scenario, source: str) -> None:
    """Second phase: each plugin section's params against the plugin's own ``Params``.

    Every plugin section is checked; the error lists the problems of all of them.
    """
    from baseloc_core.registry import plugin_class

    problems: list[str] = []
    for dotted_path, group in PLUGIN_SECTIONS.items():
        sec = section(scenario, dotted_path)
        try:
            cls = plugin_class(group, sec.plugin)
        except PluginError as err:
            problems.append(f"{dotted_path}.plugin: {err}")
            continue
        try:
            cls.Params.model_validate(sec.params)
        except pydantic.ValidationError as err:
            problems.append(describe(err, (*dotted_path.split("."), "params"), cls.Params))
    if problems:
        raise ConfigError(f"{source}: invalid scenario: {' '.join(problems)}")


# ------------------------------------------------------------------------------- task


def load_task_path(task: TaskSection) -> TaskPath:
    """The task path of a scenario (world frame, metres; rotations if given)."""
    if task.polyline is not None:
        data = np.asarray(task.polyline, dtype=float)
    else:
        assert task.file is not None
        data = _read_points_file(task.file)
    points = data[:, :3]
    keep = np.concatenate([[True], np.linalg.norm(np.diff(points, axis=0), axis=1) > 1e-12])
    data = data[keep]
    points = data[:, :3]
    if len(points) < 2:
        raise ConfigError("task: the path needs at least two distinct vertices.")
    rotations = None
    if data.shape[1] >= 6:
        rotations = np.stack([rpy_matrix(r) for r in data[:, 3:6]])
    elif task.tool_rpy is not None:
        rotations = np.repeat(rpy_matrix(task.tool_rpy)[None], len(points), axis=0)
    return TaskPath(points=points, rotations=rotations)


def _read_points_file(path: Path) -> np.ndarray:
    if not path.is_file():
        raise ConfigError(f"task.file: '{path}' does not exist; give a CSV or NPY file of x y z.")
    try:
        if path.suffix.lower() == ".npy":
            data = np.load(path)
        else:
            text = path.read_text(encoding="utf-8").replace(",", " ")
            rows = [r for r in text.splitlines() if r.strip() and not r.lstrip().startswith("#")]
            data = np.array([[float(v) for v in r.split()] for r in rows])
    except (ValueError, OSError) as err:
        raise ConfigError(
            f"task.file: cannot read '{path}': {err}. Expected rows of x y z [roll pitch yaw]."
        ) from err
    if data.ndim != 2 or data.shape[1] not in (3, 6):
        raise ConfigError(
            f"task.file: '{path}' has shape {data.shape}; expected (n, 3) or (n, 6) columns "
            f"x y z [roll pitch yaw]."
        )
    return np.asarray(data, dtype=float)


# ------------------------------------------------------------------------------ schema


def json_schema() -> dict[str, Any]:
    """JSON Schema of the scenario file, with each installed plugin's params spelled out."""
    from baseloc_core.registry import available, plugin_class

    schema = Scenario.model_json_schema()
    defs = schema.setdefault("$defs", {})
    for dotted_path, group in PLUGIN_SECTIONS.items():
        variants = []
        default = _SECTION_MODELS[dotted_path].model_fields["plugin"].default
        for name in available(group):
            try:
                cls = plugin_class(group, name)
            except PluginError:
                continue
            params_schema = cls.Params.model_json_schema(ref_template="#/$defs/{model}")
            for key, sub in params_schema.pop("$defs", {}).items():
                defs.setdefault(key, sub)
            variant: dict[str, Any] = {
                "properties": {"plugin": {"const": name}, "params": params_schema}
            }
            if name != default:  # a section without 'plugin' means the default plugin
                variant["required"] = ["plugin"]
            variants.append(variant)
        section_def = _SECTION_MODELS[dotted_path].__name__
        if section_def in defs and variants:
            defs[section_def]["oneOf"] = variants
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    return schema
