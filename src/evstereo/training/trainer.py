"""Training: one loop for a single process and for DDP under ``torchrun``, resumable to the batch.

Exact resume: the checkpoint holds the model, Adam, the schedule, the RNG states, the epoch and
how many of its batches are done. The batch order of an epoch is a function of (seed, epoch) only
and the augmentation of a sample a function of (seed, epoch, sample index) only
(:meth:`DsecStereo.set_epoch`), so a resumed run sees the same batches, crops and flips as an
uninterrupted one and ends with the same weights.
"""

from __future__ import annotations

import contextlib
import dataclasses
import enum
import gc
import inspect
import json
import logging
import math
import os
import statistics
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import torch
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader, DistributedSampler

from evstereo.config import ConfigError, diff, dump_yaml, load_yaml, to_dict
from evstereo.data import DsecStereo, expand_mes_batch, make_loader
from evstereo.errors import EvstereoError
from evstereo.experiment.checkpoint import (
    CheckpointError,
    check_config,
    load_checkpoint,
    load_model_weights,
    load_resumable_checkpoint,
    restore_rng_states,
    rng_states,
    save_checkpoint,
)
from evstereo.experiment.config import ExperimentConfig, OptimConfig, resolve, saved_experiment
from evstereo.experiment.device import PRECISION_NAMES, amp_dtype, autocast, needs_loss_scaling, to_device
from evstereo.experiment.loading import check_model_memory
from evstereo.guidance import TrainingHints, precompute_proxies
from evstereo.io_utils import atomic_write_text
from evstereo.losses import compute_loss
from evstereo.models import EVMGDispNet, create_model
from evstereo.models.pretrained import resolve_model_file
from evstereo.training.distributed import (
    DistInfo,
    PeerFailed,
    agreed_maximum,
    agreed_minimum,
    any_true,
    gather_objects,
    init_distributed,
    mean_over_ranks,
    same_on_every_rank,
    shutdown_distributed,
    together,
)
from evstereo.training.evaluation import evaluate_model
from evstereo.training.memory_plan import GIB, memory_warning, plan_memory
from evstereo.training.progress import TrainingProgress
from evstereo.training.run_dir import RunDirectory
from evstereo.training.schedule import Anchor, anchor_for_new_end, warmup_cosine_factor
from evstereo.training.sync_batchnorm import convert_sync_batchnorm
from evstereo.training.threads import ThreadTrial, apply_thread_policy, plan_thread_trial

logger = logging.getLogger(__name__)

#: With a time budget (and no max_steps) the speed is measured from step 5 of the run (or the end
#: of the thread trial, when there is one) over a window of at least 20 steps and at least a tenth
#: of the budget (so that a slow moment early in the run does not shorten the schedule much), and
#: this share of the remaining time is planned for (validation and checkpoints take the rest). The
#: schedule's end is fitted again after every further window, from that window's speed, so that a
#: run whose steps slow down or speed up still ends its cosine with its budget; the learning rate
#: goes on from where it stands (:func:`~evstereo.training.schedule.anchor_for_new_end`).
BUDGET_WARMUP_STEPS = 5
BUDGET_CALIBRATION_STEPS = 20
BUDGET_CALIBRATION_SHARE = 0.1
BUDGET_SAFETY = 0.95


class TrainingDiverged(EvstereoError, RuntimeError):
    """The loss became NaN or infinite; the run stopped and kept its last good checkpoint."""


class ValidationFailed(EvstereoError, ValueError):
    """Validation could not run (damaged validation data, say); the training state was saved first."""


class StopReason(str, enum.Enum):
    """Why :func:`train` returned (a run that fails raises instead)."""

    FINISHED = "finished"  # the schedule's last step (epochs or max_steps)
    TIME_BUDGET = "time budget"  # train.time_budget_s spent; last.pt saved

    def __str__(self) -> str:
        return self.value


@dataclass
class TrainResult:
    """What a finished (or stopped) run did."""

    run_dir: Path
    steps: int
    epochs_completed: int
    best_val_mae: float
    stopped_because: StopReason
    train_seconds: float


@dataclass
class _RunClock:
    """Wall time of this run (without the parts before a resume) and the window of the next log record."""

    first_step: int
    start: float = field(default_factory=time.perf_counter)
    window_start: float = field(default_factory=time.perf_counter)
    window_samples: int = 0
    calibration_start: float = 0.0
    calibration_steps: int | None = None  # the steps the speed is measured over, once known

    def elapsed(self) -> float:
        return time.perf_counter() - self.start


