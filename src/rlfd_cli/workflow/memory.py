"""Memory a command is about to need, estimated before it starts, against what it may use.

The budget is the smaller of the memory the system reports available (``MemAvailable``)
and the room left under this process's address-space limit (``RLIMIT_AS``), less a margin.
Estimates are deliberately generous: refusing with a clear message (exit 2) is better than
dying with MemoryError, or being killed, halfway through.
"""

from __future__ import annotations

import os
import resource

MARGIN = 0.8  # use at most this share of the budget
UNKNOWN = 1 << 62


def _meminfo_available() -> int:
    try:
        with open("/proc/meminfo", encoding="ascii") as handle:
            for line in handle:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return UNKNOWN


def _address_space_left() -> int:
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft == resource.RLIM_INFINITY:
        return UNKNOWN
    try:
        with open("/proc/self/status", encoding="ascii") as handle:
            for line in handle:
                if line.startswith("VmSize:"):
                    return max(0, soft - int(line.split()[1]) * 1024)
    except (OSError, ValueError, IndexError):
        pass
    return soft // 2


def budget_bytes() -> int:
    """Bytes this process may still allocate, with the margin taken off."""
    override = os.environ.get("RLFD_MEMORY_BUDGET_MB")  # for tests and constrained hosts
    if override:
        return int(float(override) * 2**20)
    return int(min(_meminfo_available(), _address_space_left()) * MARGIN)


def describe(n_bytes: float) -> str:
    if n_bytes >= 2**30:
        return f"{n_bytes / 2**30:.1f} GB"
    return f"{n_bytes / 2**20:.0f} MB"
