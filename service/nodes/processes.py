"""Child processes that die with their parent: the Rerun server or viewer, and the nodes of `nutmon up`.

Each child runs in its own process group (so it can be stopped with everything it started) and gets
SIGTERM from the kernel when its parent dies, even by SIGKILL (Linux: PR_SET_PDEATHSIG).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import subprocess
import sys
from collections.abc import Callable
from typing import Any

from nutmon.schemas.errors import UsageError

__all__ = ["has_display", "parent_death_signal", "rerun_cli", "start_child", "stop_child"]


def has_display() -> bool:
    """Whether a native viewer can open a window here."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")) or sys.platform == "darwin"


def rerun_cli() -> str:
    """The rerun binary itself: the `rerun` script is a Python wrapper that would leave its child (the
    server) running if only the wrapper were stopped."""
    try:
        import rerun_cli as _rerun_cli

        exe = os.path.join(os.path.dirname(_rerun_cli.__file__), "rerun")
        if os.access(exe, os.X_OK):
            return exe
    except ImportError:
        pass
    exe = shutil.which("rerun", path=os.path.dirname(sys.executable)) or shutil.which("rerun")
    if exe is None:
        raise UsageError(["the `rerun` command (from rerun-sdk) was not found"], "nutmon view")
    return exe


def parent_death_signal() -> Callable[[], object] | None:
    """A pre-exec hook for Linux: SIGTERM when the parent dies. prctl is looked up here, in the parent:
    the hook itself only makes the one call."""
    if not sys.platform.startswith("linux"):
        return None
    import ctypes

    prctl = ctypes.CDLL(None, use_errno=True).prctl
    pr_set_pdeathsig, sigterm = 1, int(signal.SIGTERM)
    parent = os.getpid()

    def hook() -> None:
        prctl(pr_set_pdeathsig, sigterm)
        # a parent that died between the fork and the prctl sent no signal, and never will: go now
        if os.getppid() != parent:
            os._exit(1)

    return hook


def start_child(cmd: list[str], **popen: Any) -> subprocess.Popen:
    """`cmd` as a child in its own process group, gone with this process."""
    return subprocess.Popen(cmd, start_new_session=True, preexec_fn=parent_death_signal(), **popen)


def stop_child(proc: subprocess.Popen, timeout: float = 10.0, sig: int = signal.SIGTERM) -> None:
    """`sig` to the child's whole process group, then SIGKILL if it does not go within `timeout` s."""
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, sig)
    try:
        proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
