"""Textures with the statistics of natural images: dead leaves, 1/f^alpha noise, bundled photographs.

* **Dead leaves** (Matheron; Lee, Mumford and Huang, "Occlusion models for natural images", IJCV
  2001): opaque disks and polygons of random grey, radii drawn from ``p(r) ~ r^-3`` between a
  smallest and a largest size (the scale-invariant law), piled until they cover the texture. Edges
  at every scale and orientation, occlusions, flat patches between them: what event cameras see.
* **1/f^alpha noise**: Gaussian noise whose power spectrum falls as ``|f|^-alpha``; natural images
  have ``alpha`` near 2 (Field, "Relations between the statistics of natural images and the
  response properties of cortical cells", JOSA A 1987).
* **Photographs** that installed packages ship inside themselves, read directly from the package
  folders (never through a function that may download): scikit-image's ``skimage/data`` and
  matplotlib's ``mpl-data/sample_data`` (photographs and two elevation maps). An explicit allow-list
  (:data:`PHOTO_FILES`) says which files; a file the installed version lacks is left out.

Every function returns float32 ``(height, width)`` in [0, 1].
"""

from __future__ import annotations

import functools
import importlib.util
import struct
from pathlib import Path

import cv2
import numpy as np

# (package, file inside its data folder): bundled images that are used as textures. Nothing else
# of those folders is ever read.
PHOTO_FILES = (
    ("skimage", "astronaut.png"),
    ("skimage", "brick.png"),
    ("skimage", "camera.png"),
    ("skimage", "chelsea.png"),
    ("skimage", "coffee.png"),
    ("skimage", "coins.png"),
    ("skimage", "grass.png"),
    ("skimage", "gravel.png"),
    ("skimage", "hubble_deep_field.jpg"),
    ("skimage", "moon.png"),
    ("skimage", "page.png"),
    ("skimage", "rocket.jpg"),
    ("skimage", "text.png"),
    ("matplotlib", "grace_hopper.jpg"),
    ("matplotlib", "jacksboro_fault_dem.npz"),
    ("matplotlib", "topobathy.npz"),
)
# Surfaces of a kind draw their photographs from these (the files that look like such a surface).
PHOTO_GROUPS = {
    "ground": ("gravel.png", "grass.png", "jacksboro_fault_dem.npz", "moon.png"),
    "facade": ("brick.png", "page.png", "text.png", "coins.png"),
}
_NPZ_ARRAYS = {"jacksboro_fault_dem.npz": "elevation", "topobathy.npz": "topo"}
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
#: PNG chunks of colour management; dropped before decoding (see :func:`without_colour_profile`).
COLOUR_PROFILE_CHUNKS = (b"iCCP", b"sRGB", b"gAMA", b"cHRM")
DEAD_LEAVES_MAX_SHAPES = 8_000
SUPERSAMPLING = 2


def _data_folder(package: str) -> Path | None:
    """The folder of bundled data of ``package`` (found without importing it), or None."""
    if package == "matplotlib":
        import matplotlib

        return Path(matplotlib.get_data_path()) / "sample_data"
    spec = importlib.util.find_spec(package)
    if spec is None or not spec.submodule_search_locations:
        return None
    return Path(next(iter(spec.submodule_search_locations))) / "data"


def without_colour_profile(png: bytes) -> bytes:
    """The PNG file ``png`` without its colour-management chunks (:data:`COLOUR_PROFILE_CHUNKS`).

    Three photographs scikit-image ships (astronaut, chelsea, page) carry an ICC profile whose
    rendering intent is out of range, and libpng prints a warning on the terminal for each read
    of it. The textures use the grey levels as stored (OpenCV applies no profile anyway), so the
    pixels are the same without it. Bytes that are not a well-formed chunk sequence come back as
    they are, for the decoder to judge.
    """
    if not png.startswith(PNG_SIGNATURE):
        return png
    kept = [PNG_SIGNATURE]
    position = len(PNG_SIGNATURE)
    while position < len(png):
        if position + 12 > len(png):
            return png
        (length,) = struct.unpack(">I", png[position : position + 4])
        end = position + 12 + length  # length, type, data, CRC
        if end > len(png):
            return png
        if png[position + 4 : position + 8] not in COLOUR_PROFILE_CHUNKS:
            kept.append(png[position:end])
        position = end
    return b"".join(kept)


def _read_grey(path: Path) -> np.ndarray | None:
    if path.suffix == ".npz":
        with np.load(path) as archive:
            image = np.asarray(archive[_NPZ_ARRAYS[path.name]], np.float32)
    else:
        encoded = path.read_bytes()
        if path.suffix == ".png":
            encoded = without_colour_profile(encoded)
        image = cv2.imdecode(np.frombuffer(encoded, np.uint8), cv2.IMREAD_GRAYSCALE)
        if image is None:
            return None
        image = image.astype(np.float32)
    low, high = np.percentile(image, [1, 99])
    if not high > low:
        return None
    return np.clip((image - low) / (high - low), 0, 1).astype(np.float32)


@functools.cache
def available_photos() -> dict[str, np.ndarray]:
    """The allow-listed photographs present in this installation: file name -> grey image in [0, 1]."""
    photos = {}
    for package, name in PHOTO_FILES:
        folder = _data_folder(package)
        if folder is None or not (folder / name).is_file():
            continue
        image = _read_grey(folder / name)
        if image is not None:
            photos[name] = image
    return photos


