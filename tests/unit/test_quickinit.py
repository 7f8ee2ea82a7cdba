"""tandem_common.quickinit: the quick __init__ of the frame's frozen dataclasses means what the
generated one means (fields, defaults, keywords, replace, equality, frozen), and refuses the
dataclasses it could not stand in for."""
import dataclasses
from dataclasses import InitVar, dataclass, field

import pytest

from autopilot.control.interface import ControlOutput, Reference, VehicleState
from autopilot.link.hil import HilInput
from autopilot.messages import PlantEstimate, SensorFrame
from simulator.sensors import BaroSample, GpsFix, ImuSample
from simulator.session import Frame
from tandem_common.quickinit import quick_init


def _twin(cls):
    """The same class with dataclass's own generated __init__ (a fresh dataclass of its fields)."""
    params = cls.__dataclass_params__
    spec = [(f.name, f.type, field() if f.default is dataclasses.MISSING else field(default=f.default))
            for f in dataclasses.fields(cls)]
    return dataclasses.make_dataclass(cls.__name__ + "Generated", spec, frozen=params.frozen,
                                      slots="__slots__" in cls.__dict__)


@pytest.mark.parametrize("cls", [VehicleState, Reference, ControlOutput, SensorFrame, PlantEstimate, HilInput,
                                 Frame, ImuSample, BaroSample, GpsFix])
def test_the_frames_types_construct_as_their_generated_init_does(cls):
    assert cls.__init__.__qualname__ == f"{cls.__qualname__}.__init__"
    twin = _twin(cls)
    fields = dataclasses.fields(cls)
    required = [f for f in fields if f.default is dataclasses.MISSING]
    args = [float(i) + 0.5 for i in range(len(required))]
    a, b = cls(*args), twin(*args)
    assert dataclasses.astuple(a) == dataclasses.astuple(b)           # defaults filled in the same way
    kw = {f.name: v for f, v in zip(required, args)}
    assert cls(**kw) == a and dataclasses.replace(a) == a
    everything = {f.name: -float(i) for i, f in enumerate(fields)}
    assert dataclasses.astuple(cls(**everything)) == dataclasses.astuple(twin(**everything))
    assert dataclasses.astuple(cls(*everything.values())) == tuple(everything.values())
    assert hash(a) == hash(cls(*args)) and repr(a).split("(", 1)[1] == repr(b).split("(", 1)[1]
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(a, fields[0].name, 1.0)
    with pytest.raises(TypeError):
        cls(*args, *([0.0] * (len(fields) - len(required) + 1)))     # one argument too many
    if required:
        with pytest.raises(TypeError):
            cls(*args[:-1])                                          # one missing


def test_what_it_cannot_stand_in_for_is_refused():
    @dataclass
    class NotFrozen:
        a: float
    with pytest.raises(TypeError, match="not a frozen dataclass"):
        quick_init(NotFrozen)

    @dataclass(frozen=True)
    class Post:
        a: float
        def __post_init__(self):
            pass
    with pytest.raises(TypeError, match="__post_init__"):
        quick_init(Post)

    @dataclass(frozen=True)
    class Factory:
        a: list = field(default_factory=list)
    with pytest.raises(TypeError, match="plain fields"):
        quick_init(Factory)

    @dataclass(frozen=True)
    class KwOnly:
        a: float = field(kw_only=True, default=0.0)
    with pytest.raises(TypeError, match="plain fields"):
        quick_init(KwOnly)

    @dataclass(frozen=True)
    class WithInitVar:
        a: float
        b: InitVar[float] = 0.0
    with pytest.raises(TypeError, match="InitVar"):
        quick_init(WithInitVar)

    @dataclass(frozen=True)
    class Base:
        a: float
    @dataclass(frozen=True)
    class Derived(Base):
        b: float
    with pytest.raises(TypeError, match="inherits"):
        quick_init(Derived)
