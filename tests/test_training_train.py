"""``evstereo train`` on the tiny synthetic preset: run directory, exact resume, DDP, bad input."""

import errno
import json
import math
import os
import subprocess
import sys

import pytest
import torch

from conftest import REPO_ROOT
from evstereo.cli import error_message, main
from evstereo.experiment.checkpoint import load_checkpoint
from evstereo.training import trainer as trainer_module
from evstereo.training.run_dir import read_metrics
from evstereo.training.schedule import warmup_cosine_factor

TINY = str(REPO_ROOT / "configs" / "tiny.yaml")


def train_args(tiny_tree, run_dir, *extra):
    return ["train", TINY, "--set", f"data.root={tiny_tree}", "--out", str(run_dir), *extra]


def test_a_run_writes_config_metrics_tensorboard_and_checkpoints(tiny_tree, tmp_path, capsys):
    run = tmp_path / "run"
    assert main(train_args(tiny_tree, run)) == 0
    assert "finished" in capsys.readouterr().out
    assert (run / "config.yaml").is_file()
    assert any((run / "tensorboard").iterdir())
    records = read_metrics(run / "metrics.jsonl")
    train_records = [r for r in records if r["kind"] == "train"]
    assert [r["step"] for r in train_records] == list(range(1, len(train_records) + 1))
    assert all(torch.isfinite(torch.tensor(r["loss"])) for r in train_records)
    assert {"lr", "census", "disparity_full", "samples_per_s"} <= set(train_records[0])
    assert [r["epoch"] for r in records if r["kind"] == "val"] == [0, 1]
    last = load_checkpoint(run / "checkpoints" / "last.pt")
    assert last["step"] == train_records[-1]["step"] and last["epoch"] == 2
    assert not any(k.startswith("module.") for k in last["model"])
    assert (run / "checkpoints" / "best.pt").is_file()


def test_without_tensorboard_a_run_warns_of_nothing_and_writes_its_metrics(tmp_path, monkeypatch):
    import warnings

    from evstereo.training.run_dir import RunDirectory, tensorboard_installed

    monkeypatch.setitem(sys.modules, "torch.utils.tensorboard", None)  # import fails: not installed
    assert not tensorboard_installed()
    paths = RunDirectory(tmp_path / "run")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        paths.open()
        paths.log({"kind": "train", "step": 1, "loss": 0.5})
    paths.close()
    assert read_metrics(paths.metrics) == [{"kind": "train", "step": 1, "loss": 0.5}]
    assert not paths.tensorboard.exists()


def test_a_new_run_refuses_a_directory_that_holds_one(tiny_tree, tmp_path, capsys):
    run = tmp_path / "run"
    assert main(train_args(tiny_tree, run)) == 0
    assert main(train_args(tiny_tree, run)) == 2
    assert "already holds a run" in capsys.readouterr().err


class Interrupt(Exception):
    pass


@pytest.mark.slow
@pytest.mark.parametrize("workers", [0, 2])
def test_resume_continues_exactly(tiny_tree, tmp_path, monkeypatch, workers):
    """N steps, interruption, resume, M steps == N + M steps without interruption (losses and weights)."""
    settings = [
        "--set",
        "train.epochs=3",
        "--set",
        "train.checkpoint_every_steps=4",
        "--set",
        f"data.num_workers={workers}",
    ]
    uninterrupted = tmp_path / "a"
    assert main(train_args(tiny_tree, uninterrupted, *settings)) == 0

    interrupted = tmp_path / "b"
    original = trainer_module._Trainer._train_step

    def stop_after_step_4(self, batch):
        if self.step == 5:  # steps 1-5 ran and step 4 was checkpointed: lose step 5 as a crash would
            raise Interrupt
        return original(self, batch)

    monkeypatch.setattr(trainer_module._Trainer, "_train_step", stop_after_step_4)
    with pytest.raises(Interrupt):
        main(train_args(tiny_tree, interrupted, *settings))
    monkeypatch.setattr(trainer_module._Trainer, "_train_step", original)
    assert load_checkpoint(interrupted / "checkpoints" / "last.pt")["step"] == 4
    assert main(["train", "--resume", str(interrupted)]) == 0

    def train_losses(run):
        return [(r["step"], r["loss"]) for r in read_metrics(run / "metrics.jsonl") if r["kind"] == "train"]

    assert train_losses(interrupted) == train_losses(uninterrupted)
    a = load_checkpoint(uninterrupted / "checkpoints" / "last.pt")
    b = load_checkpoint(interrupted / "checkpoints" / "last.pt")
    assert a["step"] == b["step"] == 9
    for name, value in a["model"].items():
        assert torch.equal(value, b["model"][name]), name


