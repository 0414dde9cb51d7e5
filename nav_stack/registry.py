"""Components by name: the scenario picks them, third-party packages add to them.

Four kinds: ``localizer``, ``planner``, ``controller``, ``local_planner``. Built-ins are
registered below; a package adds its own through the entry-point groups
``orchard_sim.localizers``, ``orchard_sim.planners``, ``orchard_sim.controllers`` and
``orchard_sim.local_planners`` (see the README), each entry point
naming a factory ``factory(context: NavContext, **params) -> component``.

The built-ins are registered by where they live (``module:attribute``) and imported when
first asked for, so refusing a scenario with a typo does not import every localizer
(gtsam, kiss-icp, OpenCV, scipy): measured in ``benchmarks/bench_startup.py``.
"""

from __future__ import annotations

import difflib
import importlib
import inspect
import typing
from collections.abc import Callable
from importlib.metadata import entry_points
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from nav_stack.messages import NavContext

KINDS = ("localizer", "planner", "controller", "local_planner")
ENTRY_POINT_GROUPS = {kind: f"orchard_sim.{kind}s" for kind in KINDS}

Factory = Callable[..., Any]
_REGISTRY: dict[str, dict[str, Factory | str]] = {kind: {} for kind in KINDS}
"""Factories by kind and name; a built-in is its ``module:attribute`` until first used."""
_LOADED_ENTRY_POINTS = False


class RegistryError(ValueError):
    """An unknown component or a bad parameter; the message is one line."""


def register(kind: str, name: str, factory: Factory | str) -> None:
    """Register ``factory`` (or its ``module:attribute``) as component ``name`` of ``kind``.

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


def _check_known(kind: str, name: str) -> None:
    known = names(kind)
    if name not in known:
        raise RegistryError(f"unknown {kind} {name!r} (registered: {', '.join(known)})")


def factory(kind: str, name: str) -> Factory:
    """The factory of a registered component.

    Raises:
        RegistryError: Naming the unknown component and the registered ones.
    """
    _check_known(kind, name)
    found = _REGISTRY[kind][name]
    if isinstance(found, str):
        module, _, attribute = found.partition(":")
        found = getattr(importlib.import_module(module), attribute)
        _REGISTRY[kind][name] = found
    return found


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


LISTED_PARAMETERS = 8
"""A factory with at most this many parameters has them all named in an unknown one's error;
one with more, the nearest this many (``gnss_ins_ekf`` takes 44, ``kiss_icp_ins`` 51: a line,
not a page)."""


def _offer(key: str, accepted: dict[str, Any]) -> str:
    """The parameters to name beside the unknown ``key``."""
    if len(accepted) <= LISTED_PARAMETERS:
        return f"parameters: {', '.join(accepted)}"
    nearest = difflib.get_close_matches(key, list(accepted), n=LISTED_PARAMETERS, cutoff=0.0)
    return f"{len(accepted)} parameters, the nearest: {', '.join(nearest)}"


def check_params(kind: str, name: str, params: dict[str, Any]) -> None:
    """Check that ``params`` are parameters the factory takes, of the types it declares.

    Raises:
        RegistryError: Naming the first unknown parameter and the accepted ones (the nearest
            :data:`LISTED_PARAMETERS` of them), or a value of the wrong type and the type
            wanted.
    """
    if not params:
        _check_known(kind, name)  # nothing else to check, nor a module to import for it
        return
    accepted = factory_parameters(factory(kind, name))
    if accepted is None:
        return
    for key, value in params.items():
        if key not in accepted:
            raise RegistryError(
                f"{kind} {name!r} has no parameter {key!r} ({_offer(key, accepted)})"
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


BUILTINS = {
    "localizer": {
        "gnss_ins_ekf": "nav_stack.localization.gnss_ins_ekf:GnssInsEkf",
        "oracle": "nav_stack.localization.oracle:OracleLocalizer",
        "ndt": "nav_stack.localization.ndt_localizer:NdtLocalizer",
        "ndt_only": "nav_stack.localization.ndt_localizer:NdtOnlyLocalizer",
        "rtk_only": "nav_stack.localization.gnss_ins_ekf:RtkOnlyLocalizer",
        "ins_only": "nav_stack.localization.ins_only:InsOnlyLocalizer",
        "kiss_icp_ins": "nav_stack.localization.lidar_ins:KissIcpIns",
        "sift_icp_ins": "nav_stack.localization.lidar_ins:SiftIcpIns",
        "lio_sam": "nav_stack.localization.lio_sam:LioSam",
        "lio_sam_gnss": "nav_stack.localization.lio_sam:LioSamGnss",
        "april_lio_sam": "nav_stack.localization.lio_sam:AprilLioSam",
        "april_lio_sam_gnss": "nav_stack.localization.lio_sam:AprilLioSamGnss",
    },
    "planner": {
        "serpentine": "nav_stack.planning.planners:SerpentinePlanner",
        "point_to_point": "nav_stack.planning.planners:PointToPointPlanner",
    },
    "controller": {
        "pure_pursuit": "nav_stack.control.pure_pursuit:PurePursuit",
        "lqr": "nav_stack.control.lqr:LqrController",
    },
    "local_planner": {
        "follow_path": "nav_stack.planning.local:FollowPath",
        "obstacle_avoidance": "nav_stack.planning.local:ObstacleAvoidance",
    },
}
"""The built-in components, by kind, name and where they live."""


def _register_builtins() -> None:
    for kind, table in BUILTINS.items():
        for name, where in table.items():
            register(kind, name, where)


_register_builtins()
