"""The data configs: defaults, YAML round trip, validation, the preprocess file formats."""

from __future__ import annotations

import pytest
import yaml

from evstereo.config import ConfigError, apply_overrides, from_dict, save_yaml, to_dict
from evstereo.data import DEFAULT_NIGHT_SEQUENCES, DataConfig, RepresentationConfig, load_data_config


def test_defaults_are_the_dsec_configuration():
    config = DataConfig()
    assert config.representation == RepresentationConfig(10, "count", None, 50_000, 50_000.0)
    assert config.representation.events_for(480, 640) == 5_000_000
    assert config.crop == (432, 576) and config.vflip_probability == 0.5
    assert config.pad_multiple is None  # the model's multiple in an experiment (engine.config.resolve)
    assert config.night_sequences == DEFAULT_NIGHT_SEQUENCES
    assert config.role_splits == ("ablation_train", "ablation_val", "test")


def test_yaml_round_trip_and_overrides(tmp_path):
    config = DataConfig(root="/data/dsec", crop=None, sequences=("thun_00_a",))
    path = save_yaml(config, tmp_path / "data.yaml")
    assert from_dict(DataConfig, yaml.safe_load(path.read_text())) == config
    changed = apply_overrides(config, ["crop=[96, 128]", "representation.window=time", "val_split="])
    assert changed.crop == (96, 128) and changed.representation.window == "time"
    assert changed.role_splits == ("ablation_train", "test")
    assert to_dict(changed)["representation"]["num_events"] is None  # N_e: the default 5,000,000


@pytest.mark.parametrize(
    "data, message",
    [
        ({"representation": {"num_channels": 200}}, "num_channels must be in 1..127"),
        ({"representation": {"window": "both"}}, "must be one of"),
        ({"representation": {"tau_us": 0}}, "tau_us must be > 0"),
        ({"crop": [0, 10]}, "crop must be two positive integers"),
        ({"vflip_probability": 2}, "vflip_probability must be in"),
        ({"pad_multiple": 0}, "data.pad_multiple must be a whole number from 1 to 1,024, got 0"),
        ({"ablation_val_fraction": 1.0}, "ablation_val_fraction"),
    ],
)
def test_invalid_values_are_named(data, message):
    with pytest.raises(ConfigError, match=message):
        from_dict(DataConfig, data)


def test_load_data_config_takes_a_data_section_or_the_top_level(tmp_path):
    top = tmp_path / "top.yaml"
    top.write_text(yaml.safe_dump({"root": "/a", "cache_dir": "/c"}))
    nested = tmp_path / "nested.yaml"
    nested.write_text(yaml.safe_dump({"data": {"root": "/a", "cache_dir": "/c"}, "optim": {"lr": 1e-3}}))
    assert load_data_config(top) == load_data_config(nested) == DataConfig(root="/a", cache_dir="/c")
    assert load_data_config(nested, ["data.num_workers=4", "pad_multiple=48"]).num_workers == 4
    with pytest.raises(ConfigError, match=r"nested.yaml: unknown config key 'data.bogus'"):
        nested.write_text(yaml.safe_dump({"data": {"bogus": 1}}))
        load_data_config(nested)
    with pytest.raises(ConfigError, match="config file not found"):
        load_data_config(tmp_path / "absent.yaml")
