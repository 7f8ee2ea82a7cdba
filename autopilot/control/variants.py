"""Controllers by name: ``make_controller(name) -> Controller``.

Names: 'full', 'nonadaptive', 'linear' (the paper's appendix variants, ``sliding.py``) and the
baselines 'pid', 'lqr' (``pid.py``, ``lqr.py``).

To add a controller, either put an entry in ``_LAZY`` below (``name -> "module:factory"``, the
module is imported on first use, so this file works before the module exists) or call
``register_controller(name, factory)`` at run time.  A factory takes no argument and returns an
object satisfying ``interface.Controller``.
"""

from __future__ import annotations

import importlib
from typing import Callable, Dict, Tuple

from .interface import Controller
from .sliding import SlidingController

ControllerFactory = Callable[[], Controller]

# Built-in factories.
_REGISTRY: Dict[str, ControllerFactory] = {
    "full": lambda: SlidingController("full"),
    "nonadaptive": lambda: SlidingController("nonadaptive"),
    "linear": lambda: SlidingController("linear"),
}

# Baselines, imported lazily: name -> "module:zero-argument factory".
# >>> Baseline authors: edit these two lines if your module/factory names differ. <<<
_LAZY: Dict[str, str] = {
    "pid": "autopilot.control.pid:make_pid_controller",
    "lqr": "autopilot.control.lqr:make_lqr_controller",
}


def register_controller(name: str, factory: ControllerFactory) -> None:
    """Register (or replace) a controller factory under ``name``."""
    _REGISTRY[name] = factory


def _resolve_lazy(name: str) -> ControllerFactory | None:
    spec = _LAZY.get(name)
    if spec is None:
        return None
    module_name, _, attr = spec.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError:
        return None
    factory = getattr(module, attr, None)
    if factory is None:
        return None
    _REGISTRY[name] = factory
    return factory


def available_controllers() -> Tuple[str, ...]:
    """Names that ``make_controller`` can build right now (lazy ones only if importable)."""
    names = list(_REGISTRY)
    for name in _LAZY:
        if name not in _REGISTRY and _resolve_lazy(name) is not None:
            names.append(name)
    return tuple(names)


def make_controller(name: str) -> Controller:
    """The controller registered as ``name``; ``KeyError`` listing the known names otherwise."""
    factory = _REGISTRY.get(name) or _resolve_lazy(name)
    if factory is None:
        raise KeyError(
            f"unknown controller {name!r}; available: {', '.join(available_controllers())}"
        )
    return factory()