def parameter_groups(model: EVMGDispNet, optim: OptimConfig) -> list[dict]:
    """The optimizer's parameter groups: every parameter at ``optim.lr``, but those of
    :meth:`EVMGDispNet.offset_parameters` at ``optim.offset_lr_factor`` times it (one group when
    the factor is 1). The schedule scales every group alike."""
    offsets = model.offset_parameters() if optim.offset_lr_factor != 1.0 else []
    offset_ids = {id(p) for p in offsets}
    base = [p for p in model.parameters() if id(p) not in offset_ids]
    groups = [{"params": base, "lr": optim.lr}]
    if offsets:
        groups.append({"params": offsets, "lr": optim.lr * optim.offset_lr_factor})
    return groups


#: The first line of a run's ``config.yaml`` that keeps ``data.root`` as the user gave it.
ROOT_AS_GIVEN = "# data.root as given: "


def _with_data_root(config: ExperimentConfig, data_root: str | os.PathLike | None) -> ExperimentConfig:
    """``config`` with ``data.root`` replaced by ``data_root`` (when given) and made absolute, so
    that a run saved with it resumes, evaluates and predicts from any working folder."""
    root = config.data.root if data_root is None else os.fspath(data_root)
    if root:
        root = os.path.abspath(os.path.expanduser(root))
    if root == config.data.root:
        return config
    return dataclasses.replace(config, data=dataclasses.replace(config.data, root=root))


def root_record(given: str | os.PathLike | None, saved_root: str, config_file: Path) -> str:
    """The line of ``config.yaml`` that keeps the ``data.root`` the user typed (with the folder it
    was relative to) when it differs from the absolute one saved; an earlier such line is kept
    when nothing new was typed. Empty when there is nothing to record."""
    if given is not None and os.fspath(given) and os.fspath(given) != saved_root:
        # JSON strings: a newline in a path cannot end the comment and start YAML of its own.
        return f"{ROOT_AS_GIVEN}{json.dumps(os.fspath(given))} (in {json.dumps(os.getcwd())})\n"
    try:
        first = config_file.read_text().splitlines()[0] if config_file.is_file() else ""
    except (OSError, UnicodeDecodeError, IndexError):
        first = ""
    return first + "\n" if first.startswith(ROOT_AS_GIVEN) else ""


def _check_run_folder(paths: RunDirectory, resume: bool) -> None:
    """Raise :class:`ConfigError` when ``paths`` does not fit a new run (or, for ``resume``, a resumed
    one), and an ``OSError`` naming a link or a file where the run writes (:meth:`RunDirectory.check_layout`)."""
    root = paths.root
    paths.check_layout()
    if resume:
        if not paths.config.is_file():
            raise ConfigError(f"{root}: no run to resume (no config.yaml)")
        return
    if paths.last.exists():
        raise ConfigError(
            f"{root} already holds a run: resume it with `evstereo train --resume {root}` or choose another --out"
        )
    if paths.holds_run():
        raise ConfigError(
            f"{root} already holds a run that stopped before its first checkpoint: continue it with "
            f"`evstereo train --resume {root}` (from step 0), or remove it with `rm -r {root}`"
        )


def prepare_run(
    config: ExperimentConfig | None,
    run_dir: str | Path,
    resume: bool,
    data_root: str | os.PathLike | None = None,
    extend_to: int | None = None,
) -> ExperimentConfig:
    """The config to train with: ``config`` for a new run, the saved one for ``resume``; writes nothing.

    Args:
        data_root: the data set's root, replacing ``data.root`` (of the saved config on resume:
            the data moved, nothing else changes).
        extend_to: on resume, a new ``train.max_steps``, beyond the saved one: the cosine is
            stretched to it, so the learning rate rises back to where the longer schedule has it
            at the step the run stopped (a warm restart), then anneals to the new end.

    Raises:
        ConfigError: a new run into a directory that already holds one, a resume of a directory
            without a run, a resume whose given config differs from the saved one, or an
            ``extend_to`` that does not lie beyond the saved ``train.max_steps``.
    """
    paths = RunDirectory(run_dir, writer=False)
    _check_run_folder(paths, resume)
    if extend_to is not None and not resume:
        raise ConfigError("extending a run's schedule needs --resume RUN_DIR")
    if resume:
        saved = _with_data_root(load_yaml(ExperimentConfig, paths.config, build=saved_experiment), data_root)
        if config is not None:
            differences = diff(to_dict(saved), to_dict(resolve(_with_data_root(config, data_root))))
            if differences:
                raise ConfigError(f"{paths.config}: resume with a different config: {'; '.join(differences)}")
        if extend_to is not None:
            reached = load_checkpoint(paths.last)["step"] if paths.last.is_file() else 0
            planned = saved.train.max_steps or 0
            last_step = max(planned, reached)
            if extend_to <= last_step:
                how = f"train.max_steps={planned}" if planned >= reached else "its last checkpoint"
                stopped = (
                    f"it stopped at step {reached}" if reached else "it stopped before its first checkpoint"
                )
                raise ConfigError(
                    f"--extend-to {extend_to}: the run's schedule already reaches step {last_step} ({how}; "
                    f"{stopped}); give a later step, or resume without --extend-to"
                )
            saved = dataclasses.replace(saved, train=dataclasses.replace(saved.train, max_steps=extend_to))
        return saved
    if config is None:
        raise ConfigError("a new run needs a config")
    return resolve(_with_data_root(config, data_root))


