"""Bounds on the numbers a user gives: image sizes, counts, threads, and memory estimated before allocating.

A number that would make the package allocate more memory than the machine has, or start more
threads than it can run, is refused here with one line naming the option and the bound, before any
work: never an out-of-memory kill without a message, a ``MemoryError`` traceback or a crash.
"""

from __future__ import annotations

import os

from evstereo.config import ConfigError

#: The longest side of any image or sensor the package accepts, pixels (event cameras today: 1280).
MAX_IMAGE_SIDE = 8192
#: The most threads per available core that ``--threads`` / ``EVSTEREO_NUM_THREADS`` may ask for.
THREADS_PER_CORE = 4
#: The most frames one synthetic sequence may hold (10 Hz: about 28 hours).
MAX_FRAMES_PER_SEQUENCE = 1_000_000
#: The highest frame rate: frame times are whole microseconds, so a higher one repeats them.
MAX_RATE_HZ = 1e6
#: The most training steps a schedule may have (``train.max_steps``, ``--extend-to``), and so epochs
#: (``train.epochs``: an epoch makes at least one step).
MAX_STEPS = 10**9
#: The most sequences per split of a synthetic data set (``dataset.num_train_sequences``, ...).
MAX_SYNTHETIC_SEQUENCES = 100_000
#: The most worker processes (``data.num_workers``, ``preprocess --workers``, ``synth --workers``).
MAX_WORKERS = 64
#: The largest seed (``seed``, ``synth --seed``): NumPy's legacy seeding takes 32 bits.
MAX_SEED = 2**32 - 1
#: The largest multiple frames are padded to (``data.pad_multiple``; the model's own is 24).
MAX_PAD_MULTIPLE = 1024
#: The most channels of any layer of a model (``model.fpn_channels`` and the other widths; the
#: paper's widest is 256).
MAX_MODEL_WIDTH = 4096
#: The most of a model's repeated parts: layers, blocks, heads, sampling points, fusion stages.
MAX_MODEL_REPEATS = 64
#: The largest table of timestamps read whole (``--timestamps-file``, DSEC's ``timestamps.txt`` and
#: test csvs): about 3 million timestamps of 20 digits.
MAX_TIMESTAMPS_FILE_BYTES = 64 * 2**20
#: The largest calibration file read whole (YAML, or one of MVSEC's text rectify maps: 1.5 MB at
#: 260x346).
MAX_CALIBRATION_BYTES = 64 * 2**20


class LimitError(ConfigError):
    """A number beyond what the package accepts; the message names the option, the value and the bound."""


def available_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def available_memory_bytes() -> int | None:
    """The memory the kernel says can be allocated without swapping (``MemAvailable``), or None."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, AttributeError):
        return None


def check_image_size(height: int, width: int, what: str) -> tuple[int, int]:
    """``(height, width)`` as ints when both are whole numbers in ``[1, MAX_IMAGE_SIDE]``.

    Raises:
        LimitError: naming ``what`` (e.g. ``"--sensor-size"``) and the value.
    """
    try:
        h, w = int(height), int(width)
    except (TypeError, ValueError, OverflowError):
        raise LimitError(
            f"{what} must be two whole numbers (height width), got {height!r} {width!r}"
        ) from None
    if h != height or w != width or not (1 <= h <= MAX_IMAGE_SIDE and 1 <= w <= MAX_IMAGE_SIDE):
        raise LimitError(
            f"{what} must be two whole numbers of pixels from 1 to {MAX_IMAGE_SIDE}, got {height} {width}"
        )
    return h, w


def check_memory(needed_bytes: float, what: str) -> None:
    """Refuse work that needs more memory than the machine has available now.

    Args:
        needed_bytes: a lower bound of what the work allocates.
        what: the work and the numbers that size it, for the message.
    """
    available = available_memory_bytes()
    if available is not None and needed_bytes > available:
        raise LimitError(
            f"{what} needs at least {needed_bytes / 2**30:,.1f} GiB of memory, and "
            f"{available / 2**30:,.1f} GiB are available: choose a smaller size"
        )


def check_thread_count(value, what: str) -> int:
    """``value`` as an int when it is a whole number in ``[1, THREADS_PER_CORE * available cores]``.

    Raises:
        LimitError: naming ``what`` (``--threads``, ``EVSTEREO_NUM_THREADS``) and the value.
    """
    bound = THREADS_PER_CORE * available_cores()
    try:
        count = int(str(value).strip())
    except ValueError:
        raise LimitError(f"{what} must be a whole number of threads, got {value!r}") from None
    if not 1 <= count <= bound:
        raise LimitError(
            f"{what} must be from 1 to {bound} ({THREADS_PER_CORE} per available core), got {value}"
        )
    return count


def check_count(value: int, what: str, maximum: int, minimum: int = 1) -> int:
    """``value`` when it is a whole number in ``[minimum, maximum]``; else :class:`LimitError` naming ``what``."""
    if isinstance(value, bool) or not isinstance(value, int) or not minimum <= value <= maximum:
        raise LimitError(f"{what} must be a whole number from {minimum} to {maximum:,}, got {value}")
    return value
