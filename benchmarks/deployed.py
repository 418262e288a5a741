"""Run a benchmark the way the installed service runs: under the systemd unit's
``MemoryDenyWriteExecute`` setting (``systemd/synthair-companion.service``).

With ``=yes`` (shipped) the kernel's ``PR_SET_MDWE`` (Linux >= 6.3; the same refusal
systemd enforces by a seccomp filter) is set on this process before the package is
imported, so the benchmark measures what the service can run there: the kernels
compiled ahead of time (``synthair kernels --build``, run by ``make bench``), or plain
Python where that module is not built; no JIT. With ``=no`` numba's JIT may run too.
Call :func:`restrict_as_the_unit` first thing in a benchmark's ``main``-module top
level, before importing the package.
"""

from __future__ import annotations

import ctypes
import re
import sys
from pathlib import Path

UNIT = Path(__file__).resolve().parents[1] / "systemd" / "synthair-companion.service"
#: prctl(2) PR_SET_MDWE and PR_MDWE_REFUSE_EXEC_GAIN
_PR_SET_MDWE, _REFUSE_EXEC_GAIN = 65, 1


def unit_denies_write_execute(unit: Path = UNIT) -> bool:
    """The unit's last ``MemoryDenyWriteExecute=`` (systemd's default: no)."""
    values = re.findall(r"^MemoryDenyWriteExecute=(\S+)", unit.read_text(), re.M)
    return bool(values) and values[-1].lower() in ("yes", "true", "1", "on")


def restrict_as_the_unit() -> str:
    """Apply the unit's MemoryDenyWriteExecute to this process; what it is, for the
    report. Exits if the unit asks for it and this kernel cannot (no PR_SET_MDWE)."""
    if "synthair_companion" in sys.modules:
        raise RuntimeError("restrict_as_the_unit() must run before the package is imported")
    if not unit_denies_write_execute():
        return "MemoryDenyWriteExecute=no (kernels: ahead of time, else numba's JIT)"
    if ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_MDWE, _REFUSE_EXEC_GAIN, 0, 0, 0):
        sys.exit("the unit sets MemoryDenyWriteExecute=yes, and this kernel has no "
                 "PR_SET_MDWE (Linux >= 6.3) to measure under it")
    return "MemoryDenyWriteExecute=yes (kernels: ahead of time, else plain Python)"
