"""A Dask worker preload (``LocalCluster(preload=[...])``): the embedded cluster's worker
processes end with the sweep that started them, even when that process is killed outright
(SIGKILL leaves no chance to close the cluster). Linux: PR_SET_PDEATHSIG sends SIGTERM to the
worker when its parent goes; elsewhere nothing is set."""

from __future__ import annotations

import ctypes
import os
import signal
import sys

PR_SET_PDEATHSIG = 1


def dask_setup(worker=None) -> None:
    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    except (OSError, AttributeError):
        return
    if os.getppid() == 1:           # the parent went before the signal was armed
        os.kill(os.getpid(), signal.SIGTERM)
