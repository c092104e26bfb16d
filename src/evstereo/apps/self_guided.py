"""The self-guided rows of a report: a hint-trained model given the proxy labels of each frame's own
events as hints (no ground truth anywhere), beside the proxies alone on the pixels they label."""

from __future__ import annotations

import torch

from evstereo.data import DsecStereo
from evstereo.guidance import ProxyHints, precompute_proxies
from evstereo.limits import available_cores
from evstereo.metrics import MetricsTable, image_errors
from evstereo.training.evaluation import evaluate_model


def self_guided_tables(model, dataset: DsecStereo, device: torch.device, max_disparity: int) -> dict:
    """``{"self_guided": MetricsTable, "proxies": MetricsTable}`` of ``dataset`` (with ground truth):
    the model with proxy hints on every pixel, and the proxies alone on theirs. The data set's hint
    source is left as it was."""
    requests = [dataset.hint_request(i) for i in range(len(dataset))]
    stored = precompute_proxies(requests, max_disparity, threads=available_cores())
    proxies = MetricsTable()
    for index, request in enumerate(requests):
        number, frame = dataset.locate(index)
        truth = torch.from_numpy(dataset.sequences[number].disparity(frame))
        hints = stored[(request.sequence, request.timestamp_us)].maps()
        proxies.add(
            image_errors(
                torch.from_numpy(hints.disparity),
                truth,
                truth > 0,
                request.sequence,
                request.timestamp_us,
                torch.from_numpy(hints.confidence > 0),
            )
        )
    previous = dataset.hint_source
    dataset.hint_source = ProxyHints(max_disparity, stored=stored)
    try:
        guided = evaluate_model(model, dataset, device).table
    finally:
        dataset.hint_source = previous
    return {"self_guided": guided, "proxies": proxies}
