import math

import pytest
import torch

from evstereo.metrics import MetricsTable, consistency_scores, image_errors, psnr, ssim, summarize


def test_hand_computed_2x2():
    prediction = torch.tensor([[1.0, 2.0], [3.5, 10.0]])
    target = torch.tensor([[1.5, 2.0], [1.0, 0.0]])
    valid = torch.tensor([[True, True], [True, False]])
    errors = image_errors(prediction, target, valid, "thun_01_a", 7)
    result = summarize([errors])["pooled"]
    # absolute errors 0.5, 0, 2.5 on the three valid pixels
    assert result.mae == pytest.approx(1.0)
    assert result.rmse == pytest.approx(math.sqrt((0.25 + 0 + 6.25) / 3))
    assert result.pe1 == pytest.approx(100 / 3) and result.pe2 == pytest.approx(100 / 3)
    assert result.num_pixels == 3 and result.density == 1.0


def test_pooled_and_per_image_mean_differ_as_defined():
    valid = torch.ones(2, 2, dtype=torch.bool)
    one = image_errors(torch.full((2, 2), 1.0), torch.zeros(2, 2), valid, "a")  # MAE 1 on 4 px
    partial = torch.tensor([[True, False], [False, False]])
    two = image_errors(torch.full((2, 2), 3.0), torch.zeros(2, 2), partial, "b")  # MAE 3 on 1 px
    summary = summarize([one, two])
    assert summary["pooled"].mae == pytest.approx((4 * 1 + 3) / 5)
    assert summary["per_image_mean"].mae == pytest.approx((1 + 3) / 2)


def test_empty_mask_is_nan_with_zero_pixels():
    errors = image_errors(torch.ones(2, 2), torch.zeros(2, 2), torch.zeros(2, 2, dtype=torch.bool))
    pooled = summarize([errors])["pooled"]
    assert pooled.num_pixels == 0 and math.isnan(pooled.mae) and math.isnan(pooled.pe1)
    per_image = summarize([errors])["per_image_mean"]
    assert per_image.num_images == 0 and math.isnan(per_image.rmse)


def test_sparse_predictions_report_density():
    valid = torch.ones(2, 2, dtype=torch.bool)
    predicted = torch.tensor([[True, True], [True, False]])
    errors = image_errors(torch.zeros(2, 2), torch.ones(2, 2), valid, predicted=predicted)
    pooled = summarize([errors])["pooled"]
    assert pooled.density == pytest.approx(0.75) and pooled.num_pixels == 3 and pooled.mae == 1.0


def test_grouping_by_city():
    table = MetricsTable()
    valid = torch.ones(1, 1, dtype=torch.bool)
    for name, value in [("thun_01_a", 1.0), ("thun_01_b", 3.0), ("interlaken_00_a", 5.0)]:
        table.add(image_errors(torch.tensor([[value]]), torch.zeros(1, 1), valid, name))
    groups = table.grouped(lambda s: s.split("_")[0])
    assert groups["thun"]["pooled"].mae == 2.0 and groups["interlaken"]["pooled"].mae == 5.0
    assert table.subset(["thun_01_b"]).overall()["pooled"].mae == 3.0


def test_psnr_hand_computed():
    a = torch.zeros(2, 2, dtype=torch.float64)
    b = torch.tensor([[0.0, 0.0], [0.0, 2.0]], dtype=torch.float64)
    mask = torch.ones(2, 2, dtype=torch.bool)
    assert psnr(a, b, mask) == pytest.approx(10 * math.log10(255**2 / 1.0))
    assert psnr(a, a, mask) == math.inf
    assert math.isnan(psnr(a, b, torch.zeros(2, 2, dtype=torch.bool)))


def test_ssim_of_identical_images_is_one_and_drops_with_noise():
    torch.manual_seed(0)
    image = torch.rand(20, 20, dtype=torch.float64) * 255
    mask = torch.ones(20, 20, dtype=torch.bool)
    assert ssim(image, image, mask) == pytest.approx(1.0)
    assert ssim(image, image + 40 * torch.randn(20, 20, dtype=torch.float64), mask) < 0.9


def test_ssim_single_window_hand_computed():
    a = torch.zeros(7, 7, dtype=torch.float64)
    b = torch.full((7, 7), 10.0, dtype=torch.float64)
    # means 0 and 10, no variance: ((0 + C1) * (0 + C2)) / ((0 + 100 + C1) * (0 + C2))
    c1 = 2.55**2
    assert ssim(a, b, torch.ones(7, 7, dtype=torch.bool)) == pytest.approx(c1 / (100 + c1))


def test_ssim_uses_only_windows_inside_the_mask():
    image = torch.rand(10, 10, dtype=torch.float64) * 255
    other = image.clone()
    other[:, 8:] = 0.0  # differs only where the mask is false
    mask = torch.ones(10, 10, dtype=torch.bool)
    mask[:, 8:] = False
    assert ssim(image, other, mask) == pytest.approx(1.0)


def test_consistency_scores_map_eaa_to_8bit():
    left = torch.zeros(8, 8)
    right = torch.zeros(8, 8)
    right[0, 0] = 2.0 / 255.0  # one grey level apart after mapping [-1, 1] -> [0, 255]
    scores = consistency_scores(left, right, torch.ones(8, 8, dtype=torch.bool))
    assert scores["psnr"] == pytest.approx(10 * math.log10(255**2 / (1 / 64)))
    assert 0.99 < scores["ssim"] <= 1.0


def test_non_finite_predictions_count_as_errors():
    prediction = torch.tensor([[1.0, float("nan")], [float("inf"), 2.5]])
    target = torch.tensor([[1.0, 2.0], [3.0, 2.0]])
    errors = image_errors(prediction, target, torch.ones(2, 2, dtype=torch.bool))
    assert errors.non_finite == 2 and errors.num_pixels == 4
    pooled = summarize([errors])["pooled"]
    # errors 0 and 0.5 on the finite pixels, unbounded on the other two: half the pixels are wrong
    assert pooled.pe1 == pooled.pe2 == 50.0
    assert pooled.mae == math.inf and pooled.rmse == math.inf and pooled.non_finite == 2
    finite = summarize([image_errors(target, target, torch.ones(2, 2, dtype=torch.bool))])["pooled"]
    assert finite.mae == 0.0 and finite.non_finite == 0
