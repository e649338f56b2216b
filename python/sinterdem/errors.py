"""One exception hierarchy for sinterdem. The compiled core raises these by name.

Every message names the parameter (or file and key) at fault and the allowed range.
"""


class SinterdemError(Exception):
    """Base of every error sinterdem raises on purpose."""


class ParameterError(SinterdemError, ValueError):
    """A parameter outside its allowed range (the message names it and the range)."""


class TimeStepError(ParameterError):
    """dt above the stability limit (dt > t_c/10 without allow_large_dt)."""


class ConfigError(ParameterError):
    """A config file with an unknown key, a wrong type, a missing or out-of-range value."""


class UnstableError(SinterdemError, RuntimeError):
    """The run stopped: NaN or a particle leaving the domain (names the particle and step)."""


class RestartError(SinterdemError, OSError):
    """A restart file that is not ours, truncated or corrupt; nothing was loaded."""


class StateError(SinterdemError, RuntimeError):
    """A request that does not fit the current state (array sizes, indices)."""


class InternalError(SinterdemError, RuntimeError):
    """A bug in sinterdem's core (a caught panic). Please report it."""


__all__ = [
    "SinterdemError",
    "ParameterError",
    "TimeStepError",
    "ConfigError",
    "UnstableError",
    "RestartError",
    "StateError",
    "InternalError",
]
