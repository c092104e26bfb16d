"""Run by ``torchrun --nproc_per_node 2`` from tests/test_training_ddp_failures.py (not a test module).

``budget RUN_DIR OUT_DIR OVERRIDES...``: train configs/tiny.yaml with a time budget, each process
on its own clock (a fake one, advancing 20 % faster on rank 1, so the processes measure different
speeds), and save each process's weights, step counts and torch RNG state to ``OUT_DIR/rank<r>.pt``.

``rng OUT_DIR``: each process seeds its own RNGs, the checkpoint of the trainer's helpers gathers
them, each process draws, restores its states from the file and draws again; saves both draws.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path


def rank() -> int:
    return int(os.environ["RANK"])  # set by torchrun


class FakeClock:
    """``time.perf_counter`` advancing a fixed step per call: the same run-to-run, faster on rank 1."""

    def __init__(self, step: float):
        self.now, self.step = 1000.0, step

    def __call__(self) -> float:
        self.now += self.step
        return self.now


def budget(run_dir: str, out_dir: str, *overrides: str) -> None:
    import types

    import torch

    from evstereo.experiment.config import load_experiment
    from evstereo.training import trainer

    clock = FakeClock(0.1 * (1.2 if rank() == 1 else 1.0))
    trainer.time = types.SimpleNamespace(perf_counter=clock)  # the trainer's clock only
    run_clock = trainer._RunClock
    trainer._RunClock = lambda first_step: run_clock(first_step, start=clock(), window_start=clock())

    run = trainer._Trainer.run

    def run_and_keep(self, resume):
        result = run(self, resume)
        state = {
            "model": self.model.state_dict(),
            "steps": result.steps,
            "total_steps": self.total_steps,
            "stopped": str(result.stopped_because),
            "rng": torch.get_rng_state(),
        }
        torch.save(state, Path(out_dir) / f"rank{rank()}.pt")
        return result

    trainer._Trainer.run = run_and_keep
    config_path = Path(__file__).resolve().parents[1] / "configs" / "tiny.yaml"
    trainer.train(load_experiment(config_path, list(overrides)), run_dir)


def rng(out_dir: str) -> None:
    import random

    import numpy as np
    import torch

    from evstereo.experiment.checkpoint import (
        load_checkpoint,
        restore_rng_states,
        rng_states,
        save_checkpoint,
    )
    from evstereo.training.distributed import gather_objects, init_distributed, shutdown_distributed

    info = init_distributed("cpu")
    torch.manual_seed(100 + rank())
    random.seed(100 + rank())
    np.random.seed(100 + rank())  # noqa: NPY002
    path = Path(out_dir) / "c.pt"
    model = torch.nn.Linear(1, 1)  # its initialisation draws: before the states are taken
    states = gather_objects([rng_states()], info)
    if info.is_main:
        save_checkpoint(path, config={}, model=model, rng=states)
    torch.distributed.barrier()

    def draw():
        return torch.cat([torch.rand(4), torch.tensor([random.random(), np.random.random()])])  # noqa: NPY002

    expected = draw()
    restore_rng_states(load_checkpoint(path)["rng"], path, info.rank, info.world_size)
    torch.save({"expected": expected, "restored": draw()}, Path(out_dir) / f"rng{rank()}.pt")
    shutdown_distributed(info)


if __name__ == "__main__":
    {"budget": budget, "rng": rng}[sys.argv[1]](*sys.argv[2:])