def train(
    config: ExperimentConfig | None,
    run_dir: str | Path,
    resume: bool = False,
    data_root: str | os.PathLike | None = None,
    extend_to: int | None = None,
) -> TrainResult:
    """Train as ``config`` says, writing the run to ``run_dir`` (see :mod:`evstereo.training.run_dir`).

    The main process holds the run folder's lock from before it writes anything until it returns; a
    second run into the same folder is refused (:class:`~evstereo.locking.FolderInUseError`). With
    ``resume``, a run that stopped before its first checkpoint starts again from step 0.
    Under ``torchrun`` every process calls this; the process group is set up here.
    """
    given_root = data_root if data_root is not None else (config.data.root if config is not None else None)
    with same_on_every_rank():
        config = prepare_run(config, run_dir, resume, data_root, extend_to)
    info = init_distributed(config.train.device)
    try:
        paths = RunDirectory(run_dir, writer=info.is_main)
        trainer = _Trainer(config, paths, info, extended=extend_to is not None, initialise=not resume)
        trainer.root_as_given = given_root
        try:
            with together(info):  # a refusal on the main process ends every process, with its message
                if info.is_main:
                    paths.lock.acquire()
                    _check_run_folder(paths, resume)  # again: another run may have started meanwhile
            return trainer.run(resume)
        finally:
            paths.close()
            paths.lock.release()
    finally:
        # DDP keeps the process group's C++ object, and its Gloo threads, alive: freed only at
        # interpreter exit (the trainer is in reference cycles), they can abort the process there.
        trainer = None
        if info.enabled:
            gc.collect()
        shutdown_distributed(info)


def initial_weights(model: torch.nn.Module, name: str) -> None:
    """Load the weights of the checkpoint or shipped model ``name`` into ``model`` (``train --init``).

    Raises:
        CheckpointError / UnknownModelError: ``name`` is no model, or one of another shape (named).
    """
    path = resolve_model_file(name)
    state = load_checkpoint(path)
    try:
        load_model_weights(model, state, path)
    except CheckpointError as error:
        raise CheckpointError(
            f"--init {name}: a model of another shape than this config's: {error}"
        ) from None
    logger.info("weights from %s (%s)", name, path)


def training_hints(
    dataset: DsecStereo, config: ExperimentConfig, threads: int, progress: bool
) -> TrainingHints:
    """The hint source of ``dataset``'s training samples, its frames' proxies computed now when
    ``data.hints.proxy_share`` asks for them."""
    hints = config.data.hints
    max_disparity = int(config.model.resolved().max_disparity)
    proxies = {}
    if hints.proxy_share > 0:
        requests = (dataset.hint_request(i) for i in range(len(dataset)))
        proxies = precompute_proxies(requests, max_disparity, threads=threads, progress=progress)
    source = TrainingHints(hints, max_disparity, config.seed, proxies)
    logger.info("%s", source.describe())
    return source


