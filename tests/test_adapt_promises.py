"""What ``docs/adapt.md`` promises of an adaptation, held on a real one: it stops before a step that
would overrun its time budget, ``adapt.self_training_rounds`` rounds of self-training run at their
share of the budget and their labels reach the batches, and batch normalisation keeps its running
statistics.

The adaptation's clock is replaced by one that moves only when a step runs (each step "takes"
:data:`STEP_SECONDS`), so the number of steps and the rounds' places follow from the budget
exactly, whatever the machine's load."""

from __future__ import annotations

import dataclasses
import shutil
import types
from pathlib import Path

import numpy as np
import pytest
import torch

import evstereo.apps.adapt as adapt_module
from evstereo.apps.adapt import AdaptJob, AdaptTarget, adapt
from evstereo.experiment.checkpoint import load_checkpoint
from evstereo.proxy import ProxyLabels
from evstereo.training.run_dir import read_metrics

BUDGET_SECONDS = 30.0  # minutes = 0.5: under a minute, so no thread trial
STEP_SECONDS = 7.0  # steps start at 0, 7, 14, 21, 28 s; one starting at 28 would end at 35 > 30
ROUNDS = 2  # the training time split in three: the rounds start with the first step at or after 10 s and 20 s
SETTINGS = (
    "adapt.min_proxy_density=0.001",
    "adapt.agreement_frames=1",
    "adapt.checkpoint_every_steps=100",
    f"adapt.self_training_rounds={ROUNDS}",
    "adapt.self_training_tolerance=1000",  # every pixel the proxies miss gets the model's own label
)


class _StepClock:
    """``time.perf_counter`` of the adaptation: still, except that each step adds STEP_SECONDS."""

    def __init__(self):
        self.now = 0.0
        self.stepping = False
        self.step_ends: list[float] = []

    def perf_counter(self) -> float:
        return self.now


@pytest.fixture(scope="module")
def adapted(tiny_tree, untrained_checkpoint, tmp_path_factory):
    """One adaptation of the untrained tiny model, on one sequence without ground truth, under the step clock."""
    root = tmp_path_factory.mktemp("promises") / "tiny"
    sequence = sorted((tiny_tree / "train").iterdir())[0]
    shutil.copytree(sequence / "events", root / "train" / sequence.name / "events")
    clock = _StepClock()
    batches: list[dict] = []
    sessions: list = []
    real_step, real_run, real_batch = (
        adapt_module._Session._step,
        adapt_module._Session.run,
        adapt_module._batch,
    )

    def timed_step(self, *args, **kwargs):
        clock.stepping = True
        result = real_step(self, *args, **kwargs)
        clock.stepping = False
        clock.now += STEP_SECONDS
        clock.step_ends.append(clock.now)
        return result

    def kept_run(self, *args, **kwargs):
        sessions.append(self)
        return real_run(self, *args, **kwargs)

    def seen_batch(frames, *args, **kwargs):
        batch = real_batch(frames, *args, **kwargs)
        if clock.stepping:  # a training step's, not a measurement's
            batches.append({"extra": [f.extra is not None for f in frames], **batch})
        return batch

    out = tmp_path_factory.mktemp("promises_run") / "run"
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(adapt_module, "time", types.SimpleNamespace(perf_counter=clock.perf_counter))
        patch.setattr(adapt_module._Session, "_step", timed_step)
        patch.setattr(adapt_module._Session, "run", kept_run)
        patch.setattr(adapt_module, "_batch", seen_batch)
        result = adapt(
            AdaptJob(
                str(untrained_checkpoint),
                AdaptTarget(str(root), "train"),
                str(out),
                BUDGET_SECONDS / 60,
                SETTINGS,
                progress=False,
            )
        )
    return types.SimpleNamespace(
        result=result,
        clock=clock,
        records=read_metrics(out / "metrics.jsonl"),
        out=out,
        session=sessions[0],
        batches=batches,
    )


