"""sinterdem: Discrete Element Method for cohesive, sintering and self-healing particulate
solids, with Luding's elasto-plastic adhesive contact law. SI units throughout.

Start with `Material`, `Simulation` and the protocols in `sinterdem.protocols`; the contact
law alone is in `sinterdem.contact`.
"""
from . import _core
from .errors import (
    ConfigError,
    InternalError,
    ParameterError,
    RestartError,
    SinterdemError,
    StateError,
    TimeStepError,
    UnstableError,
)
from .material import Material
from .simulation import After, CosineRamp, Fixed, Linear, Periodic, Servo, Simulation, Wall, When
from . import contact, packing, writers  # noqa: E402

__version__ = _core.__version__

__all__ = [
    "Material",
    "Simulation",
    "Wall",
    "Fixed",
    "Linear",
    "CosineRamp",
    "Servo",
    "Periodic",
    "After",
    "When",
    "contact",
    "writers",
    "packing",
    "SinterdemError",
    "ParameterError",
    "TimeStepError",
    "ConfigError",
    "UnstableError",
    "RestartError",
    "StateError",
    "InternalError",
]
