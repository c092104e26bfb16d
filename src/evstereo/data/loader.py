"""The DataLoader that training reads :class:`~evstereo.data.dataset.DsecStereo` through.

The order of the samples is the caller's: training takes one epoch's share of a
:class:`~torch.utils.data.DistributedSampler` (shuffled with the run's seed, split among the
processes; on resume, the rest of the interrupted epoch) and hands the indices here.

>>> import torch
>>> from torch.utils.data import TensorDataset
>>> loader = make_loader(TensorDataset(torch.arange(10)), batch_size=4, indices=[9, 0, 3, 5, 1])
>>> [batch[0].tolist() for batch in loader]
[[9, 0, 3, 5]]
"""

from __future__ import annotations

from collections.abc import Sequence

from torch.utils.data import DataLoader, Dataset, Sampler


class IndexSampler(Sampler):
    """Yields a fixed list of indices, in order."""

    def __init__(self, indices: Sequence[int]):
        self.indices = list(indices)

    def __iter__(self):
        return iter(self.indices)

    def __len__(self) -> int:
        return len(self.indices)


def make_loader(
    dataset: Dataset,
    batch_size: int,
    indices: Sequence[int] | None = None,
    *,
    num_workers: int = 0,
    pin_memory: bool = False,
) -> DataLoader:
    """Batches of ``batch_size`` samples of ``dataset`` at ``indices`` (default: all, in order),
    with PyTorch's default collation of the sample dicts; the last incomplete batch is dropped.

    ``num_workers`` worker processes load the samples (0: this process); they are started for each
    pass over the loader and seeded from torch's global generator, as PyTorch does, so
    ``torch.manual_seed`` (or ``dataset.augmentation_seed``) makes the augmentation repeat.
    Samples must share their tensor shapes (DsecStereo's do: crops in training, padding otherwise).
    """
    if indices is None:
        indices = range(len(dataset))
    return DataLoader(
        dataset,
        batch_size=batch_size,
        sampler=IndexSampler(indices),
        num_workers=num_workers,
        drop_last=True,
        pin_memory=pin_memory,
        persistent_workers=False,
    )
