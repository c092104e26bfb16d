"""The experiment config: one owner per parameter, minimal packaged YAMLs, configs of earlier versions."""

from __future__ import annotations

import copy
import dataclasses
from importlib import resources

import pytest
import torch
import yaml

from conftest import REPO_ROOT
from evstereo.config import ConfigError, to_dict
from evstereo.experiment.checkpoint import CheckpointError, save_checkpoint
from evstereo.experiment.config import (
    ExperimentConfig,
    experiment_from_dict,
    load_experiment,
    resolve,
    saved_experiment,
)
from evstereo.experiment.loading import check_model_memory, load_trained_model
from evstereo.limits import LimitError
from evstereo.models import EVMGDispNet, ModelConfig, create_model
from evstereo.models.config import MODEL_WIDTHS
from evstereo.models.mga import MultiScaleDeformableAttention
from evstereo.models.ops import ModulatedDeformConv2d
from evstereo.training.trainer import parameter_groups

PACKAGED = ("demo.yaml", "dsec.yaml", "tiny.yaml")


def leaves(document: dict, prefix: str = ""):
    for key, value in document.items():
        if isinstance(value, dict):
            yield from leaves(value, f"{prefix}{key}.")
        else:
            yield f"{prefix}{key}", value


@pytest.mark.parametrize("name", PACKAGED)
def test_packaged_configs_list_only_what_differs_from_the_defaults(name):
    document = yaml.safe_load(resources.files("evstereo").joinpath("configs", name).read_text())
    defaults = dict(leaves(to_dict(ExperimentConfig())))
    loaded = dict(leaves(to_dict(load_experiment(REPO_ROOT / "configs" / name))))
    repeated = [key for key, _ in leaves(document) if loaded[key] == defaults[key]]
    assert not repeated, f"{name} repeats defaults: {repeated}"


def test_the_disparity_range_is_the_models_alone():
    with pytest.raises(
        ConfigError, match=r"loss.max_disparity is no longer a setting: .*model.max_disparity"
    ):
        experiment_from_dict({"loss": {"max_disparity": 96}})
    with pytest.raises(ConfigError, match="loss.max_disparity is no longer a setting"):
        load_experiment(REPO_ROOT / "configs" / "tiny.yaml", ["loss.max_disparity=96"])
    assert "max_disparity" not in to_dict(ExperimentConfig())["loss"]


def test_num_channels_come_from_the_representation():
    config = resolve(experiment_from_dict({"data": {"representation": {"num_channels": 6}}}))
    assert config.model.num_channels == 6 == EVMGDispNet(config.model).eaa.to_weights.out_channels
    with pytest.raises(ConfigError, match=r"model.num_channels=6 but data.representation.num_channels=10"):
        resolve(experiment_from_dict({"model": {"num_channels": 6}}))
    assert resolve(experiment_from_dict({"model": {"num_channels": 10}})).model.num_channels == 10


def test_the_padding_multiple_is_the_models():
    assert resolve(ExperimentConfig()).data.pad_multiple == EVMGDispNet.size_multiple == 24
    for fine in (1, 48):
        assert resolve(experiment_from_dict({"data": {"pad_multiple": fine}})).data.pad_multiple == fine
    with pytest.raises(ConfigError, match="data.pad_multiple=20 is not a multiple of the model's 24"):
        resolve(experiment_from_dict({"data": {"pad_multiple": 20}}))


def earlier_version_config(tiny_tree) -> dict:
    """A resolved config as the version before this one saved it."""
    config = to_dict(
        resolve(load_experiment(REPO_ROOT / "configs" / "tiny.yaml", [f"data.root={tiny_tree}"]))
    )
    config["loss"]["max_disparity"] = float(config["model"]["max_disparity"])
    del config["optim"]["offset_lr_factor"], config["train"]["sync_batchnorm"]
    return config


def test_configs_saved_by_the_earlier_version_read_as_their_run(tiny_tree):
    old = earlier_version_config(tiny_tree)
    config = saved_experiment(copy.deepcopy(old))
    assert config.optim.offset_lr_factor == 1.0 and config.train.sync_batchnorm is False
    assert config.model.max_disparity == old["model"]["max_disparity"]
    old["loss"]["max_disparity"] = 96.0
    with pytest.raises(ConfigError, match="loss.max_disparity=96.0 differs from model.max_disparity=48"):
        saved_experiment(old)


def test_a_checkpoint_of_the_earlier_version_loads(tiny_tree, tmp_path):
    old = earlier_version_config(tiny_tree)
    model = create_model(saved_experiment(old).model)
    path = save_checkpoint(tmp_path / "old.pt", config=old, model=model)
    loaded, config, _ = load_trained_model(path)
    assert config.loss == saved_experiment(old).loss
    assert all(torch.equal(a, b) for a, b in zip(loaded.state_dict().values(), model.state_dict().values()))


