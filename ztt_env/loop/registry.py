"""Controllers by name: the entry-point group through which the env finds a base controller.

The env takes its base controller as an object (any
:class:`ztt_env.loop.controller.Controller`) or as a name. Names are resolved
through the Python entry-point group :data:`ENTRY_POINT_GROUP`, so that this
layer names no package above it: the project registers its own controllers
there in ``pyproject.toml`` (the paper's controllers, each built with its
default gains), and a package of yours can register more the same way::

    [project.entry-points."ztt.controllers"]
    my_law = "my_package.my_module:MyController"

A registered object is called as ``obj(None, dt)`` (gains ``None``: its
defaults) and must return a :class:`~ztt_env.loop.controller.Controller`.
:func:`register_controller` registers one in the running process, beside the
entry points (a script's or a notebook's law, a test's).
"""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache
from importlib.metadata import EntryPoint, entry_points
from typing import Any

from ztt_env.loop.controller import Controller
from ztt_env.params import DEFAULT_DT, DT_TOLERANCE
from ztt_env.validation import check_choice

__all__ = ["ENTRY_POINT_GROUP", "controller_names", "normalise_name", "controller_by_name",
           "resolve_controller", "register_controller", "registered_factory"]

#: The entry-point group of controllers known by name.
ENTRY_POINT_GROUP = "ztt.controllers"


#: Controllers registered in this process (:func:`register_controller`), by name.
_IN_PROCESS: dict[str, Callable[..., Controller]] = {}


@lru_cache(maxsize=1)
def _entry_points() -> dict[str, EntryPoint]:
    return {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP)}


def _registered() -> dict[str, Any]:
    return {**_entry_points(), **_IN_PROCESS}


def register_controller(name: str, factory: Callable[..., Controller]) -> None:
    """Register a controller by name in this process, beside the entry points.

    Parameters
    ----------
    name : str
        Its name (lower case, ``_`` for ``-``); it shadows an entry point of the
        same name.
    factory : callable
        Called as ``factory(gains, dt)`` (``gains=None``: its defaults); returns a
        :class:`~ztt_env.loop.controller.Controller`. A Controller class is one.

    Raises
    ------
    ValueError
        On a factory that is not callable.
    """
    if not callable(factory):
        raise ValueError(f"factory={factory!r} for controller {name!r} must be callable")
    _IN_PROCESS[normalise_name(name)] = factory


def registered_factory(name: str) -> Callable[..., Controller]:
    """Return the factory registered under ``name`` (an entry point's object, loaded).

    Raises
    ------
    ValueError
        On a name that is not registered (the message lists the allowed ones).
    """
    key = normalise_name(name)
    reg = _registered()
    check_choice("controller", key, sorted(reg))
    obj = reg[key]
    return obj.load() if isinstance(obj, EntryPoint) else obj


def controller_names() -> list[str]:
    """Return the names of the registered controllers, sorted."""
    return sorted(_registered())


def normalise_name(name: str) -> str:
    """Return a controller name in its registered spelling (lower case, ``-`` as ``_``)."""
    return str(name).lower().replace("-", "_")


def controller_by_name(name: str, dt: float = DEFAULT_DT) -> Controller:
    """Build the registered controller ``name`` with its default gains.

    Parameters
    ----------
    name : str
        A name of :func:`controller_names` (``"my-law"`` is ``"my_law"``).
    dt : float
        Sample period [s].

    Raises
    ------
    ValueError
        On a name that is not registered (the message lists the allowed ones),
        or a registered object that does not build a Controller.
    """
    key = normalise_name(name)
    reg = _registered()
    if not reg:
        raise ValueError(f"no controller is registered under the entry-point group "
                         f"{ENTRY_POINT_GROUP!r}: install the package (pip install -e .)")
    ctrl = registered_factory(key)(None, dt)
    if not isinstance(ctrl, Controller):
        raise ValueError(f"entry point {key!r} of {ENTRY_POINT_GROUP!r} built "
                         f"{type(ctrl).__name__}, not a Controller")
    return ctrl


def resolve_controller(ctrl: Any, dt: float) -> Controller:
    """Return ``ctrl`` if it is a Controller of sample period ``dt``, else build it by name.

    Raises
    ------
    ValueError
        On a controller of another ``dt`` or an unknown name.
    """
    if isinstance(ctrl, Controller):
        if abs(ctrl.dt - dt) > DT_TOLERANCE:
            raise ValueError(f"base_controller dt={ctrl.dt!r} s differs from the plant's "
                             f"dt={dt!r} s; build it with dt={dt!r}")
        return ctrl
    if not isinstance(ctrl, str):
        raise ValueError(f"base_controller={ctrl!r} must be a Controller or one of the names "
                         f"{', '.join(controller_names())}")
    return controller_by_name(ctrl, dt)