def test_the_adaptation_stops_before_a_step_that_would_overrun_its_budget(adapted):
    # Steps start at 0, 7, 14, 21 and 28 s... a fifth starting at 28 s would end at 35 s: not run.
    assert adapted.result.steps == 4
    assert adapted.clock.step_ends == [7.0, 14.0, 21.0, 28.0]
    assert max(adapted.clock.step_ends) <= BUDGET_SECONDS
    steps = [r["step"] for r in adapted.records if r["kind"] == "train"]
    assert steps == [1, 2, 3, 4]


def test_self_training_rounds_run_at_their_share_of_the_budget(adapted):
    rounds = [r for r in adapted.records if r["kind"] == "self_training"]
    # The training time (30 s, the clock does not move while measuring) split in three: the rounds
    # start with the first step at or after 10 s (the third, at 14 s) and 20 s (the fourth, at 21 s).
    assert [r["step"] for r in rounds] == [2, 3]
    assert all(0 < r["added_density"] <= 1 for r in rounds)
    frames = adapted.session.frames
    assert all(f.extra is not None for f in frames)
    # The model's labels fill the pixels the proxies miss, at the self-training confidence.
    extra = frames[0].extra
    assert not np.any(extra.valid & frames[0].labels.valid) and extra.valid.any()
    assert np.all(extra.confidence[extra.valid] == np.float32(0.3))


def test_the_self_training_labels_reach_the_batches_after_the_first_round(adapted):
    training = adapted.batches
    assert [all(b["extra"]) for b in training] == [False, False, True, True]
    for batch in training[2:]:
        assert torch.any(torch.isclose(batch["proxy_confidence"], torch.tensor(0.3)))


def test_the_batch_fills_unlabelled_pixels_from_the_self_training_labels_only():
    shape = (4, 5)
    disparity = np.full(shape, np.nan, np.float32)
    disparity[0, :2] = [3.0, 4.0]
    labels = ProxyLabels(disparity, np.where(np.isfinite(disparity), 0.9, 0).astype(np.float32))
    extra = ProxyLabels(np.full(shape, 7.0, np.float32), np.full(shape, 0.3, np.float32))
    representation = types.SimpleNamespace(
        maps=lambda: {
            **{f"{side}_code": np.zeros(shape, np.int8) for side in ("left", "right")},
            **{f"{side}_motion": np.ones(shape, np.float32) for side in ("left", "right")},
        }
    )
    frame = adapt_module._Frame("f", 0, representation, labels, extra)
    batch = adapt_module._batch([frame], 2, 1, torch.device("cpu"))
    target, confidence = batch["proxy_disparity"][0, 0].numpy(), batch["proxy_confidence"][0, 0].numpy()
    assert target[0, 0] == 3.0 and confidence[0, 0] == pytest.approx(0.9)  # the proxies' own
    assert np.all(target[1:] == 7.0) and np.allclose(confidence[1:], 0.3)  # the model's where none
    no_extra = adapt_module._batch([dataclasses.replace(frame, extra=None)], 2, 1, torch.device("cpu"))
    assert float(no_extra["proxy_confidence"][0, 0, 1:].sum()) == 0


def test_batch_normalisation_keeps_its_running_statistics_while_the_weights_move(
    adapted, untrained_checkpoint
):
    source = load_checkpoint(Path(untrained_checkpoint))["model"]
    after = load_checkpoint(adapted.out / "checkpoints" / "last.pt")["model"]
    statistics = [k for k in source if k.endswith(("running_mean", "running_var"))]
    assert statistics, "the model has no batch normalisation to check"
    changed = [k for k in statistics if not torch.equal(source[k], after[k])]
    assert changed == []
    # Positive control: the adaptation did change the weights, so the comparison above can fail.
    weights = [k for k in source if source[k].is_floating_point() and k not in statistics]
    assert any(not torch.equal(source[k], after[k]) for k in weights)
