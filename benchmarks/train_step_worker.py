"""One timing process of ``bench_engine.py --compare``: a revision's ``_Trainer`` on resident batches.

Run with ``PYTHONPATH`` at the revision's ``src`` folder, so that it imports that revision's
``evstereo``; the argument is a JSON object (``src``, ``data``, ``threads``, ``batches``, ``steps``,
``first_step``). Prints one ``RESULT {json}`` line: median wall and CPU seconds per step. The loss
of the first step and the gradients it left are saved to ``first_step`` for comparison.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch

WARMUP_STEPS = 3


def main(spec: dict) -> None:
    import evstereo
    from evstereo.engine.demo import demo_config
    from evstereo.engine.distributed import DistInfo
    from evstereo.engine.run_dir import RunDirectory
    from evstereo.engine.trainer import _Trainer

    if not Path(evstereo.__file__).resolve().is_relative_to(Path(spec["src"]).resolve()):
        raise RuntimeError(f"imported {evstereo.__file__}, not the revision under {spec['src']}")
    torch.set_num_threads(spec["threads"])
    config = demo_config()
    config = dataclasses.replace(config, data=dataclasses.replace(config.data, root=spec["data"]))
    with tempfile.TemporaryDirectory() as run_dir:
        info = DistInfo(0, 1, 0, torch.device("cpu"))
        trainer = _Trainer(config, RunDirectory(run_dir, writer=False), info)
        batches = list(itertools.islice(trainer._loader(), spec["batches"]))
        times, cpu_times = [], []
        for index in range(WARMUP_STEPS + spec["steps"]):
            start, cpu_start = time.perf_counter(), time.process_time()
            loss, _ = trainer._train_step(batches[index % len(batches)])
            trainer.step += 1
            times.append(time.perf_counter() - start)
            cpu_times.append(time.process_time() - cpu_start)
            if index == 0:
                grads = {name: p.grad.detach().clone() for name, p in trainer.model.named_parameters()}
                torch.save({"loss": loss, "grads": grads}, spec["first_step"])
    result = {
        "s_per_step": statistics.median(times[WARMUP_STEPS:]),
        "cpu_s_per_step": statistics.median(cpu_times[WARMUP_STEPS:]),
        "threads": torch.get_num_threads(),
    }
    print("RESULT " + json.dumps(result))


if __name__ == "__main__":
    main(json.loads(sys.argv[1]))