class _Trainer:
    def __init__(
        self,
        config: ExperimentConfig,
        paths: RunDirectory,
        info: DistInfo,
        extended: bool = False,
        initialise: bool = True,
    ):
        self.config, self.paths, self.info = config, paths, info
        self.root_as_given: str | os.PathLike | None = None  # data.root as the user typed it
        self.extended = extended  # train.max_steps was moved later on this resume
        self.device = info.device
        train_cfg = config.train
        if train_cfg.batch_size % (info.world_size * train_cfg.accumulate_steps):
            raise ConfigError(
                f"train.batch_size={train_cfg.batch_size} does not divide among {info.world_size} processes"
                + (
                    f" x train.accumulate_steps={train_cfg.accumulate_steps} passes"
                    if train_cfg.accumulate_steps > 1
                    else ""
                )
            )
        self.batch_per_rank = train_cfg.batch_size // info.world_size
        check_model_memory(config.model, "the config's model", "training")
        self.threads = apply_thread_policy(self.device, config.data.num_workers, info.world_size)
        torch.manual_seed(config.seed)
        # Training samples travel as int8 MES codes (10x less to copy between processes) and are
        # expanded to float stacks on the training device.
        self.train_set = DsecStereo.from_config(
            config.data, config.data.train_split, augment=True, compact_mes=True
        )
        self.train_set.augmentation_seed = config.seed
        if config.data.hints.enabled:
            self.train_set.hint_source = training_hints(
                self.train_set, config, self.threads, info.is_main and train_cfg.progress
            )
        self.val_set = None
        if config.data.val_split and train_cfg.val_every_epochs > 0:
            self.val_set = DsecStereo.from_config(config.data, config.data.val_split, augment=False)
        self.sampler = DistributedSampler(
            self.train_set, info.world_size, info.rank, shuffle=True, seed=config.seed, drop_last=True
        )
        self.steps_per_epoch = len(self.sampler) // self.batch_per_rank
        if self.steps_per_epoch == 0:
            raise ConfigError(
                f"split {config.data.train_split!r} has {len(self.train_set)} samples: fewer than one batch of "
                f"{train_cfg.batch_size}"
            )
        self.total_steps = train_cfg.max_steps or train_cfg.epochs * self.steps_per_epoch
        if extended:
            self._check_extension()
        # With a time budget and no max_steps the schedule's length is estimated from the measured speed.
        self.fit_schedule_to_budget = train_cfg.time_budget_s is not None and train_cfg.max_steps is None
        model = create_model(config.model).to(self.device)
        if initialise and train_cfg.init_from:
            initial_weights(model, train_cfg.init_from)
        if info.enabled and train_cfg.sync_batchnorm:
            model = convert_sync_batchnorm(model)
        self.model = model
        self.ddp = wrap_ddp(model, info, synced_batchnorm=info.enabled and train_cfg.sync_batchnorm)
        seed_rank(config.seed, info)
        if use_cudnn_benchmark(self.device, config.data.crop):
            torch.backends.cudnn.benchmark = True
        optim = config.optim
        self.optimizer = torch.optim.Adam(
            parameter_groups(model, optim),
            lr=optim.lr,
            betas=optim.betas,
            weight_decay=optim.weight_decay,
            fused=self.device.type in ("cpu", "cuda"),  # one kernel for all parameters: 6x faster on CPU
        )
        self.warmup_steps = round(optim.warmup_epochs * self.steps_per_epoch)
        self.schedule_anchor: Anchor | None = None  # set where a time budget moved the schedule's end
        self.schedule_fitted = False  # whether total_steps is fitted to the time budget yet
        self.scheduler = torch.optim.lr_scheduler.LambdaLR(
            self.optimizer,
            lambda step: warmup_cosine_factor(
                step, self.warmup_steps, self.total_steps, optim.min_lr_ratio, self.schedule_anchor
            ),
        )
        # CPU autocast only when asked for (train.amp: bf16); it pays on CPUs with native bfloat16.
        dtype = amp_dtype(self.device, train_cfg.amp)
        self.precision = PRECISION_NAMES[dtype]  # what train.amp resolves to on this device
        self.scaler = torch.amp.GradScaler(
            "cuda", enabled=self.device.type == "cuda" and needs_loss_scaling(dtype)
        )
        self.epoch = self.step = self.batch_in_epoch = 0
        self.best_val_mae = math.inf
        self.validation_pending: int | None = None
        self.thread_trial: ThreadTrial | None = None

    # -- state ------------------------------------------------------------------------------------
    def _checkpoint(self, path: Path, metrics: dict | None = None) -> None:
        """Save on the main process, with every process's RNG states; a failure to write ends every process."""
        states = gather_objects([rng_states()], self.info)
        with together(self.info):
            if self.info.is_main:
                self._save(path, metrics, states)

    def _save(self, path: Path, metrics: dict | None, states: list[dict]) -> None:
        save_checkpoint(
            path,
            config=to_dict(self.config),
            model=self.model,
            optimizer=self.optimizer,
            scheduler=self.scheduler,
            epoch=self.epoch,
            step=self.step,
            batch_in_epoch=self.batch_in_epoch,
            metrics={"best_val_mae": self.best_val_mae, **self._fitted_schedule(), **(metrics or {})},
            rng=states,
        )

    def _check_extension(self) -> None:
        """Refuse an ``--extend-to`` that does not lie beyond the end the run's schedule planned
        (its saved ``train.max_steps``, its epochs' steps, or the length a time budget fitted):
        an unfinished run "extended" to an earlier step would anneal early and stop there."""
        if not self.paths.last.is_file():
            return  # stopped before its first checkpoint: it starts again from step 0
        state = load_checkpoint(self.paths.last)
        saved = saved_experiment(state["config"]).train
        fitted = state["metrics"].get("schedule")
        if fitted:
            planned, how = int(fitted["total_steps"]), "fitted to its time budget"
        elif saved.max_steps is not None:
            planned, how = saved.max_steps, "train.max_steps"
        else:
            planned = saved.epochs * self.steps_per_epoch
            how = f"train.epochs={saved.epochs} x {self.steps_per_epoch} steps"
        if self.total_steps <= planned:
            raise ConfigError(
                f"--extend-to {self.total_steps}: the run's schedule already reaches step {planned} ({how}; "
                f"it stopped at step {state['step']}); give a later step, or resume without --extend-to"
            )

    def _fitted_schedule(self) -> dict:
        """What a resume needs of a schedule fitted to a time budget (nothing otherwise)."""
        if not self.fit_schedule_to_budget:
            return {}
        anchor = list(self.schedule_anchor) if self.schedule_anchor else None
        return {"schedule": {"total_steps": self.total_steps, "anchor": anchor}}

    def _restore(self) -> None:
        """Continue from last.pt; only ``data.root`` (and ``train.max_steps`` when extended) may differ
        from the config it was written with."""
        last = self.paths.last
        state = load_resumable_checkpoint(last)
        state["config"] = to_dict(saved_experiment(state["config"]))
        ignore = ("data.root", "train.max_steps") if self.extended else ("data.root",)
        check_config(state, to_dict(self.config), last, ignore=ignore)
        load_model_weights(self.model, state, last)
        self.optimizer.load_state_dict(state["optimizer"])
        self.scheduler.load_state_dict(state["scheduler"])
        restore_rng_states(state["rng"], last, self.info.rank, self.info.world_size)
        self.epoch, self.step, self.batch_in_epoch = state["epoch"], state["step"], state["batch_in_epoch"]
        fitted = state["metrics"].get("schedule")
        if fitted and self.fit_schedule_to_budget and not self.extended:
            self.total_steps = int(fitted["total_steps"])
            self.schedule_fitted = True
            self.schedule_anchor = (
                (int(fitted["anchor"][0]), float(fitted["anchor"][1])) if fitted["anchor"] else None
            )
        # The next step's learning rate under this run's schedule (the saved one, unless extended).
        factor = warmup_cosine_factor(
            self.step,
            self.warmup_steps,
            self.total_steps,
            self.config.optim.min_lr_ratio,
            self.schedule_anchor,
        )
        for group, base_lr in zip(self.optimizer.param_groups, self.scheduler.base_lrs):
            group["lr"] = base_lr * factor
        self.best_val_mae = state["metrics"].get("best_val_mae", math.inf)
        self.validation_pending = state["metrics"].get("validation_pending")
        self.paths.keep_records(self._written_before_last_pt)

    def _written_before_last_pt(self, record: dict) -> bool:
        """Whether the restored ``last.pt`` covers ``record``: those it does not (later steps, and the
        validation it left pending, run again now) would appear twice."""
        step = record.get("step", 0)
        if step == self.step and self.validation_pending is not None and record.get("kind") == "val":
            return False
        return step <= self.step

    # -- loop -------------------------------------------------------------------------------------
    def _loader(self) -> DataLoader:
        self.sampler.set_epoch(self.epoch)
        self.train_set.set_epoch(self.epoch)
        indices = list(self.sampler)[self.batch_in_epoch * self.batch_per_rank :]
        return make_loader(
            self.train_set,
            self.batch_per_rank,
            indices,
            num_workers=self.config.data.num_workers,
            pin_memory=self.device.type == "cuda",
        )

    def run(self, resume: bool) -> TrainResult:
        self._start(resume)
        clock = _RunClock(first_step=self.step)
        self.thread_trial = plan_thread_trial(
            self.device, self.config.data.num_workers, self.info.world_size, self.total_steps - self.step
        )
        stopped = StopReason.FINISHED
        with self._progress_bar() as bar:
            while self.step < self.total_steps:
                stopped = self._train_batches(bar, clock)
                if stopped is StopReason.TIME_BUDGET:
                    self._checkpoint(self.paths.last)
                    break
                if self.batch_in_epoch >= self.steps_per_epoch:
                    self._end_epoch()
                elif self.step >= self.total_steps:
                    self._save_with_validation(self.epoch)
        return TrainResult(
            self.paths.root, self.step, self.epoch, self.best_val_mae, stopped, clock.elapsed()
        )

    def _start(self, resume: bool) -> None:
        """Open the run folder, restore ``last.pt`` when resuming, finish a validation left pending."""
        has_checkpoint = resume and self.paths.last.is_file()
        with together(self.info):
            if self.info.is_main:
                self.paths.open()
                # On resume too: data.root may have moved. Absolute, with what was typed beside it.
                record = root_record(self.root_as_given, self.config.data.root, self.paths.config)
                atomic_write_text(self.paths.config, record + dump_yaml(to_dict(self.config)))
                if resume and not has_checkpoint:  # stopped before its first checkpoint: from step 0
                    atomic_write_text(self.paths.metrics, "")
            if has_checkpoint:
                self._restore()
        self._warn_if_over_plan()
        if self.validation_pending is not None:
            self._finish_pending_validation(self.validation_pending)

    def _warn_if_over_plan(self) -> None:
        """On CUDA, warn before the first step when ``evstereo plan`` says the step will not fit the GPU."""
        if self.device.type != "cuda" or not self.info.is_main or self.config.data.crop is None:
            return
        gpu_memory = torch.cuda.get_device_properties(self.device).total_memory / GIB
        plan = plan_memory(self.config, self.info.world_size, gpu_memory)
        message = memory_warning(plan, "fp32" if self.precision == "off" else "bf16")
        if message is not None:
            warnings.warn(message, stacklevel=2)

    def _progress_bar(self) -> TrainingProgress:
        """Steps, or the time budget's seconds until the schedule is fitted to it (:mod:`~evstereo.training.progress`)."""
        return TrainingProgress(
            self.total_steps,
            self.step,
            self.config.train.time_budget_s if self.fit_schedule_to_budget else None,
            steps_known=self.schedule_fitted,
            desc=f"train {self.config.name}",
            disable=not (self.config.train.progress and self.info.is_main),
        )

    def _train_batches(self, bar: TrainingProgress, clock: _RunClock) -> StopReason:
        """The rest of this epoch's batches, up to the end of the schedule or of the time budget."""
        for batch in self._loader():
            done = self.step - clock.first_step
            if self.thread_trial is not None:
                self.thread_trial.before_step(done)
            loss, parts = self._train_step(batch)
            self._record_thread_trial(done)
            self.step += 1
            self.batch_in_epoch += 1
            clock.window_samples += self.config.train.batch_size
            lr = self.optimizer.param_groups[0]["lr"]
            bar.advance(self.step, loss=f"{loss:.3f}", lr=f"{lr:.2e}", epoch=self.epoch)
            self._log_step(loss, parts, lr, clock)
            self._save_if_due()
            if self._budget_spent(clock, bar):
                return StopReason.TIME_BUDGET
            if self.step >= self.total_steps:
                break
        return StopReason.FINISHED

    def _record_thread_trial(self, done: int) -> None:
        """Time step ``done`` of the thread trial; at its end, keep the faster count and log a ``threads`` record."""
        if self.thread_trial is None or self.thread_trial.after_step(done) is None:
            return
        self.threads = self.thread_trial.choice
        record = {"kind": "threads", "step": self.step + 1, "threads": self.threads}
        for count, seconds in self.thread_trial.seconds.items():
            record[f"s_per_step_{count}_threads"] = statistics.median(seconds)
        self.paths.log(record)

    def _log_step(self, loss: float, parts: dict, lr: float, clock: _RunClock) -> None:
        """A ``train`` record every ``log_every_steps`` steps and at the last step."""
        if self.step % self.config.train.log_every_steps and self.step != self.total_steps:
            return
        window = time.perf_counter() - clock.window_start
        self.paths.log(
            {
                "kind": "train",
                "step": self.step,
                "epoch": self.epoch,
                "lr": lr,
                "loss": loss,
                **parts,
                "samples_per_s": clock.window_samples / max(window, 1e-9),
                "time_s": clock.elapsed(),
            }
        )
        clock.window_start, clock.window_samples = time.perf_counter(), 0

    def _save_if_due(self) -> None:
        """``last.pt`` every ``checkpoint_every_steps`` steps (when set)."""
        every = self.config.train.checkpoint_every_steps
        if every and self.step % every == 0:
            self._checkpoint(self.paths.last)

    def _budget_spent(self, clock: _RunClock, bar: TrainingProgress) -> bool:
        """Whether the time budget is spent (on any process); fits the schedule to it once the
        speed is measured (see :data:`BUDGET_CALIBRATION_SHARE`)."""
        budget = self.config.train.time_budget_s
        if budget is None:
            return False  # no clock to read, no collective to wait for
        elapsed = clock.elapsed()
        if self.fit_schedule_to_budget:
            self._calibrate(clock, elapsed, budget, bar)
        return any_true(elapsed >= budget, self.info)

    def _calibrate(self, clock: _RunClock, elapsed: float, budget_s: float, bar: TrainingProgress) -> None:
        """Measure the speed from step ``first`` over :data:`BUDGET_CALIBRATION_STEPS` steps, or more
        when those take less than :data:`BUDGET_CALIBRATION_SHARE` of the budget, then fit the
        schedule; fit it again at the end of every further window of as many steps, from that
        window's speed. Every process decides at the same steps (the window's length is agreed on)."""
        done = self.step - clock.first_step
        first = (
            BUDGET_WARMUP_STEPS
            if self.thread_trial is None
            else max(BUDGET_WARMUP_STEPS, self.thread_trial.end)
        )
        if done == first:
            clock.calibration_start = elapsed
        if done == first + BUDGET_CALIBRATION_STEPS:
            step_seconds = (elapsed - clock.calibration_start) / BUDGET_CALIBRATION_STEPS
            wanted = math.ceil(BUDGET_CALIBRATION_SHARE * budget_s / max(step_seconds, 1e-9))
            clock.calibration_steps = agreed_maximum(max(BUDGET_CALIBRATION_STEPS, wanted), self.info)
        window = clock.calibration_steps
        if window is not None and done > first and (done - first) % window == 0:
            step_seconds = (elapsed - clock.calibration_start) / window
            clock.calibration_start = elapsed  # the next window's speed, for the next fit
            self._fit_schedule(elapsed, step_seconds, budget_s)
            bar.steps_known(self.total_steps, self.step)

    def _fit_schedule(self, elapsed: float, step_seconds: float, budget_s: float) -> None:
        """Set the schedule's length to the steps that fit the rest of the time budget at the measured
        speed: the fewest of any process, the same on every process (one learning rate, one last step)."""
        estimate = self.step + int((budget_s - elapsed) / step_seconds * BUDGET_SAFETY)
        total = agreed_minimum(max(self.step + 1, estimate), self.info)
        self.schedule_anchor = anchor_for_new_end(
            self.step, self.warmup_steps, self.total_steps, self.schedule_anchor
        )
        self.total_steps = total
        self.schedule_fitted = True

    def _train_step(self, batch: dict) -> tuple[float, dict]:
        """One optimiser step; returns the loss and, on logging steps only, the loss parts (means over ranks).

        Off the logging steps the loss is this rank's (for the progress bar) and the parts are empty:
        converting and all-reducing them every step would cost a host sync and a collective per part.
        """
        self.ddp.train()
        batch = expand_mes_batch(to_device(batch, self.device), self.config.model.num_channels)
        self.optimizer.zero_grad(set_to_none=True)

        def loss_of(part: dict) -> tuple[torch.Tensor, dict]:
            with autocast(self.device, self.precision):
                outputs = self.ddp(part)
                return compute_loss(outputs, part, self.config.loss, self.config.model.max_disparity)

        no_sync = self.ddp.no_sync if self.info.enabled else contextlib.nullcontext
        loss, parts = accumulate_gradients(
            split_batch(batch, self.config.train.accumulate_steps),
            loss_of,
            lambda loss: self.scaler.scale(loss).backward(),
            no_sync,
        )
        # The step's one host sync: the divergence check (before the weights change) and the progress bar.
        loss_value = float(loss)
        if any_true(not math.isfinite(loss_value), self.info):
            last = self.paths.last if self.paths.last.is_file() else None
            raise TrainingDiverged(
                f"loss is {loss_value} at step {self.step + 1} (epoch {self.epoch}): stopped; "
                f"last good checkpoint: {last or 'none written yet'}"
            )
        if self.config.optim.grad_clip is not None:
            self.scaler.unscale_(self.optimizer)
            torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.config.optim.grad_clip)
        self.scaler.step(self.optimizer)
        self.scaler.update()
        self.scheduler.step()
        step = self.step + 1
        if step % self.config.train.log_every_steps and step != self.total_steps:
            return loss_value, {}  # not a logging step: this rank's loss, no parts, no all-reduce
        values = {name: mean_over_ranks(float(value), self.info) for name, value in parts.items()}
        return mean_over_ranks(loss_value, self.info), values

    def _end_epoch(self) -> None:
        completed = self.epoch
        self.epoch += 1
        self.batch_in_epoch = 0
        every = self.config.train.val_every_epochs
        due = every > 0 and (self.epoch % every == 0 or self.step >= self.total_steps)
        self._save_epoch(completed, due)

    def _save_epoch(self, completed: int, validate: bool) -> None:
        metrics = self._save_with_validation(completed, validate=validate)
        if self.config.train.keep_epoch_checkpoints:
            self._checkpoint(self.paths.epoch_checkpoint(completed), metrics)

    def _finish_pending_validation(self, epoch: int) -> None:
        """Run the validation that failed after last.pt was saved (at an epoch's end or the run's)."""
        self.validation_pending = None
        if self.epoch == epoch + 1 and self.batch_in_epoch == 0:
            self._save_epoch(epoch, validate=True)
        else:
            self._save_with_validation(epoch)

    def _save_with_validation(self, epoch: int, validate: bool = True) -> dict:
        """Save last.pt, validate (when there is a validation split), save last.pt again with the
        metrics and, if they improved, best.pt.

        The first save keeps the training work when validation fails (damaged validation data):
        ``evstereo train --resume`` then runs the validation again and continues.
        """
        metrics = {}
        if validate and self.val_set is not None:
            self._checkpoint(self.paths.last, {"validation_pending": epoch})
            try:
                metrics = self.validate(epoch)
            except (OSError, ValueError, PeerFailed) as exc:
                raise ValidationFailed(
                    f"validation after epoch {epoch} failed: {exc}; the training state is saved in "
                    f"{self.paths.last}: fix the cause and continue with `evstereo train --resume {self.paths.root}`"
                ) from exc
        improved = bool(metrics) and math.isfinite(metrics["mae"]) and metrics["mae"] <= self.best_val_mae
        if improved:
            self.best_val_mae = metrics["mae"]
        self._checkpoint(self.paths.last, metrics)
        if improved:
            self._checkpoint(self.paths.best, metrics)
        return metrics

    def validate(self, epoch: int) -> dict:
        result = evaluate_model(
            self.model,
            self.val_set,
            self.device,
            self.info,
            batch_size=self.config.train.val_batch_size,
            num_workers=self.config.data.num_workers,
            amp=self.precision,
        )
        pooled = result.table.overall()["pooled"].as_dict()
        record = {"kind": "val", "step": self.step, "epoch": epoch, **pooled}
        self.paths.log(record)
        return pooled


