"""``evstereo plan``: the CPU measurement at two small sizes predicts a step measured at another size,
the figures add up, bad values are refused naming them, and the DSEC config fits 4 x 24 GB."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import subprocess
import sys

import pytest
import torch

from conftest import REPO_ROOT
from evstereo.cli import main
from evstereo.experiment.config import load_experiment, resolve
from evstereo.losses import compute_loss
from evstereo.models import create_model, random_batch
from evstereo.training.memory_plan import GIB, PlanError, estimate, plan_memory, probe_step

TINY = REPO_ROOT / "configs" / "tiny.yaml"
DSEC = REPO_ROOT / "configs" / "dsec.yaml"


def small_config(*overrides: str):
    return resolve(load_experiment(TINY, ["data.crop=[96,144]", "train.batch_size=2", *overrides]))


def measured_saved_bytes(config, batch_size: int, height: int, width: int, bf16: bool) -> int:
    """Bytes of the distinct non-parameter storages autograd keeps after one training forward + loss."""
    torch.manual_seed(0)
    model = create_model(config.model).train()
    parameters = {p.data_ptr() for p in model.parameters()}
    kept: dict[int, int] = {}

    def pack(tensor):
        if tensor.untyped_storage().data_ptr() not in parameters:
            kept[tensor.untyped_storage().data_ptr()] = tensor.untyped_storage().nbytes()
        return tensor

    batch = random_batch(batch_size, height, width, config.model.num_channels, seed=3)
    with torch.autograd.graph.saved_tensors_hooks(pack, lambda t: t):
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            compute_loss(model(batch), batch, config.loss, config.model.max_disparity)
    return sum(kept.values())


@pytest.mark.parametrize("precision", ["fp32", "bf16"])
def test_the_plan_predicts_a_step_measured_at_another_size_within_15_percent(precision):
    config = small_config()
    probe = probe_step(config)
    planned = estimate(probe, 96, 144, 2, 1, precision, False).activations * GIB
    measured = measured_saved_bytes(config, 2, 96, 144, precision == "bf16")
    assert planned == pytest.approx(measured, rel=0.15)


def test_the_plan_adds_model_state_ddp_buckets_and_picks_what_fits():
    config = small_config("train.batch_size=8")
    probe = probe_step(config)
    parameters = sum(p.numel() for p in create_model(config.model).parameters())
    one = estimate(probe, 96, 144, 4, 2, "fp32", False)
    assert one.model_state == pytest.approx(parameters * 16 / GIB)
    assert one.ddp_buckets == pytest.approx(parameters * 4 / GIB)
    assert estimate(probe, 96, 144, 4, 1, "fp32", False).ddp_buckets == 0
    assert estimate(probe, 96, 144, 4, 1, "bf16", False).activations < one.activations
    # A card just big enough for one pair per pass but not for four: accumulate 4 passes.
    single = estimate(probe, 96, 144, 1, 2, "fp32", False).total
    memory = 2.0 + (single + estimate(probe, 96, 144, 2, 2, "fp32", False).total) / 2
    plan = plan_memory(config, 2, memory, probe)
    assert not plan.fits(plan.current["fp32"])
    changes = [change for change, option in plan.suggestions if option.precision == "fp32"]
    assert "train.accumulate_steps=4" in changes and "8 GPUs" in changes


@pytest.mark.parametrize(
    ("gpus", "memory", "overrides", "message"),
    [
        (0, 24, [], "--gpus must be a positive integer, got 0"),
        (-2, 24, [], "--gpus must be a positive integer, got -2"),
        (1, 0.0, [], "--gpu-memory must be a positive number of GB up to 4096, got 0.0"),
        (1, -8.0, [], "--gpu-memory must be a positive number of GB up to 4096, got -8.0"),
        (1, math.nan, [], "--gpu-memory must be a positive number of GB up to 4096, got nan"),
        (1, math.inf, [], "--gpu-memory must be a positive number of GB up to 4096, got inf"),
        (3, 24, [], "train.batch_size=2 does not split over 3 GPU"),
        (
            2,
            24,
            ["train.batch_size=6", "train.accumulate_steps=2"],
            r"does not split over 2 GPU\(s\) x train.accumulate_steps=2",
        ),
        (1, 24, ["data.crop=null"], "data.crop is null"),
    ],
)
def test_bad_plan_inputs_are_refused_naming_the_value(gpus, memory, overrides, message):
    config = small_config(*overrides)
    with pytest.raises(PlanError, match=message):
        plan_memory(config, gpus, memory, probe=dataclasses.replace(probe_stub(), parameters=1))


def probe_stub():
    """A probe whose figures do not matter (the inputs are checked before anything is measured)."""
    from evstereo.training.memory_plan import PixelLine, StepProbe

    line = PixelLine(0.0, 1.0)
    return StepProbe({("fp32", False): line, ("bf16", False): line}, {"fp32": line, "bf16": line}, 0)


def test_the_plan_command_refuses_a_gpu_count_in_one_line(capsys):
    assert main(["plan", str(TINY), "--gpus", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--gpus must be a positive integer, got 0" in err[0]


@pytest.mark.slow
def test_the_dsec_config_fits_four_24_gb_cards_in_bf16_and_agrees_with_a_measured_step(capsys):
    assert main(["plan", str(DSEC), "--gpus", "4", "--gpu-memory", "24"]) == 0
    out = capsys.readouterr().out
    total = next(line for line in out.splitlines() if line.startswith("total")).split()
    fits = next(line for line in out.splitlines() if line.startswith("fits")).split()
    assert float(total[2]) <= 22.0 and fits[-1] == "yes"  # bf16
    assert "4 pair(s) per GPU per step at 432x576" in out
    config = resolve(load_experiment(DSEC))
    planned = estimate(probe_step(config), 96, 192, 1, 1, "bf16", False).activations * GIB
    assert planned == pytest.approx(measured_saved_bytes(config, 1, 96, 192, bf16=True), rel=0.15)


# A process of its own measures its peak resident memory (the operating system's figure, not the
# planner's hooks) over one training forward + loss: after a warm-up step at 48x48 (the kernels
# loaded or compiled, the allocator warmed), the kernel's peak (VmHWM) is reset to the current
# resident size (writing 5 to /proc/self/clear_refs), so no earlier peak can hide the step's (the
# first compile of the numba kernels on a cold cache is larger than a small step); the step's growth
# is its peak above the resident size before it. One process per size: memory a larger step freed
# and the allocator kept would be reused by the next one without showing.
PEAK_RSS_SCRIPT = """
import json, sys
import torch
from evstereo.experiment.config import load_experiment, resolve
from evstereo.losses import compute_loss
from evstereo.models import create_model, random_batch
def status(field):
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) * 1024 for line in f if line.startswith(field + ":"))
def step(height, width):
    batch = random_batch(2, height, width, config.model.num_channels, seed=3)
    return compute_loss(model(batch), batch, config.loss, config.model.max_disparity)
