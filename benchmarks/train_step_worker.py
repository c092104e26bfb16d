"""One timing process of ``bench_engine.py --compare``: a revision's ``_Trainer`` on resident batches.

Run with ``PYTHONPATH`` at the revision's ``src`` folder, so that it imports that revision's
``evstereo``; the argument is a JSON object (``src``, ``data``, ``threads``, ``batches``,
``first_step``). It builds the trainer from the revision's ``configs/demo.yaml``, takes the first
``batches`` batches of its loader into memory, prints ``READY`` and then serves one command per
line of stdin: ``step`` runs one ``_Trainer._train_step`` on the next batch and prints
``STEP {json}`` (wall and CPU seconds); ``quit`` ends. The loss of the first step and the gradients
it left are saved to ``first_step`` for comparison. The parent alternates the steps of two such
processes, so the two revisions share every moment of the machine's load.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import sys
import tempfile
import time
from pathlib import Path

import torch


def main(spec: dict) -> None:
    import evstereo

    try:
        from evstereo.apps.demo import demo_config
        from evstereo.training.distributed import DistInfo
        from evstereo.training.run_dir import RunDirectory
        from evstereo.training.trainer import _Trainer
    except ImportError:  # revisions before the layered restructure
        from evstereo.engine.demo import demo_config
        from evstereo.engine.distributed import DistInfo
        from evstereo.engine.run_dir import RunDirectory
        from evstereo.engine.trainer import _Trainer

    if not Path(evstereo.__file__).resolve().is_relative_to(Path(spec["src"]).resolve()):
        raise RuntimeError(f"imported {evstereo.__file__}, not the revision under {spec['src']}")
    torch.set_num_threads(spec["threads"])
    config = demo_config()
    config = dataclasses.replace(config, data=dataclasses.replace(config.data, root=spec["data"]))
    try:  # revisions since the one-owner-per-parameter change fill in derived values here
        from evstereo.experiment.config import resolve
    except ImportError:
        pass
    else:
        config = resolve(config)
    with tempfile.TemporaryDirectory() as run_dir:
        info = DistInfo(0, 1, 0, torch.device("cpu"))
        trainer = _Trainer(config, RunDirectory(run_dir, writer=False), info)
        batches = list(itertools.islice(trainer._loader(), spec["batches"]))
        print("READY", flush=True)
        for line in sys.stdin:
            if line.strip() != "step":
                break
            start, cpu_start = time.perf_counter(), time.process_time()
            loss, _ = trainer._train_step(batches[trainer.step % len(batches)])
            wall, cpu = time.perf_counter() - start, time.process_time() - cpu_start
            if trainer.step == 0:
                grads = {name: p.grad.detach().clone() for name, p in trainer.model.named_parameters()}
                torch.save({"loss": loss, "grads": grads}, spec["first_step"])
            trainer.step += 1
            result = {"s": wall, "cpu_s": cpu, "threads": torch.get_num_threads()}
            print("STEP " + json.dumps(result), flush=True)


if __name__ == "__main__":
    main(json.loads(sys.argv[1]))