def wrap_ddp(model: torch.nn.Module, info: DistInfo, synced_batchnorm: bool) -> torch.nn.Module:
    """``model`` in DistributedDataParallel with several processes (else as it is). Under synced
    batch normalisation the running statistics are the same on every process already, so DDP does
    not sync the buffers before every forward (``forward_sync_buffers=False`` where this torch has
    it, which deprecates ``broadcast_buffers``; both still sync them once at the start)."""
    if not info.enabled:
        return model
    device_ids = [info.device.index] if info.device.type == "cuda" else None
    parameters = inspect.signature(DistributedDataParallel.__init__).parameters
    name = "forward_sync_buffers" if "forward_sync_buffers" in parameters else "broadcast_buffers"
    return DistributedDataParallel(model, device_ids=device_ids, **{name: not synced_batchnorm})


def seed_rank(seed: int, info: DistInfo) -> None:
    """Give every process but the first its own torch random stream (``seed + rank``), so that the
    processes draw different dropout masks; call it after the model is built (the same weights on
    every process). The first process keeps the stream of a one-process run."""
    if info.rank > 0:
        torch.manual_seed(seed + info.rank)


def use_cudnn_benchmark(device: torch.device, crop: tuple[int, int] | None) -> bool:
    """Whether to let cuDNN time its algorithms once per shape: on CUDA with a fixed training crop
    (with whole frames of changing sizes it would time again at every new size)."""
    return device.type == "cuda" and crop is not None