config = resolve(load_experiment(sys.argv[1], ["train.batch_size=2"]))
torch.manual_seed(0)
model = create_model(config.model).train()
step(48, 48)
with open("/proc/self/clear_refs", "w") as f:
    f.write("5")
before = status("VmRSS")
loss = step(*json.loads(sys.argv[2]))
print(status("VmHWM") - before)
"""


def peak_rss_growth(height: int, width: int) -> int:
    """Bytes the peak resident memory of a fresh, warmed-up process grows over one training step
    (batch 2, float32) of ``height`` x ``width`` (:data:`PEAK_RSS_SCRIPT`)."""
    done = subprocess.run(
        [sys.executable, "-c", PEAK_RSS_SCRIPT, str(TINY), json.dumps([height, width])],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": str(REPO_ROOT / "src")},
        timeout=600,
        check=True,
    )
    return int(done.stdout.strip().splitlines()[-1])


@pytest.mark.slow
@pytest.mark.skipif(
    not os.access("/proc/self/clear_refs", os.W_OK),
    reason="resetting the peak RSS needs Linux's /proc/self/clear_refs",
)
def test_the_planned_growth_from_one_size_to_another_matches_the_peak_resident_memory():
    """An independent figure: the growth of a process's peak RSS over a 192x288 step beyond that
    over a 96x144 one (batch 2, float32) against the planner's growth of the saved activations
    (within 25 %: the peak also holds the forward's short-lived buffers, and the allocator's
    rounding)."""
    sizes = [(96, 144), (192, 288)]
    measured = peak_rss_growth(*sizes[1]) - peak_rss_growth(*sizes[0])
    probe = probe_step(small_config())
    planned = [estimate(probe, h, w, 2, 1, "fp32", False).activations * GIB for h, w in sizes]
    growth = planned[1] - planned[0]
    # Below 0.2 GiB the peak is lost in the process's noise: only when the plan agrees that the
    # growth is that small can the comparison not be made (a plan of more than the measured growth
    # allows is a failure, not a skip).
    if measured <= 0.2 * GIB and growth <= 0.2 * GIB * 1.25:
        pytest.skip(f"the peak RSS grew by {measured / GIB:.2f} GiB only: not measurable in this process")
    assert growth == pytest.approx(measured, rel=0.25)
