"""Components by name: the scenario picks them, third-party packages add to them.

Four kinds: ``localizer``, ``planner``, ``controller``, ``local_planner``. Built-ins are
registered below; a package adds its own through the entry-point groups
``orchard_sim.localizers``, ``orchard_sim.planners``, ``orchard_sim.controllers`` and
``orchard_sim.local_planners`` (see the README), each entry point
naming a factory ``factory(context: NavContext, **params) -> component``.
"""

from __future__ import annotations

import inspect
import typing
from collections.abc import Callable
from importlib.metadata import entry_points
from typing import Any

from nav_stack.control.lqr import LqrController
from nav_stack.control.pure_pursuit import PurePursuit
from nav_stack.localization.gnss_ins_ekf import GnssInsEkf, RtkOnlyLocalizer
from nav_stack.localization.ins_only import InsOnlyLocalizer
from nav_stack.localization.lidar_ins import KissIcpIns, SiftIcpIns
from nav_stack.localization.lio_sam import AprilLioSam, AprilLioSamGnss, LioSam, LioSamGnss
from nav_stack.localization.ndt_localizer import NdtLocalizer, NdtOnlyLocalizer
from nav_stack.localization.oracle import OracleLocalizer
from nav_stack.messages import NavContext
from nav_stack.planning.local import FollowPath, ObstacleAvoidance
from nav_stack.planning.planners import PointToPointPlanner, SerpentinePlanner

KINDS = ("localizer", "planner", "controller", "local_planner")
ENTRY_POINT_GROUPS = {kind: f"orchard_sim.{kind}s" for kind in KINDS}

Factory = Callable[..., Any]
_REGISTRY: dict[str, dict[str, Factory]] = {kind: {} for kind in KINDS}
_LOADED_ENTRY_POINTS = False


class RegistryError(ValueError):
    """An unknown component or a bad parameter; the message is one line."""


def register(kind: str, name: str, factory: Factory) -> None:
    """Register ``factory`` as component ``name`` of ``kind``.

    Raises:
        RegistryError: If ``kind`` is unknown or ``name`` is taken by another factory.
    """
    if kind not in _REGISTRY:
        raise RegistryError(f"unknown component kind {kind!r} (kinds: {', '.join(KINDS)})")
    existing = _REGISTRY[kind].get(name)
    if existing is not None and existing is not factory:
        raise RegistryError(f"{kind} {name!r} is already registered")
    _REGISTRY[kind][name] = factory


def _load_entry_points() -> None:
    global _LOADED_ENTRY_POINTS
    if _LOADED_ENTRY_POINTS:
        return
    _LOADED_ENTRY_POINTS = True
    for kind, group in ENTRY_POINT_GROUPS.items():
        for point in entry_points(group=group):
            try:
                register(kind, point.name, point.load())
            except Exception as error:  # A broken plug-in must not take the built-ins down.
                raise RegistryError(
                    f"entry point {point.name!r} in group {group!r} cannot be loaded: {error}"
                ) from None


def names(kind: str) -> list[str]:
    """Registered names of a kind, sorted."""
    _load_entry_points()
    if kind not in _REGISTRY:
        raise RegistryError(f"unknown component kind {kind!r} (kinds: {', '.join(KINDS)})")
    return sorted(_REGISTRY[kind])


def factory(kind: str, name: str) -> Factory:
    """The factory of a registered component.

    Raises:
        RegistryError: Naming the unknown component and the registered ones.
    """
    known = names(kind)
    if name not in known:
        raise RegistryError(f"unknown {kind} {name!r} (registered: {', '.join(known)})")
    return _REGISTRY[kind][name]


def factory_parameters(make: Factory) -> dict[str, Any] | None:
    """The named parameters a factory takes (name -> annotation), or None if open-ended.

    A class's ``**params`` that it hands on to its base's ``__init__`` are followed up the
    bases, so a subclass's accepted parameters include its base's.
    """
    if inspect.isclass(make):
        functions = [
            c.__dict__["__init__"] for c in inspect.getmro(make) if "__init__" in c.__dict__
        ]
    else:
        functions = [make]
    accepted: dict[str, Any] = {}
    for function in functions:
        signature = inspect.signature(function)
        try:
            hints = typing.get_type_hints(function)
        except Exception:  # an annotation that does not resolve: names only
            hints = {}
        for p in signature.parameters.values():
            if p.name in ("self", "context") or p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
                continue
            accepted.setdefault(p.name, hints.get(p.name, Any))
        if not any(p.kind is p.VAR_KEYWORD for p in signature.parameters.values()):
            return accepted
    return None


def _type_ok(value: Any, annotation: Any) -> bool:
    """Whether ``value`` suits a scalar annotation (float takes ints; bool is no number)."""
    if annotation is float:
        return isinstance(value, int | float) and not isinstance(value, bool)
    if annotation is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if annotation in (bool, str):
        return isinstance(value, annotation)
    return True  # anything else is the factory's to check


def check_params(kind: str, name: str, params: dict[str, Any]) -> None:
    """Check that ``params`` are parameters the factory takes, of the types it declares.

    Raises:
        RegistryError: Naming the first unknown parameter and the accepted ones, or a value
            of the wrong type and the type wanted.
    """
    accepted = factory_parameters(factory(kind, name))
    if accepted is None:
        return
    for key, value in params.items():
        if key not in accepted:
            raise RegistryError(
                f"{kind} {name!r} has no parameter {key!r} (parameters: {', '.join(accepted)})"
            )
        annotation = accepted[key]
        if not _type_ok(value, annotation):
            raise RegistryError(
                f"{kind} {name!r}: {key} = {value!r}: must be {annotation.__name__}"
            )


def create(kind: str, name: str, context: NavContext, params: dict[str, Any] | None = None) -> Any:
    """Build a component.

    Raises:
        RegistryError: For an unknown component, parameter or a value the factory refuses.
    """
    params = dict(params or {})
    check_params(kind, name, params)
    try:
        return factory(kind, name)(context, **params)
    except (TypeError, ValueError) as error:
        raise RegistryError(f"{kind} {name!r}: {error}") from None


def _register_builtins() -> None:
    register("localizer", "gnss_ins_ekf", GnssInsEkf)
    register("localizer", "oracle", OracleLocalizer)
    register("localizer", "ndt", NdtLocalizer)
    register("localizer", "ndt_only", NdtOnlyLocalizer)
    register("localizer", "rtk_only", RtkOnlyLocalizer)
    register("localizer", "ins_only", InsOnlyLocalizer)
    register("localizer", "kiss_icp_ins", KissIcpIns)
    register("localizer", "sift_icp_ins", SiftIcpIns)
    register("localizer", "lio_sam", LioSam)
    register("localizer", "lio_sam_gnss", LioSamGnss)
    register("localizer", "april_lio_sam", AprilLioSam)
    register("localizer", "april_lio_sam_gnss", AprilLioSamGnss)
    register("planner", "serpentine", SerpentinePlanner)
    register("planner", "point_to_point", PointToPointPlanner)
    register("controller", "pure_pursuit", PurePursuit)
    register("controller", "lqr", LqrController)
    register("local_planner", "follow_path", FollowPath)
    register("local_planner", "obstacle_avoidance", ObstacleAvoidance)


_register_builtins()