def test_a_finished_run_extends_to_a_later_step_with_a_warm_restart(tiny_tree, tmp_path, capsys, monkeypatch):
    run = tmp_path / "run"
    settings = [
        "--set",
        "train.max_steps=4",
        "--set",
        "train.val_every_epochs=0",
        "--set",
        "optim.warmup_epochs=0",
    ]
    assert main(train_args(tiny_tree, run, *settings)) == 0
    assert main(["train", "--resume", str(run), "--extend-to", "4"]) == 2
    assert (
        "--extend-to 4: the run's schedule already reaches step 4 (train.max_steps=4; it stopped at step 4); "
        "give a later step, or resume without --extend-to"
    ) in capsys.readouterr().err
    assert "max_steps: 4" in (run / "config.yaml").read_text()  # the refused extension wrote nothing

    used = {}  # step about to run -> the learning rate it runs with
    original = trainer_module._Trainer._train_step

    def record_lr(self, batch):
        used[self.step + 1] = self.optimizer.param_groups[0]["lr"]
        return original(self, batch)

    monkeypatch.setattr(trainer_module._Trainer, "_train_step", record_lr)
    assert main(["train", "--resume", str(run), "--extend-to", "7"]) == 0
    records = [r for r in read_metrics(run / "metrics.jsonl") if r["kind"] == "train"]
    assert [r["step"] for r in records] == list(range(1, 8))

    def stretched(step):  # tiny.yaml's optim.lr on the cosine of 7 steps, no warm-up
        return 1e-3 * 0.5 * (1 + math.cos(math.pi * step / 7))

    assert set(used) == {5, 6, 7}
    for step, lr in used.items():  # step 5 too: not the end of the 4-step cosine the checkpoint holds
        assert lr == pytest.approx(stretched(step - 1), rel=1e-6), step
    assert load_checkpoint(run / "checkpoints" / "last.pt")["step"] == 7
    assert "max_steps: 7" in (run / "config.yaml").read_text()


class _Killed(Exception):
    """Stands for the SIGKILL of issue 33's run: raised before a step, after a checkpoint."""


def train_until_killed(monkeypatch, tiny_tree, run, settings: list[str], after_steps: int) -> None:
    """A training run of ``settings`` into ``run``, killed (as by a signal) once ``after_steps``
    steps are done and saved: its step ``after_steps + 1`` never runs."""
    original = trainer_module._Trainer._train_step

    def killed(self, batch):
        if self.step == after_steps:
            raise _Killed
        return original(self, batch)

    with monkeypatch.context() as patch:
        patch.setattr(trainer_module._Trainer, "_train_step", killed)
        with pytest.raises(_Killed):
            main(train_args(tiny_tree, run, *settings))


