"""The training progress bar: right from the first step, also under a time budget.

A run with a fixed schedule counts its steps. A run with a time budget whose schedule is fitted to
the measured speed does not know its number of steps until the first fit: until then the bar
counts the budget's seconds (its total is the budget, its ETA the time left of it), and the step
reached is shown beside the loss. From the first fit on it counts steps towards the fitted end.

The speed behind the ETA is the mean over the run so far (``smoothing=0``): the bar's own moving
average would be thrown off by the switch from seconds to steps and by the slow first steps.
"""

from __future__ import annotations

import math
import time

from tqdm import tqdm

#: The bar while it counts the budget's seconds: no speed (seconds per second says nothing).
SECONDS_LAYOUT = "{l_bar}{bar}| {n_fmt}/{total_fmt} s of the budget [{elapsed}<{remaining}{postfix}]"


class TrainingProgress:
    """A tqdm bar over a run's steps, or over its time budget until the steps are known.

    Args:
        total_steps: the schedule's last step as known now.
        step: the step the run starts from (0, or the step of a resumed run).
        budget_s: the time budget in seconds, or None.
        steps_known: whether ``total_steps`` is already the run's real end (a fixed schedule, or
            one fitted to the budget before a resume); with a budget and not known, the bar counts
            seconds until :meth:`steps_known`.
        desc: the bar's label; disable: no bar at all (other processes, ``train.progress: false``).
        file: where the bar is drawn (default: standard error).
    """

    def __init__(
        self,
        total_steps: int,
        step: int,
        budget_s: float | None,
        steps_known: bool,
        desc: str,
        disable: bool = False,
        file=None,
    ):
        self.first_step = step
        self._postfix: dict = {}
        self.counting_seconds = budget_s is not None and not steps_known
        self._start = time.perf_counter()
        if self.counting_seconds:
            total, initial, unit, layout = max(1, math.ceil(budget_s)), 0, "s", SECONDS_LAYOUT
        else:
            total, initial, unit, layout = total_steps, step, "step", None
        self.bar = tqdm(
            total=total,
            initial=initial,
            unit=unit,
            desc=desc,
            disable=disable,
            dynamic_ncols=True,
            smoothing=0,
            bar_format=layout,
            file=file,
        )

    def advance(self, step: int, **postfix) -> None:
        """Step ``step`` is done; ``postfix`` (loss, lr, ...) is shown beside the bar."""
        self._postfix = postfix
        if self.counting_seconds:
            seconds = min(int(time.perf_counter() - self._start), self.bar.total)
            self.bar.set_postfix(step=step, **postfix, refresh=False)
            self.bar.update(seconds - self.bar.n)
        else:
            self.bar.set_postfix(**postfix, refresh=False)
            self.bar.update(step - self.bar.n)

    def steps_known(self, total_steps: int, step: int) -> None:
        """The schedule now ends at ``total_steps`` (fitted to the budget): count steps from here on."""
        if self.counting_seconds:
            self.counting_seconds = False
            self.bar.unit = "step"
            self.bar.bar_format = None
            self.bar.initial = self.first_step  # the mean speed counts this run's steps only
            self.bar.set_postfix(self._postfix, refresh=False)
        self.bar.total = total_steps
        self.bar.n = step
        self.bar.refresh()

    def close(self) -> None:
        self.bar.close()

    def __enter__(self) -> TrainingProgress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