def photo_texture(
    rng: np.random.Generator, height: int, width: int, scale_px: float, group: str | None = None
) -> np.ndarray:
    """A crop of a bundled photograph, turned, mirrored and resized so that its detail is about
    ``scale_px`` texels; tiled by mirroring when the texture is larger than the photograph.

    Args:
        group: a key of :data:`PHOTO_GROUPS` to draw from (ground, facade), None for any photograph.

    Raises:
        FileNotFoundError: no allow-listed photograph is installed.
    """
    photos = available_photos()
    names = sorted(photos) if group is None else [n for n in PHOTO_GROUPS[group] if n in photos]
    if not names:
        names = sorted(photos)
    if not names:
        raise FileNotFoundError(
            "none of the photographs in evstereo.synthetic.natural.PHOTO_FILES is installed"
        )
    image = photos[names[int(rng.integers(len(names)))]]
    image = np.rot90(image, int(rng.integers(4)))
    if rng.random() < 0.5:
        image = image[:, ::-1]
    # One photo pixel becomes ``zoom`` texels: photo detail (a few pixels) ends up near scale_px.
    zoom = float(np.clip(scale_px / 3.0 * np.exp(rng.uniform(-0.5, 0.5)), 0.25, 8.0))
    need_h, need_w = int(np.ceil(height / zoom)) + 2, int(np.ceil(width / zoom)) + 2
    reps = (int(np.ceil(need_h / image.shape[0])) + 1, int(np.ceil(need_w / image.shape[1])) + 1)
    if reps != (1, 1):
        image = np.pad(
            image, ((0, image.shape[0] * (reps[0] - 1)), (0, image.shape[1] * (reps[1] - 1))), "symmetric"
        )
    y0 = int(rng.integers(0, image.shape[0] - need_h + 1))
    x0 = int(rng.integers(0, image.shape[1] - need_w + 1))
    crop = np.ascontiguousarray(image[y0 : y0 + need_h, x0 : x0 + need_w])
    interpolation = cv2.INTER_AREA if zoom < 1 else cv2.INTER_CUBIC
    resized = cv2.resize(
        crop, (int(round(need_w * zoom)), int(round(need_h * zoom))), interpolation=interpolation
    )
    return np.clip(resized[:height, :width], 0, 1).astype(np.float32)


def dead_leaves(
    rng: np.random.Generator, height: int, width: int, min_radius_px: float, max_radius_px: float
) -> np.ndarray:
    """Disks and polygons (a third of them polygons of 3 to 6 sides) with radii ``p(r) ~ r^-3`` in
    ``[min_radius_px, max_radius_px]``, random grey levels, later ones on top, drawn at twice the
    resolution and area-averaged."""
    r0, r1 = max(0.5, float(min_radius_px)), max(float(max_radius_px), float(min_radius_px) + 0.5)
    # Mean area of a disk under p(r) ~ r^-3: pi * 2 ln(r1 / r0) / (r0^-2 - r1^-2).
    mean_area = np.pi * 2 * np.log(r1 / r0) / (r0**-2 - r1**-2)
    count = int(min(DEAD_LEAVES_MAX_SHAPES, max(16, 4 * height * width / mean_area)))
    # Inverse transform sampling of p(r) ~ r^-3 on [r0, r1].
    u = rng.random(count)
    radii = (r0**-2 - u * (r0**-2 - r1**-2)) ** -0.5
    s = SUPERSAMPLING
    canvas = np.full((height * s, width * s), rng.uniform(0.2, 0.8), np.float32)
    # Fixed point with 4 fractional bits (cv2's shift argument): sub-pixel positions and radii.
    xs = np.round(rng.uniform(-r1, width + r1, count) * s * 16).astype(np.int64)
    ys = np.round(rng.uniform(-r1, height + r1, count) * s * 16).astype(np.int64)
    scaled = radii * s * 16
    greys = rng.beta(1.5, 1.5, count).tolist()
    polygon = rng.random(count) < 1 / 3
    sides = rng.integers(3, 7, count)
    turn = rng.uniform(0, 2 * np.pi, count)
    for i in range(count):
        if polygon[i]:
            angles = turn[i] + 2 * np.pi * np.arange(sides[i]) / sides[i]
            points = np.stack([xs[i] + scaled[i] * np.cos(angles), ys[i] + scaled[i] * np.sin(angles)], 1)
            cv2.fillConvexPoly(canvas, points.astype(np.int32), greys[i], cv2.LINE_AA, 4)
        else:
            cv2.circle(canvas, (int(xs[i]), int(ys[i])), int(scaled[i]), greys[i], -1, cv2.LINE_AA, 4)
    return np.clip(cv2.resize(canvas, (width, height), interpolation=cv2.INTER_AREA), 0, 1).astype(np.float32)


def power_law_noise(rng: np.random.Generator, height: int, width: int, alpha: float) -> np.ndarray:
    """Gaussian noise with power spectrum ``|f|^-alpha`` (the mean removed), scaled to [0, 1] at its
    0.5 and 99.5 percentiles."""
    fy = np.fft.fftfreq(height)[:, None]
    fx = np.fft.rfftfreq(width)[None, :]
    radius = np.sqrt(fx**2 + fy**2)
    radius[0, 0] = 1.0
    amplitude = radius ** (-alpha / 2)
    amplitude[0, 0] = 0.0
    spectrum = amplitude * (rng.standard_normal(amplitude.shape) + 1j * rng.standard_normal(amplitude.shape))
    field = np.fft.irfft2(spectrum, s=(height, width))
    low, high = np.percentile(field, [0.5, 99.5])
    return np.clip((field - low) / max(high - low, 1e-12), 0, 1).astype(np.float32)