def test_an_unfinished_run_is_never_extended_to_a_step_before_its_planned_end(
    tiny_tree, tmp_path, capsys, monkeypatch
):
    run = tmp_path / "run"
    settings = ["--set", "train.epochs=2", "--set", "train.val_every_epochs=0"]
    settings += ["--set", "train.checkpoint_every_steps=1", "--set", "optim.warmup_epochs=0"]
    train_until_killed(monkeypatch, tiny_tree, run, settings, after_steps=2)
    assert load_checkpoint(run / "checkpoints" / "last.pt")["step"] == 2
    config_before = (run / "config.yaml").read_text()
    capsys.readouterr()
    assert main(["train", "--resume", str(run), "--extend-to", "3"]) == 2
    error = capsys.readouterr().err
    steps = int(error.split("train.epochs=2 x ")[1].split()[0])
    assert 2 * steps > 3  # the plan reaches beyond the step asked for: an extension would shorten it
    assert (
        f"--extend-to 3: the run's schedule already reaches step {2 * steps} (train.epochs=2 x {steps} steps; it stopped at step 2)"
        in error
    )
    assert (run / "config.yaml").read_text() == config_before  # the refusal wrote nothing
    assert load_checkpoint(run / "checkpoints" / "last.pt")["step"] == 2


def test_an_extension_of_a_budget_run_is_measured_against_the_end_its_budget_fitted(
    tiny_tree, tmp_path, capsys, monkeypatch
):
    """A run with a time budget and no ``max_steps`` plans the steps its budget fits (saved in
    last.pt), not its epochs' steps: an ``--extend-to`` up to that end is refused naming it."""
    run = tmp_path / "run"
    settings = [
        "--set",
        "train.epochs=1000",
        "--set",
        "train.time_budget_s=30",
        "--set",
        "train.val_every_epochs=0",
    ]
    settings += ["--set", "train.checkpoint_every_steps=1"]
    # Fit the schedule after the first timed step, so that a few steps show a fitted end.
    monkeypatch.setattr(trainer_module, "BUDGET_WARMUP_STEPS", 0)
    monkeypatch.setattr(trainer_module, "BUDGET_CALIBRATION_STEPS", 1)
    monkeypatch.setattr(trainer_module, "BUDGET_CALIBRATION_SHARE", 0.0)
    monkeypatch.setattr(trainer_module, "plan_thread_trial", lambda *args: None)  # its steps come first
    train_until_killed(monkeypatch, tiny_tree, run, settings, after_steps=3)
    state = load_checkpoint(run / "checkpoints" / "last.pt")
    fitted = state["metrics"]["schedule"]["total_steps"]
    assert state["step"] == 3 and 3 < fitted < 1000 * 3  # fitted to the budget, not the 1000 epochs' steps
    config_before = (run / "config.yaml").read_text()
    capsys.readouterr()
    assert main(["train", "--resume", str(run), "--extend-to", str(fitted)]) == 2
    assert (
        f"--extend-to {fitted}: the run's schedule already reaches step {fitted} (fitted to its time budget; "
        "it stopped at step 3); give a later step, or resume without --extend-to"
    ) in capsys.readouterr().err
    assert (run / "config.yaml").read_text() == config_before  # the refusal wrote nothing
    assert load_checkpoint(run / "checkpoints" / "last.pt")["step"] == 3


def test_extend_to_needs_resume(tiny_tree, tmp_path, capsys):
    assert main(train_args(tiny_tree, tmp_path / "run", "--extend-to", "9")) == 2
    assert "extending a run's schedule needs --resume RUN_DIR" in capsys.readouterr().err


def test_resume_with_another_config_says_what_differs(tiny_tree, tmp_path, capsys):
    run = tmp_path / "run"
    assert main(train_args(tiny_tree, run)) == 0
    code = main(
        ["train", TINY, "--set", f"data.root={tiny_tree}", "--set", "optim.lr=0.5", "--resume", str(run)]
    )
    assert code == 2
    err = capsys.readouterr().err
    assert "resume with a different config" in err and "optim.lr: 0.001 != 0.5" in err


