"""The ``cpf`` command: the composition root of the stack, a thin shell over typed functions
that tests call directly. It is the only package that imports every other one; ``cpf/`` (the
core) imports nothing above itself.

- ``cli.app``: the root command, the one place errors become one line on stderr and exit code 2
  (``command``), ``--quiet``, ``main``;
- ``cli.mission``: ``simulate``, ``launch``, ``gains``, ``channel``, ``sweep``;
- ``cli.services``: the processes a launch starts: ``router``, ``netem``, ``plant``, ``agent``;
- ``cli.gs``: the ground station (``gs record|replay|status|layout|disturb|links|report``);
- ``cli.secure``: ``secure init``.
"""

from cli.app import app, main, plain_usage
from cli import mission, services, gs, secure  # noqa: F401,E402  (each registers its commands)

plain_usage(app)

__all__ = ["app", "main"]
