"""``submit``: a DSEC disparity benchmark submission, validated before it is zipped.

Layout of the zip: ``<sequence>/<file_index:06d>.png`` (:func:`~evstereo.data.layout.disparity_file_name`) for every row of every test sequence's csv,
uint16 PNGs of DSEC's 480x640 (H x W) holding ``round(disparity * 256)``. On a tree holding DSEC's official test
sequences all 12 must be present; on any other tree (a synthetic one) every test sequence found
is written and validated the same way, and the result says it is not an official submission.
"""

from __future__ import annotations

import dataclasses
import os
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from evstereo.data import DsecStereo
from evstereo.data.layout import SENSOR_SIZE, disparity_file_name
from evstereo.data.splits import OFFICIAL_TEST_SEQUENCES
from evstereo.disparity_io import write_disparity_png
from evstereo.errors import EvstereoError
from evstereo.experiment.device import DEFAULT_RUN, RunOptions
from evstereo.experiment.loading import load_trained_model
from evstereo.io_utils import atomic_output, check_output_path
from evstereo.training.evaluation import predict_frames


class SubmissionError(EvstereoError, ValueError):
    """A submission that would not pass the benchmark's checks; names what is wrong."""


@dataclass(frozen=True)
class Submission:
    path: Path
    sequences: dict[str, int]
    official: bool


def expected_files(dataset: DsecStereo) -> dict[str, list[int]]:
    """Sequence -> file indices the benchmark expects (the rows of its csv)."""
    return {s.name: [int(i) for i in s.file_indices] for s in dataset.sequences}


def validate_submission(folder: Path, expected: dict[str, list[int]], shape: tuple[int, int]) -> None:
    """Check names, counts, shape, dtype and values of every PNG; raise :class:`SubmissionError`."""
    for sequence, indices in expected.items():
        directory = folder / sequence
        present = sorted(p.name for p in directory.glob("*.png")) if directory.is_dir() else []
        wanted = [disparity_file_name(i) for i in indices]
        if present != sorted(wanted):
            missing = sorted(set(wanted) - set(present))[:3]
            extra = sorted(set(present) - set(wanted))[:3]
            raise SubmissionError(
                f"{sequence}: {len(present)} PNGs for {len(wanted)} csv rows (missing {missing}, unexpected {extra})"
            )
        for name in wanted:
            image = cv2.imread(str(directory / name), cv2.IMREAD_UNCHANGED)
            if image is None or image.dtype != np.uint16 or image.shape != shape:
                got = "unreadable" if image is None else f"{image.dtype} {image.shape}"
                raise SubmissionError(f"{sequence}/{name}: expected uint16 {shape}, got {got}")
    extra_dirs = sorted(p.name for p in folder.iterdir() if p.is_dir() and p.name not in expected)
    if extra_dirs:
        raise SubmissionError(f"unexpected folders in the submission: {extra_dirs}")


def make_submission(
    checkpoint: str | os.PathLike,
    dsec_root: str | os.PathLike,
    out_zip: str | os.PathLike,
    run: RunOptions = DEFAULT_RUN,
    inference: str | None = None,
    force: bool = False,
) -> Submission:
    """Predict every test frame, validate the PNGs and write ``out_zip`` atomically.

    ``run``: device (``auto``: CUDA where available), precision (autocast), DataLoader workers and
    batch size (:class:`~evstereo.experiment.device.RunOptions`).

    The arguments and the zip's folder are checked before any work; a NaN or infinite prediction
    is an error (:class:`SubmissionError`), never a PNG of zeros.
    """
    out_zip = Path(out_zip)
    if out_zip.suffix != ".zip":
        raise SubmissionError(f"{out_zip}: the submission must be a .zip file")
    torch_device, amp, num_workers = run.resolve()
    check_output_path(out_zip, "file")
    if out_zip.exists() and not force:
        raise SubmissionError(f"{out_zip}: exists; choose another --out, or use --force to replace it")
    model, config, _ = load_trained_model(checkpoint, torch_device, inference)
    data_config = dataclasses.replace(config.data, root=os.fspath(dsec_root), sequences=())
    dataset = DsecStereo.from_config(data_config, "test", augment=False)
    expected = expected_files(dataset)
    official = any(name in OFFICIAL_TEST_SEQUENCES for name in expected)
    if official:
        missing = [name for name in OFFICIAL_TEST_SEQUENCES if name not in expected]
        if missing:
            raise SubmissionError(f"{dsec_root}: official test sequences missing: {missing}")
        unofficial = [name for name in expected if name not in OFFICIAL_TEST_SEQUENCES]
        if unofficial:
            raise SubmissionError(
                f"{dsec_root}: test sequences that are not DSEC's official ones: {unofficial}; "
                "a DSEC submission holds the official sequences only"
            )
        shape = SENSOR_SIZE
    else:
        shape = (dataset.height, dataset.width)
    with tempfile.TemporaryDirectory(prefix="evstereo-submit-") as tmp:
        folder = Path(tmp)
        frames = predict_frames(model, dataset, torch_device, run.batch_size, num_workers, amp)
        for frame in frames:
            bad = int(np.count_nonzero(~np.isfinite(frame.disparity)))
            if bad:
                raise SubmissionError(
                    f"{checkpoint}: the model's disparity is NaN or infinite at {bad} pixels of "
                    f"{frame.sequence}/{frame.file_index:06d}; no submission written"
                )
            disparity = np.maximum(frame.disparity, 0.0)
            write_disparity_png(folder / frame.sequence / disparity_file_name(frame.file_index), disparity)
        validate_submission(folder, expected, shape)
        with atomic_output(out_zip) as tmp_zip:
            with zipfile.ZipFile(tmp_zip, "w", zipfile.ZIP_DEFLATED) as archive:
                for sequence, indices in expected.items():
                    for index in indices:
                        name = f"{sequence}/{disparity_file_name(index)}"
                        archive.write(folder / name, name)
    return Submission(out_zip, {k: len(v) for k, v in expected.items()}, official)
