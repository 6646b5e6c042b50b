"""A process that ``cpf launch`` started ends with its launcher, however the launcher ends.

The launcher (``deploy.launcher.Supervisor``) puts its pid in ``$CPF_LAUNCHER_PID`` for its
children; each ``cpf`` process calls :func:`die_with_launcher` first thing (``cli.app.main``),
after exec, so nothing runs between fork and exec. Without it a launcher killed by SIGKILL or
aborted inside Zenoh left its children running, the router on its port (the next launch there
was refused as "stale launch?").
"""

from __future__ import annotations

import os
import signal
import sys
from collections.abc import MutableMapping

LAUNCHER_PID_ENV = "CPF_LAUNCHER_PID"
PR_SET_PDEATHSIG = 1                  # linux/prctl.h


def die_with_launcher(environ: MutableMapping[str, str] | None = None) -> None:
    """SIGTERM to this process when its launcher (``$CPF_LAUNCHER_PID``, its parent) dies:
    Linux ``prctl(PR_SET_PDEATHSIG)``; elsewhere, or without the variable, nothing. The
    variable is taken out of the environment, so what this process starts is not tied to the
    launcher."""
    environ = os.environ if environ is None else environ
    pid = environ.pop(LAUNCHER_PID_ENV, "")
    if not pid.isdigit() or not sys.platform.startswith("linux"):
        return
    import ctypes

    ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM))
    if os.getppid() != int(pid):        # the launcher died before the call above
        os.kill(os.getpid(), signal.SIGTERM)
