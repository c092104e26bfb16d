"""One line describing the machine, for benchmark output and reports."""

from __future__ import annotations

import os
import platform


def cpu_model() -> str:
    """The CPU's model name (from /proc/cpuinfo on Linux), else what ``platform`` knows."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine_description() -> str:
    """CPU model, core count, Python, NumPy and PyTorch versions, and the GPU if there is one."""
    import numpy
    import torch

    parts = [
        f"CPU: {cpu_model()}",
        f"cores: {os.cpu_count()}",
        f"Python {platform.python_version()}",
        f"NumPy {numpy.__version__}",
        f"torch {torch.__version__} ({torch.get_num_threads()} thread{'s' if torch.get_num_threads() != 1 else ''})",
    ]
    parts.append(f"GPU: {torch.cuda.get_device_name(0)}" if torch.cuda.is_available() else "no GPU")
    return ", ".join(parts)
