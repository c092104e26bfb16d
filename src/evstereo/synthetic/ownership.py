"""Which entries of a synthetic data set's folder a generation wrote, judged from its ``meta.yaml``.

``evstereo synth --force`` replaces a folder only when everything in it came from a generation:
``meta.yaml``, the split folders holding the sequences that ``meta.yaml`` lists (each with the DSEC
layout's ``events/``, ``disparity/``, ``calibration/`` and, for test sequences, ``<seq>.csv``) and
``preview/<seq>.png`` with the families overview. Anything else (notes, a ``runs/`` folder, a cache, a stray sequence) is the
user's, and its presence makes the replacement refused.
"""

from __future__ import annotations

from pathlib import Path

from evstereo.data.layout import SEQUENCE_ENTRIES, test_csv_path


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
        if entry.name == meta_file and entry.is_file():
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
                allowed = {*SEQUENCE_ENTRIES, test_csv_path(sequence).name}
                foreign.extend(e for e in sequence.iterdir() if e.name not in allowed)
            continue
        if entry.name == preview_dir and entry.is_dir() and not entry.is_symlink():
            pictures = {f"{name}.png" for _, name in sequences} | set(preview_files)
            foreign.extend(e for e in entry.iterdir() if e.name not in pictures or not e.is_file())
            continue
        foreign.append(entry)
    return sorted(foreign)
