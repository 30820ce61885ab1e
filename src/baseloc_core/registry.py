"""Finding, validating and loading plugins through entry points.

One wrapper around stevedore's ``DriverManager`` resolves a plugin by name, lazily: nothing
is imported until a plugin is asked for. Every failure becomes one of three errors naming
the group, the plugin and its ``module:attr`` target:

* ``PluginNotFoundError`` -- no such name; lists the installed names and suggests the
  closest one;
* ``PluginLoadError`` -- importing the target, constructing or setting up the plugin
  raised; chained to the cause. ``DuplicatePluginError``, a kind of it, when two installed
  distributions register the same name in one group;
* ``PluginValidationError`` -- the class breaks its interface (not a subclass of it,
  abstract methods left, no pydantic ``Params``, a ``name`` other than its entry point's,
  ``tags()`` raising or returning the wrong type).
"""

from __future__ import annotations

import difflib
import importlib.metadata
import inspect
from dataclasses import dataclass
from typing import Any

import pydantic
from stevedore import DriverManager

from baseloc_core.errors import (
    BaselocError,
    ConfigError,
    PluginError,
    PluginLoadError,
    PluginNotFoundError,
    PluginValidationError,
)
from baseloc_core.interfaces import (
    INTERFACES,
    CollisionTags,
    EncoderTags,
    ExecutorTags,
    KinematicTags,
    OptimizerTags,
    Plugin,
)
from baseloc_core.validation import describe

GROUPS: tuple[str, ...] = tuple(INTERFACES)
"""Every entry-point group baseloc owns."""

TAG_TYPES: dict[str, type] = {
    "baseloc.kinematic_models": KinematicTags,
    "baseloc.collision_backends": CollisionTags,
    "baseloc.space_encoders": EncoderTags,
    "baseloc.stage_optimizers": OptimizerTags,
    "baseloc.executors": ExecutorTags,
}
"""The type ``tags()`` returns, by group."""


@dataclass(frozen=True)
class PluginInfo:
    """One registered entry point and whether it loads.

    Attributes
    ----------
    group, name, target:
        Entry-point group, name and ``module:attr``.
    distribution:
        The installed distribution that registers it (``"?"`` if unknown).
    error:
        ``None`` when the class loads and validates, else the error message.
    """

    group: str
    name: str
    target: str
    distribution: str
    error: str | None


class DuplicatePluginError(PluginLoadError):
    """More than one installed distribution registers the same name in one group."""

    def __init__(self, group: str, name: str, registrations: list[tuple[str, str]]):
        """``registrations``: ``(module:attr, distribution)`` of every entry point."""
        self.group, self.name, self.registrations = group, name, registrations
        self.target = ", ".join(target for target, _ in registrations)
        listing = "; ".join(f"{target} from distribution '{d}'" for target, d in registrations)
        # PluginLoadError's message describes one target failing; this one names them all
        PluginError.__init__(
            self,
            f"Plugin '{name}' of group '{group}' is registered {len(registrations)} times: "
            f"{listing}. A name must be unique within its group: uninstall all but one of "
            f"these distributions (pip uninstall <distribution>).",
        )


def _check_group(group: str) -> None:
    if group not in INTERFACES:
        close = difflib.get_close_matches(group, GROUPS, n=1)
        hint = f" Did you mean '{close[0]}'?" if close else ""
        raise PluginError(f"Unknown plugin group '{group}'.{hint} Groups: {', '.join(GROUPS)}.")


def entry_points(group: str) -> dict[str, list[importlib.metadata.EntryPoint]]:
    """Registered entry points of ``group`` by name (nothing is imported).

    A name maps to more than one entry point when several distributions register it;
    loading it then raises ``DuplicatePluginError``.
    """
    _check_group(group)
    out: dict[str, list[importlib.metadata.EntryPoint]] = {}
    for ep in importlib.metadata.entry_points(group=group):
        out.setdefault(ep.name, []).append(ep)
    return out


def _distribution(ep: importlib.metadata.EntryPoint) -> str:
    return ep.dist.name if ep.dist is not None else "?"


def available(group: str) -> list[str]:
    """Sorted names of the plugins registered in ``group``."""
    return sorted(entry_points(group))


def _raise_load_failure(manager: Any, ep: Any, err: BaseException) -> None:
    raise err


def _target(group: str, name: str) -> str:
    """The ``module:attr`` registered as ``name``; raises unless there is exactly one."""
    eps = entry_points(group)
    if name not in eps:
        close = difflib.get_close_matches(name, list(eps), n=1)
        raise PluginNotFoundError(group, name, sorted(eps), close[0] if close else None)
    if len(eps[name]) > 1:
        by_distribution = sorted(eps[name], key=lambda ep: (_distribution(ep), ep.value))
        raise DuplicatePluginError(
            group, name, [(ep.value, _distribution(ep)) for ep in by_distribution]
        )
    return eps[name][0].value


