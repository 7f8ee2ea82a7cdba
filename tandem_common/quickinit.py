"""A quicker ``__init__`` for the frozen dataclasses a frame makes (``@quick_init`` under ``@dataclass``).

A frozen dataclass's generated ``__init__`` sets each field with ``object.__setattr__(self,
name, value)``: a lookup and a call per field, about 0.1 us each, and an in-process frame makes
some ten such objects with 60-odd fields (the state estimate and the truth, the sensor frame,
the reference, the controller's output, the simulator's frame and IMU sample). ``quick_init``
replaces that ``__init__`` with one that stores the fields directly: through each slot's own
descriptor (``slots=True``) or into the instance's ``__dict__`` (without slots), about half the
cost. Everything else stays the dataclass's: the fields, their order and defaults, keyword
arguments, ``replace``, equality, hashing, ``repr``, and assignment still raises
``FrozenInstanceError``.

Only plain classes are taken: every field in ``__init__``, no ``default_factory``, no
``InitVar``, no keyword-only fields, no ``__post_init__``, no inheritance from another
dataclass. Anything else is refused at import (``TypeError``), so that the quick ``__init__``
never means less than the generated one.
"""
from __future__ import annotations

import dataclasses
import inspect


def quick_init(cls):
    """Give the frozen dataclass ``cls`` the quick ``__init__`` (module docstring); returns ``cls``."""
    if not dataclasses.is_dataclass(cls) or not cls.__dataclass_params__.frozen:
        raise TypeError(f"quick_init: {cls.__name__} is not a frozen dataclass")
    if hasattr(cls, "__post_init__"):
        raise TypeError(f"quick_init: {cls.__name__} has a __post_init__")
    if any(dataclasses.is_dataclass(b) for b in cls.__mro__[1:]):
        raise TypeError(f"quick_init: {cls.__name__} inherits from a dataclass")
    fields = dataclasses.fields(cls)
    generated = list(inspect.signature(cls.__init__).parameters)[1:]
    if generated != [f.name for f in fields]:       # an InitVar: a parameter that is not a field
        raise TypeError(f"quick_init: {cls.__name__}: __init__ takes {generated}, not its fields (an InitVar?)")
    for f in fields:
        if not f.init or f.kw_only or f.default_factory is not dataclasses.MISSING:
            raise TypeError(f"quick_init: {cls.__name__}.{f.name}: only plain fields (init, positional, "
                            "no default_factory)")
    names = [f.name for f in fields]
    scope: dict = {}
    params = []
    for i, f in enumerate(fields):
        if f.default is dataclasses.MISSING:
            params.append(f.name)
        else:
            scope[f"_d{i}"] = f.default
            params.append(f"{f.name}=_d{i}")
    slotted = "__slots__" in cls.__dict__
    if slotted:
        for i, n in enumerate(names):
            scope[f"_s{i}"] = cls.__dict__[n].__set__       # the slot's member descriptor
        body = [f"    _s{i}(self, {n})" for i, n in enumerate(names)]
    else:
        for n in names:     # a data descriptor of that name on the class would be bypassed: refuse
            if hasattr(type(getattr(cls, n, None)), "__set__"):
                raise TypeError(f"quick_init: {cls.__name__}.{n} is a descriptor on the class")
        body = ["    d = self.__dict__"] + [f"    d[{n!r}] = {n}" for n in names]
    src = f"def __init__(self, {', '.join(params)}):\n" + ("\n".join(body) if body else "    pass") + "\n"
    exec(src, scope)     # noqa: S102 - source built from the class's own field names
    init = scope["__init__"]
    init.__qualname__ = f"{cls.__qualname__}.__init__"
    init.__module__ = cls.__module__
    init.__doc__ = cls.__init__.__doc__
    cls.__init__ = init
    return cls