def test_non_finite_loss_stops_naming_the_step_and_keeps_the_last_checkpoint(
    tiny_tree, tmp_path, monkeypatch, capsys
):
    run = tmp_path / "run"
    original = trainer_module.compute_loss
    calls = {"n": 0}

    def loss_turning_nan(outputs, batch, config, max_disparity):
        calls["n"] += 1
        total, parts = original(outputs, batch, config, max_disparity)
        return (total * float("nan") if calls["n"] == 5 else total), parts

    monkeypatch.setattr(trainer_module, "compute_loss", loss_turning_nan)
    assert main(train_args(tiny_tree, run)) == 2
    err = capsys.readouterr().err
    assert "at step 5" in err and "last good checkpoint" in err and "last.pt" in err
    state = load_checkpoint(run / "checkpoints" / "last.pt")
    assert state["step"] == 3  # the end of epoch 0, before the NaN
    assert all(torch.isfinite(v).all() for v in state["model"].values() if v.is_floating_point())


def test_a_failing_checkpoint_write_keeps_the_previous_checkpoint(tiny_tree, tmp_path, monkeypatch, capsys):
    run = tmp_path / "run"
    assert main(train_args(tiny_tree, run)) == 0
    last = run / "checkpoints" / "last.pt"
    before = last.read_bytes()
    from evstereo.experiment import checkpoint as checkpoint_module

    def open_on_a_full_disk(path, mode="r", *args, **kwargs):
        # the real torch writer, writing to a device that is always full: a real ENOSPC
        return open("/dev/full" if "w" in mode else path, mode, *args, **kwargs)

    monkeypatch.setattr(checkpoint_module, "open", open_on_a_full_disk, raising=False)
    with pytest.raises(OSError, match="no space left on device") as caught:
        checkpoint_module.save_checkpoint(last, config={}, model=torch.nn.Linear(100, 100))
    monkeypatch.undo()
    assert caught.value.errno == errno.ENOSPC and caught.value.filename == str(last)
    assert error_message(caught.value).startswith(f"{last}: no space left on device")
    assert last.read_bytes() == before
    assert load_checkpoint(last)["step"] > 0
    assert sorted(p.name for p in last.parent.iterdir()) == ["best.pt", "last.pt"]  # no temporary left


def test_a_resume_after_a_full_disk_records_each_validation_once(tiny_tree, tmp_path, monkeypatch, capsys):
    """The disk fills after epoch 0's validation, as last.pt is saved with its metrics: the resumed
    run validates again from the last.pt saved before it, and metrics.jsonl keeps one record of it."""
    run = tmp_path / "run"
    from evstereo.experiment import checkpoint as checkpoint_module

    writes = {"n": 0}

    def second_write_on_a_full_disk(path, mode="r", *args, **kwargs):
        if "w" in mode:
            writes["n"] += 1
            if writes["n"] == 2:
                return open("/dev/full", mode, *args, **kwargs)  # a real ENOSPC from the real writer
        return open(path, mode, *args, **kwargs)

    monkeypatch.setattr(checkpoint_module, "open", second_write_on_a_full_disk, raising=False)
    assert main(train_args(tiny_tree, run)) == 2
    assert "no space left on device" in capsys.readouterr().err
    monkeypatch.undo()
    assert [r["epoch"] for r in read_metrics(run / "metrics.jsonl") if r["kind"] == "val"] == [0]
    with open(run / "metrics.jsonl", "a") as torn:
        torn.write('{"kind": "train", "st')  # a record whose write the full disk cut short
    assert main(["train", "--resume", str(run)]) == 0
    records = read_metrics(run / "metrics.jsonl")
    assert [r["epoch"] for r in records if r["kind"] == "val"] == [0, 1]
    steps = [r["step"] for r in records if r["kind"] == "train"]
    assert steps == sorted(set(steps)) == list(range(1, steps[-1] + 1))