def plugin_class(group: str, name: str) -> type[Plugin]:
    """Import and validate the class registered as ``name`` in ``group``."""
    target = _target(group, name)
    try:
        manager = DriverManager(
            namespace=group,
            name=name,
            invoke_on_load=False,
            on_load_failure_callback=_raise_load_failure,
            on_missing_entrypoints_callback=None,
        )
        cls: Any = manager.driver
    except Exception as err:
        raise PluginLoadError(group, name, target, err) from err
    validate_class(group, name, target, cls)
    result: type[Plugin] = cls
    return result


def validate_class(group: str, name: str, target: str, cls: object) -> None:
    """Raise ``PluginValidationError`` unless ``cls`` honours the interface of ``group``."""
    interface = INTERFACES[group]

    def fail(problem: str) -> None:
        raise PluginValidationError(group, name, target, problem)

    if not inspect.isclass(cls):
        fail(f"the entry point gives {type(cls).__name__} {cls!r}, not a class")
    assert inspect.isclass(cls)
    if not issubclass(cls, interface):
        fail(f"{cls.__name__} is not a subclass of baseloc_core.interfaces.{interface.__name__}")
    abstract = sorted(getattr(cls, "__abstractmethods__", ()))
    if abstract:
        fail(f"{cls.__name__} leaves abstract methods unimplemented: {', '.join(abstract)}")
    declared = getattr(cls, "name", None)
    if declared != name:
        fail(
            f"{cls.__name__}.name is {declared!r} but it is registered as '{name}'; "
            f"the two must be equal"
        )
    params = getattr(cls, "Params", None)
    if not (inspect.isclass(params) and issubclass(params, pydantic.BaseModel)):
        fail(f"{cls.__name__}.Params must be a pydantic model class")
    assert inspect.isclass(params) and issubclass(params, pydantic.BaseModel)
    if params.model_config.get("extra") != "forbid":
        fail(f"{cls.__name__}.Params must set model_config extra='forbid'")


def validate_instance(group: str, name: str, target: str, obj: Plugin) -> None:
    """Check the capability flags an instance declares."""
    expected = TAG_TYPES[group]
    try:
        tags = obj.tags()  # type: ignore[attr-defined]
    except ConfigError:
        raise  # the plugin found a problem in its input (a URDF, a frame): not a bug of it
    except Exception as err:
        raise PluginValidationError(
            group, name, target, f"tags() raised {type(err).__name__}: {err}"
        ) from err
    if not isinstance(tags, expected):
        raise PluginValidationError(
            group, name, target, f"tags() returned {type(tags).__name__}, not {expected.__name__}"
        )


def _construct(group: str, name: str, target: str, cls: type[Plugin], params: Any) -> Plugin:
    """``cls(params)`` with its tags validated; errors name the plugin."""
    try:
        obj = cls(params)
    except pydantic.ValidationError as err:
        raise ConfigError(
            f"Invalid params for plugin '{name}' of group '{group}': "
            f"{describe(err, ('params',), cls.Params)}"
        ) from err
    except Exception as err:
        raise PluginLoadError(group, name, target, err) from err
    validate_instance(group, name, target, obj)
    return obj


def load_plugin(
    group: str, name: str, params: pydantic.BaseModel | dict[str, Any] | None = None
) -> Any:
    """A ready plugin instance: validated class, validated params, ``setup()`` done.

    Parameters
    ----------
    group:
        Entry-point group, e.g. ``"baseloc.stage_optimizers"``.
    name:
        Registered name, e.g. ``"nelder_mead"``.
    params:
        Parameters (a mapping or an instance of the plugin's ``Params``).

    Raises
    ------
    PluginNotFoundError, PluginLoadError, PluginValidationError
        As described in the module docstring.
    ConfigError
        When ``params`` do not validate against the plugin's ``Params``, or setup finds a
        problem in them.
    """
    cls = plugin_class(group, name)
    target = _target(group, name)
    obj = _construct(group, name, target, cls, params)
    try:
        obj.setup()
    except BaselocError:
        raise
    except Exception as err:
        raise PluginLoadError(group, name, target, err) from err
    return obj


def example_instance(group: str, name: str) -> Plugin:
    """The plugin built from its ``example_params()``, tags validated, not set up.

    Constructors only store params, so this is cheap; it is what ``describe_all`` and the
    contract walk build. Raises like ``load_plugin``.
    """
    cls = plugin_class(group, name)
    return _construct(group, name, _target(group, name), cls, cls.example_params())


def describe_all() -> list[PluginInfo]:
    """Every registered plugin of every group with its load status (for ``baseloc plugins``).

    Each class is imported, validated and built from its ``example_params()`` (its
    constructor and ``tags()`` run, ``setup()`` does not). A broken plugin is listed with
    its error, never dropped; a name registered twice is listed once per registration.
    """
    out: list[PluginInfo] = []
    for group in GROUPS:
        for name, eps in sorted(entry_points(group).items()):
            try:
                example_instance(group, name)
                error = None
            except (PluginError, ConfigError) as err:
                error = str(err)
            out += [PluginInfo(group, name, ep.value, _distribution(ep), error) for ep in eps]
    return out