def split_batch(batch: dict, passes: int) -> list[dict]:
    """``batch`` (tensors (B, ...), lists of B items, other values) cut into ``passes`` equal parts along B."""
    if passes == 1:
        return [batch]
    size = next(v.shape[0] for v in batch.values() if torch.is_tensor(v))
    if size % passes:
        raise ValueError(f"a batch of {size} does not split into {passes} passes")
    step = size // passes
    parts = []
    for i in range(passes):
        part = {}
        for key, value in batch.items():
            if torch.is_tensor(value) or isinstance(value, list | tuple):
                part[key] = value[i * step : (i + 1) * step]
            else:
                part[key] = value
        parts.append(part)
    return parts


def accumulate_gradients(passes: list[dict], loss_of, backward, no_sync) -> tuple[torch.Tensor, dict]:
    """Forward and backward every part of one optimiser step, each part's loss divided by their
    number, so that the gradients add up to the whole batch's (exactly where every part has as many
    supervised pixels, as the losses are means over them; batch normalisation sees each part's
    statistics). Gradients are synchronised (DDP) in the last part's backward only (``no_sync()``
    around the others).

    Args:
        loss_of: part -> (loss, parts of the loss), in the forward's autocast.
        backward: the backward of a scaled loss (through the GradScaler).

    Returns:
        The mean loss over the parts (detached, 0-dim) and the mean of each loss part.
    """
    total, sums = None, {}
    for i, part in enumerate(passes):
        with no_sync() if i < len(passes) - 1 else contextlib.nullcontext():
            loss, loss_parts = loss_of(part)
            backward(loss / len(passes))
        total = loss.detach() if total is None else total + loss.detach()
        for name, value in loss_parts.items():
            sums[name] = value if name not in sums else sums[name] + value
    return total / len(passes), {name: value / len(passes) for name, value in sums.items()}