def test_a_damaged_metrics_line_is_named(tmp_path):
    metrics = tmp_path / "metrics.jsonl"
    metrics.write_text('{"kind": "train", "step": 1}\nnot json\n{"kind": "train", "step": 2}\n')
    with pytest.raises(ValueError, match=rf"^{metrics}:2: not a JSON record"):
        read_metrics(metrics)
    metrics.write_text('{"kind": "train", "step": 1}\n[1, 2]\n')
    with pytest.raises(ValueError, match=rf"^{metrics}:2: not a JSON object"):
        read_metrics(metrics)


@pytest.mark.slow
def test_a_budget_run_saves_its_fitted_schedule_and_a_resume_goes_on_with_it(
    tiny_tree, tmp_path, monkeypatch
):
    """The schedule fitted to a time budget (its end and its anchor) is in last.pt and describes the
    learning rate saved with Adam; the resumed run's first step follows it."""
    run = tmp_path / "run"
    settings = [
        "--set",
        "train.epochs=1000",
        "--set",
        "train.time_budget_s=120",
        "--set",
        "train.checkpoint_every_steps=10",
    ]
    original = trainer_module._Trainer._train_step

    def stop_at(step):
        def train_step(self, batch):
            if self.step == step:
                raise Interrupt
            return original(self, batch)

        return train_step

    monkeypatch.setattr(trainer_module._Trainer, "_train_step", stop_at(82))
    with pytest.raises(Interrupt):
        main(train_args(tiny_tree, run, *settings))
    state = load_checkpoint(run / "checkpoints" / "last.pt")
    saved = state["step"]
    assert saved == 81  # the end of epoch 27; step 82 is lost, as in a crash
    fitted, optim = state["metrics"]["schedule"], state["config"]["optim"]
    assert fitted["total_steps"] < 3000  # fitted to the budget, not the 1000 epochs of 3 steps
    anchor = tuple(fitted["anchor"]) if fitted["anchor"] else None
    warmup = round(optim["warmup_epochs"] * 3)

    def lr(step: int) -> float:
        return optim["lr"] * warmup_cosine_factor(
            step, warmup, fitted["total_steps"], optim["min_lr_ratio"], anchor
        )

    assert state["optimizer"]["param_groups"][0]["lr"] == pytest.approx(lr(saved), rel=1e-12)
    with pytest.raises(Interrupt):  # the resumed run makes step 82 again, and stops after it
        main(["train", "--resume", str(run)])
    # The resumed run's own record of step 82: the last one (the killed run's records past its
    # save were dropped on resume, so there is exactly one).
    records = [r for r in read_metrics(run / "metrics.jsonl") if r["kind"] == "train" and r["step"] == 82]
    assert len(records) == 1
    assert records[-1]["lr"] == pytest.approx(lr(82), rel=1e-12)


def test_unknown_config_key_is_a_clear_error(tiny_tree, tmp_path, capsys):
    assert main(train_args(tiny_tree, tmp_path / "run", "--set", "optim.learning_rate=1")) == 2
    assert "unknown config key 'optim.learning_rate'" in capsys.readouterr().err


@pytest.mark.slow
def test_ddp_with_two_cpu_processes(tiny_tree, tmp_path):
    run = tmp_path / "ddp"
    env = dict(os.environ, OMP_NUM_THREADS="1")
    command = [
        sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
        "-m", "evstereo", "train", TINY, "--set", f"data.root={tiny_tree}", "--set", "train.batch_size=2",
        "--out", str(run),
    ]  # fmt: skip
    result = subprocess.run(command, capture_output=True, text=True, env=env, timeout=600)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    records = read_metrics(run / "metrics.jsonl")
    train_records = [r for r in records if r["kind"] == "train"]
    # 3 training frames, 2 processes with one sample each per step, drop_last: 1 step per epoch
    assert [r["step"] for r in train_records] == [1, 2]
    assert len([r for r in records if r["kind"] == "val"]) == 2
    state = load_checkpoint(run / "checkpoints" / "last.pt")
    assert state["step"] == 2 and json.dumps(state["config"]["train"]["batch_size"]) == "2"
