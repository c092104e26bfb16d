"""One process of ``bench_engine.py --compare REV --defaults``: a revision's whole ``train`` of the demo.

Run with ``PYTHONPATH`` at the revision's ``src`` folder, so that it imports that revision's
``evstereo``; the argument is a JSON object (``src``, ``data``, ``run_dir``, ``budget_s``). It
trains the revision's ``configs/demo.yaml`` on ``data`` for ``budget_s`` seconds as ``evstereo demo``
does (a time budget, no step limit, the revision's own thread policy and DataLoader worker; only
``train.log_every_steps`` is set, to 1) into ``run_dir``; the parent reads the speed from the run's ``metrics.jsonl``.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path


def main(spec: dict) -> None:
    import evstereo

    if not Path(evstereo.__file__).resolve().is_relative_to(Path(spec["src"]).resolve()):
        raise RuntimeError(f"imported {evstereo.__file__}, not the revision under {spec['src']}")
    try:
        from evstereo.apps.demo import demo_config
        from evstereo.training.trainer import train
    except ImportError:  # revisions before the layered restructure
        from evstereo.engine.demo import demo_config
        from evstereo.engine.trainer import train
    config = demo_config()
    config = dataclasses.replace(
        config,
        data=dataclasses.replace(config.data, root=spec["data"]),
        # every step logged (in both revisions alike), so that slow runs still give a speed
        train=dataclasses.replace(
            config.train, time_budget_s=float(spec["budget_s"]), progress=False, log_every_steps=1
        ),
    )
    train(config, spec["run_dir"])


if __name__ == "__main__":
    main(json.loads(sys.argv[1]))
