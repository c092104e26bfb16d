"""The run directory: resolved config, JSONL metrics, TensorBoard events and checkpoints.

RUN_DIR/config.yaml            the resolved experiment config
RUN_DIR/metrics.jsonl          one JSON object per line: {"kind": "train" | "val", "step": ..., ...}
RUN_DIR/tensorboard/           TensorBoard event files (when the tensorboard package is installed;
                               without it the run is the same, less these files, and says nothing:
                               ``evstereo train`` names the missing package in its closing line)
RUN_DIR/checkpoints/last.pt    the newest checkpoint (every epoch, and every N steps if asked)
RUN_DIR/checkpoints/best.pt    the checkpoint with the lowest validation MAE
RUN_DIR/checkpoints/epoch_NNN.pt   per-epoch checkpoints, with train.keep_epoch_checkpoints
RUN_DIR/.lock                  held (fcntl.flock) by the process training in the folder; holds its PID

Non-finite numbers are written to metrics.jsonl as ``null``: every line is standard JSON.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable
from pathlib import Path

from evstereo.errors import EvstereoError
from evstereo.io_utils import (
    append_text,
    atomic_write_text,
    json_text,
    make_folder_inside,
    refuse_links_below,
    refuse_non_regular,
    remove_leftover_temporaries,
)
from evstereo.locking import FolderLock


class RunDirectory:
    """Paths of a run and its metric writers (only the main process writes)."""

    def __init__(self, root: str | os.PathLike, writer: bool = True):
        self.root = Path(root)
        self.config = self.root / "config.yaml"
        self.metrics = self.root / "metrics.jsonl"
        self.checkpoints = self.root / "checkpoints"
        self.last = self.checkpoints / "last.pt"
        self.best = self.checkpoints / "best.pt"
        self.tensorboard = self.root / "tensorboard"
        self._writer = writer
        self._tensorboard = None
        self.lock = FolderLock(self.root, "another evstereo train")

    def epoch_checkpoint(self, epoch: int) -> Path:
        return self.checkpoints / f"epoch_{epoch:03d}.pt"

    def holds_run(self) -> bool:
        """Whether a run started here (its config, metrics or a checkpoint exist)."""
        return self.config.exists() or self.metrics.exists() or self.last.exists()

    def check_layout(self) -> None:
        """Refuse, before anything is written, a link (or a file) where the run writes a folder,
        and a link, FIFO or device where it writes a file: what it writes stays inside the folder."""
        for folder in (self.checkpoints, self.tensorboard):
            refuse_links_below(self.root, folder)
        for path in (self.config, self.metrics, self.last, self.best):
            refuse_non_regular(path)

    def open(self) -> None:
        """Create the folders, remove what a killed run left half-written, start TensorBoard.

        Call it while holding :attr:`lock`.
        """
        if not self._writer:
            return
        make_folder_inside(self.root, self.checkpoints)  # a link there would take the checkpoints elsewhere
        remove_leftover_temporaries(self.checkpoints, ["*.pt"])
        remove_leftover_temporaries(self.root, (self.config.name, self.metrics.name))
        if tensorboard_installed():
            from torch.utils.tensorboard import SummaryWriter

            self._tensorboard = SummaryWriter(str(make_folder_inside(self.root, self.tensorboard)))

    def log(self, record: dict) -> None:
        """Append one record to metrics.jsonl (flushed at once) and its numbers to TensorBoard."""
        if not self._writer:
            return
        line = json_text(record)
        append_text(self.metrics, line + "\n")
        if self._tensorboard is not None:
            kind, step = record.get("kind", "train"), int(record.get("step", 0))
            for key, value in record.items():
                if (
                    key not in ("kind", "step", "epoch")
                    and isinstance(value, (int, float))
                    and math.isfinite(value)
                ):
                    self._tensorboard.add_scalar(f"{kind}/{key}", value, step)
            self._tensorboard.flush()

    def keep_records(self, keep: Callable[[dict], bool]) -> None:
        """Rewrite metrics.jsonl (atomically) with only the records ``keep`` accepts: on resume, those
        the restored checkpoint covers, so that the steps run again are not recorded twice."""
        if not self._writer:
            return
        kept = [record for record in read_metrics(self.metrics) if keep(record)]
        atomic_write_text(self.metrics, "".join(json_text(record) + "\n" for record in kept))

    def close(self) -> None:
        if self._tensorboard is not None:
            self._tensorboard.close()
            self._tensorboard = None


def tensorboard_installed() -> bool:
    """Whether TensorBoard's writer can be imported (the optional ``tensorboard`` package is
    installed): runs then also write TensorBoard events."""
    try:
        import torch.utils.tensorboard  # noqa: F401
    except ImportError:
        return False
    return True


class MetricsFileError(EvstereoError, ValueError):
    """A metrics.jsonl line that is not a JSON record."""


def read_metrics(path: str | os.PathLike) -> list[dict]:
    """The records of a metrics.jsonl (empty when the file does not exist). A last line without
    its newline that does not parse, what a write cut short by a full disk or a kill leaves, is left out.

    Raises:
        MetricsFileError: naming the file and line of any other line that is not a JSON object.
    """
    path = Path(path)
    if not path.is_file():
        return []
    text = path.read_text(encoding="utf-8", errors="replace")
    lines = text.split("\n")
    records = []
    for number, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
        except ValueError as exc:
            if number == len(lines):  # no newline after it: its write did not finish
                break
            raise MetricsFileError(f"{path}:{number}: not a JSON record ({exc})") from None
        if not isinstance(record, dict):
            raise MetricsFileError(f"{path}:{number}: not a JSON object")
        records.append(record)
    return records
