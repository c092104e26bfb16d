"""Sizes a file or a caller declares are checked before anything of that size is read or allocated.

Each case declares more than the bounds allow in a file of a few kilobytes (or one argument), and
the test watches the memory NumPy allocates (``tracemalloc`` traces NumPy's buffers): the refusal
must come before the large buffer is made, not after.
"""

from __future__ import annotations

import tracemalloc
import zipfile
from pathlib import Path

import h5py
import numpy as np
import pytest

from conftest import random_events
from evstereo.errors import EvstereoError
from evstereo.events import load_rectify_map, read_events, write_npz
from evstereo.inference.stream import StereoStream

#: Declared sizes below are a few hundred MB: large enough to see, small enough that code without
#: the check (which reads them) still ends instead of exhausting the machine.
PEAK_BOUND_BYTES = 50 * 2**20


def _peak_while(call) -> tuple[BaseException | None, int]:
    """The exception ``call()`` raised (or None) and the peak of NumPy and Python allocations meanwhile."""
    tracemalloc.start()
    try:
        call()
        raised = None
    except Exception as exc:  # noqa: BLE001 - returned for the test to judge
        raised = exc
    finally:
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
    return raised, peak


def test_a_rectify_map_that_declares_too_many_pixels_is_refused_without_reading_it(tmp_path):
    path = tmp_path / "rectify_map.h5"
    with h5py.File(path, "w") as f:  # chunks never written: the file stays a few KB
        f.create_dataset("rectify_map", shape=(9000, 9000, 2), dtype="f4", chunks=(64, 64, 2))
    assert path.stat().st_size < 16_384
    raised, peak = _peak_while(lambda: load_rectify_map(path))
    assert peak < PEAK_BOUND_BYTES, f"{peak / 2**20:.0f} MiB allocated before the refusal"
    assert isinstance(raised, EvstereoError) and f"{path}: rectify_map declares 9000x9000 pixels" in str(
        raised
    )


def test_a_rectify_map_that_is_a_group_is_named_as_such(tmp_path):
    path = tmp_path / "rectify_map.h5"
    with h5py.File(path, "w") as f:
        f.create_group("rectify_map")
    with pytest.raises(EvstereoError, match="a readable HDF5 file, but its '/rectify_map' is a group"):
        load_rectify_map(path)


def _deflated_npz(path: Path, member: str, count: int, events) -> None:
    """An ``.npz`` of ``events`` whose ``member`` is ``count`` zeros (uint32), deflated to almost nothing."""
    write_npz(path.with_suffix(".plain.npz"), events)
    with (
        zipfile.ZipFile(path.with_suffix(".plain.npz")) as plain,
        zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as forged,
    ):
        for info in plain.infolist():
            if info.filename != f"{member}.npy":
                forged.writestr(info.filename, plain.read(info))
                continue
            with forged.open(info.filename, "w", force_zip64=True) as out:
                np.lib.format.write_array_header_1_0(
                    out, {"descr": "<u4", "fortran_order": False, "shape": (count,)}
                )
                zeros = bytes(2**24)
                for _ in range(count * 4 // len(zeros)):
                    out.write(zeros)


@pytest.mark.parametrize(
    "member, message",
    [
        ("x", "arrays x, y, t, p must be of one length, their headers declare"),
        ("height", "'height' must be one integer, its header declares shape (100663296,)"),
    ],
)
def test_an_npz_member_that_deflates_to_hundreds_of_megabytes_is_refused_before_it_is_inflated(
    tmp_path, member, message
):
    path = tmp_path / "bomb.npz"
    count = 96 * 2**20  # 384 MiB of zeros in one member
    _deflated_npz(path, member, count, random_events(200, 48, 64))
    assert path.stat().st_size < 2 * 2**20
    raised, peak = _peak_while(lambda: read_events(path))
    assert peak < PEAK_BOUND_BYTES, f"{peak / 2**20:.0f} MiB allocated before the refusal"
    assert isinstance(raised, EvstereoError) and f"{path}: " in str(raised) and message in str(raised), raised


def test_a_stream_refuses_a_huge_sensor_before_allocating_its_maps(untrained_checkpoint):
    raised, peak = _peak_while(
        lambda: StereoStream.from_checkpoint(untrained_checkpoint, sensor_size=(9000, 9000))
    )
    assert peak < PEAK_BOUND_BYTES, f"{peak / 2**20:.0f} MiB allocated before the refusal"
    assert isinstance(raised, EvstereoError), raised
    assert (
        "sensor_size (--sensor-size) must be two whole numbers of pixels from 1 to 8192, got 9000 9000"
        in str(raised)
    )


def test_a_stream_refuses_a_rate_beyond_one_frame_per_microsecond_before_its_first_packet(
    untrained_checkpoint,
):
    with pytest.raises(
        EvstereoError,
        match=r"rate_hz must be at most 1e\+06 frames per second \(one per microsecond\), got 1e\+12",
    ):
        StereoStream.from_checkpoint(untrained_checkpoint, rate_hz=1e12, sensor_size=(48, 64))
