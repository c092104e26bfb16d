"""Learning-rate schedule of the paper: linear warm-up, then cosine annealing, stepped per batch.

A run with a time budget moves the schedule's end as it measures its speed. The cosine then goes
on from where it stands: an *anchor* ``(step, progress)`` records the cosine's progress (0 at the
end of the warm-up, 1 at the last step) at the step where the end moved, and the progress runs
linearly from there to 1 at the new end, so the learning rate never jumps.
"""

from __future__ import annotations

import math

#: ``(step, progress)``: the cosine's progress at ``step``, from which it runs on to the end.
Anchor = tuple[int, float]


def cosine_progress(step: int, warmup_steps: int, total_steps: int, anchor: Anchor | None = None) -> float:
    """How far along its cosine the schedule is after ``step`` steps, 0 to 1 (0 during the warm-up)."""
    start, start_progress = anchor or (warmup_steps, 0.0)
    remaining = max(1, total_steps - start)
    return min(1.0, max(0.0, start_progress + (1.0 - start_progress) * (step - start) / remaining))


def warmup_cosine_factor(
    step: int, warmup_steps: int, total_steps: int, min_ratio: float = 0.0, anchor: Anchor | None = None
) -> float:
    """Multiplier of the base learning rate after ``step`` optimiser steps.

    Rises linearly from ``1 / warmup_steps`` to 1 over the first ``warmup_steps`` steps, then follows
    a half cosine from 1 down to ``min_ratio`` at ``total_steps`` (from ``anchor`` on, when given).
    """
    if warmup_steps > 0 and step < warmup_steps:
        return (step + 1) / warmup_steps
    progress = cosine_progress(step, warmup_steps, total_steps, anchor)
    return min_ratio + (1.0 - min_ratio) * 0.5 * (1.0 + math.cos(math.pi * progress))


def anchor_for_new_end(
    step: int, warmup_steps: int, total_steps: int, anchor: Anchor | None
) -> Anchor | None:
    """The anchor that keeps the learning rate of step ``step`` when the schedule's end moves away
    from ``total_steps`` there (None while the warm-up lasts: the cosine has not started)."""
    if step <= warmup_steps:
        return None
    return step, cosine_progress(step, warmup_steps, total_steps, anchor)
