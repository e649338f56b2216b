"""sinterdem: Discrete Element Method for cohesive, sintering and self-healing particulate
solids, with Luding's elasto-plastic adhesive contact law. SI units throughout.

Start with `Material`, `Simulation` and the protocols in `sinterdem.protocols`; the contact
law alone is in `sinterdem.contact`.
"""
import importlib
import importlib.util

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

# The rest is imported on first use (PEP 562), so that `import sinterdem.cli` is quick and a
# Ctrl-C while numpy and the compiled core load reaches the command line's handler.
_LAZY = {
    "Material": ".material",
    **{name: ".simulation" for name in ("After", "CosineRamp", "Fixed", "Linear", "Periodic", "Servo",
                                        "Simulation", "Wall", "When")},
}


def __getattr__(name):
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name], __name__), name)
    elif name == "__version__":
        value = importlib.import_module("._core", __name__).__version__
    elif not name.startswith("__") and importlib.util.find_spec(f"{__name__}.{name}") is not None:
        value = importlib.import_module("." + name, __name__)  # a submodule: sd.io, sd.contact, ...
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__) | {"__version__"})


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
