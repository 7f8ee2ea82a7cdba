"""Controllers by name: ``make_controller(name) -> Controller``.

Names: 'full', 'nonadaptive', 'linear' (the paper's appendix variants, ``sliding.py``) and the
baselines 'pid', 'lqr' (``pid.py``, ``lqr.py``).  They are looked up in the one controller table,
``registry.CONTROLLERS`` (name -> class and the registry parameters that set its gains): add a
controller there.
"""

from __future__ import annotations

from .registry import available_controllers, make_controller

__all__ = ["available_controllers", "make_controller"]
