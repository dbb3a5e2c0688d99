"""What the benchmarks print about the machine: timings on a shared 2-core VM mean little without it."""

from __future__ import annotations

import os


def load() -> str:
    """Load averages and the kernel's CPU pressure line (Linux), e.g. for before/after a run."""
    avg = " ".join(f"{v:.2f}" for v in os.getloadavg())
    try:
        with open("/proc/pressure/cpu") as f:
            pressure = f.readline().strip()
    except OSError:
        pressure = "n/a"
    return f"load average {avg}; cpu pressure: {pressure}"
