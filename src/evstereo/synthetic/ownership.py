"""Which entries of a synthetic data set's folder a generation wrote, judged from its ``meta.yaml``.

``evstereo synth --force`` replaces a folder only when everything in it came from a generation:
``meta.yaml``, the split folders holding the sequences that ``meta.yaml`` lists and
``preview/<seq>.png`` with the families overview. Each sequence is walked to the bottom and may hold
only what a generation writes there (:data:`SEQUENCE_TREE`): ``events/{left,right}/`` with
``events.h5`` and ``rectify_map.h5``, ``disparity/event/NNNNNN.png`` and ``disparity/timestamps.txt``,
``calibration/cam_to_cam.yaml`` and, for test sequences, ``<seq>.csv``. Anything else, at any depth
(notes, ``disparity/my_labels.txt``, ``events/left/mywork/``, a ``runs/`` folder, a cache, a stray
sequence), and any link, is the user's, and its presence makes the replacement refused.
"""

from __future__ import annotations

import re
import stat
from pathlib import Path

from evstereo.data import layout


def _generated_tree() -> dict:
    """The tree a generation writes in a sequence, from the layout's paths: a folder maps names to
    sub-trees, None is a file, a compiled pattern stands for every file whose name it matches."""
    here = Path(".")
    files = [layout.timestamps_path(here), layout.calibration_path(here)]
    files += [
        path(here, camera)
        for camera in layout.CAMERAS
        for path in (layout.events_path, layout.rectify_map_path)
    ]
    maps = re.compile(re.escape(layout.disparity_file_name(0)).replace("000000", r"\d{6}"))
    tree: dict = {}
    for path, leaf in [(f, None) for f in files] + [(layout.disparity_folder(here), maps)]:
        *folders, name = path.parts
        node = tree
        for folder in folders:
            node = node.setdefault(folder, {})
        node[name] = leaf
    return tree


SEQUENCE_TREE = _generated_tree()


def _foreign_in(folder: Path, tree) -> list[Path]:
    """The entries under ``folder`` (a real folder) that ``tree`` does not allow, at any depth."""
    foreign = []
    for entry in folder.iterdir():
        mode = entry.lstat().st_mode
        if isinstance(tree, re.Pattern):
            allowed = None if tree.fullmatch(entry.name) else False
        else:
            allowed = tree.get(entry.name, False)
        if allowed is None and stat.S_ISREG(mode):
            continue
        if isinstance(allowed, (dict, re.Pattern)) and stat.S_ISDIR(mode):
            foreign.extend(_foreign_in(entry, allowed))
            continue
        foreign.append(entry)
    return foreign


def foreign_entries(
    root: Path, meta: dict, meta_file: str, preview_dir: str, preview_files: tuple[str, ...] = ()
) -> list[Path]:
    """The entries of ``root`` that the generation described by ``meta`` did not write (sorted).

    Args:
        root: the data set's folder.
        meta: the content of its ``meta_file``; ``meta["sequences"]`` lists ``{"name", "split"}``.
        meta_file, preview_dir: the names of the description file and the preview folder.
        preview_files: pictures of the preview folder besides the per-sequence ones.
    """
    listed = meta.get("sequences") or []
    sequences = {(s.get("split"), s.get("name")) for s in listed if isinstance(s, dict)}
    splits = {split for split, _ in sequences}
    foreign = []
    for entry in root.iterdir():
        if entry.name == meta_file and stat.S_ISREG(entry.lstat().st_mode):
            continue
        if entry.name in splits and entry.is_dir() and not entry.is_symlink():
            for sequence in entry.iterdir():
                if (
                    (entry.name, sequence.name) not in sequences
                    or not sequence.is_dir()
                    or sequence.is_symlink()
                ):
                    foreign.append(sequence)
                    continue
                foreign.extend(
                    _foreign_in(sequence, {**SEQUENCE_TREE, layout.test_csv_path(sequence).name: None})
                )
            continue
        if entry.name == preview_dir and entry.is_dir() and not entry.is_symlink():
            pictures = {f"{name}.png" for _, name in sequences} | set(preview_files)
            foreign.extend(
                e for e in entry.iterdir() if e.name not in pictures or not stat.S_ISREG(e.lstat().st_mode)
            )
            continue
        foreign.append(entry)
    return sorted(foreign)
