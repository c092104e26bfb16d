"""The registry of benchmarks: name -> :class:`~evstereo.data.benchmark.StereoBenchmark`.

Adding a benchmark is one module under ``data/`` that builds its ``DATASET`` and one line of
:data:`REGISTRY` (``docs/architecture.md``, "Where to add"). ``data.dataset`` names one, or is
``auto``: the root's files say which (:func:`detect_benchmark`).
"""

from __future__ import annotations

import os
from pathlib import Path

from evstereo.config import quoted
from evstereo.data import dsec, m3ed, mvsec
from evstereo.data.benchmark import StereoBenchmark
from evstereo.data.config import DataConfig
from evstereo.data.errors import DatasetError

REGISTRY: dict[str, StereoBenchmark] = {
    dsec.DATASET.name: dsec.DATASET,
    mvsec.DATASET.name: mvsec.DATASET,
    m3ed.DATASET.name: m3ed.DATASET,
}
AUTO = "auto"
#: The benchmark of a root whose layout is none of the registered ones.
DEFAULT = dsec.DATASET.name
DATASET_CHOICES = (AUTO, *REGISTRY)


def get_benchmark(name: str) -> StereoBenchmark:
    """The registered benchmark ``name``.

    Raises:
        DatasetError: naming the unknown name and the known ones.
    """
    if name not in REGISTRY:
        raise DatasetError(
            f"data.dataset: unknown data set {quoted(name)}; known: {', '.join(DATASET_CHOICES)}"
        )
    return REGISTRY[name]


def detect_benchmark(root: str | os.PathLike) -> StereoBenchmark:
    """The benchmark whose layout ``root`` has; DSEC's when none fits (or the root is missing), so
    that its errors name the folder a DSEC-layout root lacks.

    Raises:
        DatasetError: the root fits more than one layout.
    """
    root = Path(root)
    found = [benchmark for benchmark in REGISTRY.values() if root.is_dir() and benchmark.detect(root)]
    if len(found) > 1:
        names = ", ".join(benchmark.name for benchmark in found)
        raise DatasetError(f"{root}: fits the layouts of {names}; say which with --dataset or data.dataset")
    return found[0] if found else REGISTRY[DEFAULT]


def resolve_benchmark(config: DataConfig) -> StereoBenchmark:
    """The benchmark of ``config``: ``config.dataset`` by name, or detected from ``config.root``."""
    if config.dataset != AUTO:
        return get_benchmark(config.dataset)
    if not config.root:
        raise DatasetError("data.root is not set: give the data set's root folder")
    return detect_benchmark(config.root)
