"""Errors of cpf. Each says what failed; the CLI prints one line and exits with code 2.

    CpfError
     ├── ConfigError(ValueError)        a scenario or vehicle file, or a CLI argument, is invalid
     │    ├── ScenarioError             the scenario file (key and reason in the message)
     │    └── VehicleFileError          the vehicle file
     ├── SingularityError(ValueError)   the PF law's Δ can become singular on this mission
     ├── GraphError(ValueError)         a communication graph is unusable (e.g. disconnected)
     └── RouterUnreachable(ConnectionError)  no Zenoh router answered on the endpoints (named)
"""


class CpfError(Exception):
    """Base of every error cpf raises on purpose."""


class ConfigError(CpfError, ValueError):
    """A configuration value is invalid; the message names the key and the reason."""


class ScenarioError(ConfigError):
    """The scenario file is invalid."""


class VehicleFileError(ConfigError):
    """The vehicle file is invalid."""


class SingularityError(CpfError, ValueError):
    """The non-singularity condition of the PF law fails (numbers in the message)."""


class GraphError(CpfError, ValueError):
    """A communication graph cannot be used for what was asked."""


class RouterUnreachable(CpfError, ConnectionError):
    """No Zenoh router answered on the endpoints (the message names them) within the retry time."""