def test_offset_predictors_train_at_a_tenth_of_the_learning_rate():
    model = create_model("small")
    optim = ExperimentConfig().optim
    base, offsets = parameter_groups(model, optim)
    expected = [m.offset_mask for m in model.modules() if isinstance(m, ModulatedDeformConv2d)]
    expected += [m.sampling_offsets for m in model.modules() if isinstance(m, MultiScaleDeformableAttention)]
    assert expected and {id(p) for m in expected for p in m.parameters()} == {
        id(p) for p in offsets["params"]
    }
    everything = [id(p) for p in base["params"]] + [id(p) for p in offsets["params"]]
    assert sorted(everything) == sorted(id(p) for p in model.parameters())
    assert offsets["lr"] == pytest.approx(0.1 * base["lr"]) and base["lr"] == optim.lr
    optimizer = torch.optim.Adam(parameter_groups(model, optim), lr=optim.lr)
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda step: 0.5)
    optimizer.step()
    scheduler.step()
    assert [g["lr"] for g in optimizer.param_groups] == pytest.approx([0.5 * optim.lr, 0.05 * optim.lr])
    single = parameter_groups(model, dataclasses.replace(optim, offset_lr_factor=1.0))
    assert len(single) == 1 and len(single[0]["params"]) == len(list(model.parameters()))
    with pytest.raises(ConfigError, match="offset_lr_factor must be > 0"):
        dataclasses.replace(optim, offset_lr_factor=0.0)


def test_the_dsec_config_is_the_paper_recipe_that_fits_four_24_gb_cards():
    config = resolve(load_experiment(REPO_ROOT / "configs" / "dsec.yaml"))
    assert (config.model.mga_layers, config.model.mga_ffn_channels) == (1, 256)  # docs/gpu.md
    assert not config.model.checkpoint_mga and config.train.accumulate_steps == 1
    assert config.optim.offset_lr_factor == 0.1 and config.train.sync_batchnorm
    assert (config.train.batch_size, config.data.crop, config.model.max_disparity) == (16, (432, 576), 192)
    small = resolve(load_experiment(REPO_ROOT / "configs" / "demo.yaml")).model
    assert (small.mga_layers, small.mga_ffn_channels) == (1, 64)


@pytest.mark.parametrize(
    "data, message",
    [
        ({"seed": -1}, "seed must be a whole number from 0 to 4,294,967,295, got -1"),
        ({"seed": 1e23}, "seed must be a whole number from 0 to 4,294,967,295, got 99999999999999991611392"),
        ({"model": {"fpn_channels": 1_000_000}}, "model.fpn_channels must be a whole number from 1 to 4,096"),
        ({"model": {"mga_layers": 10_000}}, "model.mga_layers must be a whole number from 0 to 64"),
        (
            {"model": {"feature_blocks": [3, 4, 600]}},
            "model.feature_blocks[2] must be a whole number from 1 to 64",
        ),
        (
            {"model": {"max_disparity": 12 * 10**6}},
            "model.max_disparity must be a whole number from 1 to 8,192",
        ),
        ({"data": {"pad_multiple": 10_000_000}}, "data.pad_multiple must be a whole number from 1 to 1,024"),
        ({"data": {"num_workers": 100_000}}, "data.num_workers must be a whole number from 0 to 64"),
    ],
)
def test_sizes_counts_and_seeds_are_bounded_where_the_config_is_read(data, message):
    with pytest.raises(LimitError) as raised:
        experiment_from_dict(data)
    assert message in str(raised.value)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        (
            {"fpn_channels": 1_000_000},
            "model.fpn_channels must be a whole number from 1 to 4,096, got 1000000",
        ),
        ({"mga_ffn_channels": 10**9}, "model.mga_ffn_channels must be a whole number from 1 to 4,096"),
        ({"mga_points": 1000}, "model.mga_points must be a whole number from 0 to 64"),
        ({"max_disparity": 12 * 10**6}, "model.max_disparity must be a whole number from 1 to 8,192"),
    ],
)
def test_a_model_config_made_in_python_is_bounded_where_it_is_made(changes, message):
    """The Python API's ``ModelConfig`` (and so ``create_model``) checks the bounds itself, not only
    the experiment config that holds one."""
    with pytest.raises(LimitError) as raised:
        create_model(ModelConfig(preset="small", **changes))
    assert message in str(raised.value)
    assert ModelConfig(preset="small", fpn_channels=4096).fpn_channels == 4096  # the bound itself is taken


def test_a_received_checkpoint_whose_config_asks_for_a_huge_model_is_refused_before_building_it(tmp_path):
    config = to_dict(resolve(ExperimentConfig(model=ModelConfig(preset="small"))))
    path = save_checkpoint(
        tmp_path / "received.pt", config=config, model=create_model(ModelConfig(preset="small"))
    )
    state = torch.load(path, weights_only=True)
    state["config"]["model"]["fpn_channels"] = 1_000_000
    torch.save(state, path)
    with pytest.raises(CheckpointError, match=f"{path}: its config is refused: model.fpn_channels must be"):
        load_trained_model(path)


def test_a_model_within_the_bounds_but_beyond_the_memory_is_refused_before_allocating():
    wide = ModelConfig(preset="small", **dict.fromkeys(MODEL_WIDTHS, 4096))
    with pytest.raises(
        LimitError, match=r"training of a model of [\d,]+ parameters needs at least [\d,.]+ GiB"
    ):
        check_model_memory(wide, "the config's model", "training")
    assert check_model_memory(ModelConfig(preset="small"), "small") == sum(
        p.numel() for p in create_model(ModelConfig(preset="small")).parameters()
    )
