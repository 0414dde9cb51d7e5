"""Dotted-path overrides of a scenario: ``nav.localizer=oracle``, ``robot.speed_mps=1.5``.

The same rules serve ``orchard-sim run --set`` and the grids of a sweep: a path must name a
field of the scenario schema (inside the free-form ``*_params`` mappings any key is allowed,
the component checks it), and the scenario with every override applied must validate.
Values are parsed as YAML (``1.5`` is a number, ``[0, 1]`` a list, ``oracle`` a string).
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel

from orchard_sim.config import Scenario, ScenarioError, read_scenario_data, scenario_from_dict

FREE_FORM = ("localizer_params", "planner_params", "controller_params")
"""Mappings whose keys are the components' own parameters, not schema fields."""


def parse_assignment(text: str) -> tuple[str, Any]:
    """``"a.b=1.5"`` -> ``("a.b", 1.5)``.

    Raises:
        ScenarioError: If there is no ``=`` or the path is empty.
    """
    path, sep, value = text.partition("=")
    path = path.strip()
    if not sep or not path:
        raise ScenarioError(f"--set {text!r}: expected PATH=VALUE, e.g. robot.speed_mps=1.5")
    try:
        return path, yaml.safe_load(value)
    except yaml.YAMLError:
        raise ScenarioError(f"--set {text!r}: the value is not valid YAML") from None


def check_path(path: str) -> None:
    """Check that a dotted path names a field of the scenario schema.

    Raises:
        ScenarioError: Naming the first part of the path that is not a field.
    """
    model: type[BaseModel] | None = Scenario
    parts = path.split(".")
    for depth, part in enumerate(parts):
        if model is None:
            raise ScenarioError(f"override {path}: {'.'.join(parts[:depth])} has no field {part!r}")
        fields = model.model_fields
        if part not in fields:
            where = ".".join(parts[:depth]) or "the scenario"
            known = ", ".join(sorted(fields))
            raise ScenarioError(f"override {path}: {where} has no field {part!r} (fields: {known})")
        if part in FREE_FORM:
            return
        annotation = fields[part].annotation
        model = (
            annotation
            if isinstance(annotation, type) and issubclass(annotation, BaseModel)
            else None
        )


def apply_overrides(
    data: dict[str, Any], overrides: dict[str, Any], source: str = "<scenario>"
) -> Scenario:
    """The scenario ``data`` with every override applied, validated.

    Args:
        data: The scenario as a mapping (as read from YAML).
        overrides: Dotted path -> value.
        source: What to call the scenario in error messages.

    Raises:
        ScenarioError: For a path that is not a field, or a value the schema refuses (the
            message names the override).
    """
    merged = copy.deepcopy(data)
    for path, value in overrides.items():
        check_path(path)
        node = merged
        parts = path.split(".")
        for part in parts[:-1]:
            child = node.get(part)
            if not isinstance(child, dict):
                child = {}
                node[part] = child
            node = child
        node[parts[-1]] = value
    label = source if not overrides else f"{source} with {_describe(overrides)}"
    return scenario_from_dict(merged, source=label)


def _describe(overrides: dict[str, Any]) -> str:
    return ", ".join(f"{k}={v!r}" for k, v in overrides.items())


def load_with_overrides(
    path: str | Path, seed: int | None = None, overrides: dict[str, Any] | None = None
) -> Scenario:
    """Read a scenario file, replace its seed if given, apply ``overrides``; validate.

    Relative paths in the file are resolved as by :func:`orchard_sim.config.load_scenario`.

    Raises:
        ScenarioError: If the file is missing, is not YAML, an override names no field, or
            the result does not validate.
    """
    data = read_scenario_data(path)
    if seed is not None:
        data["seed"] = seed
    return apply_overrides(data, overrides or {}, source=str(path))
