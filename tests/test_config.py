from dataclasses import dataclass, field
from typing import Literal

import pytest
import yaml

from evstereo.config import ConfigError, apply_overrides, diff, from_dict, load_yaml, save_yaml, to_dict


@dataclass(frozen=True)
class Inner:
    rate: float = 0.5
    size: tuple[int, int] = (3, 4)


@dataclass(frozen=True)
class Outer:
    name: str = "x"
    count: int = 1
    mode: Literal["a", "b"] = "a"
    limit: float | None = None
    inner: Inner = field(default_factory=Inner)


def test_round_trip_through_yaml(tmp_path):
    config = Outer(name="y", count=3, inner=Inner(rate=0.25, size=(5, 6)))
    path = save_yaml(config, tmp_path / "c.yaml")
    assert load_yaml(Outer, path) == config


def test_overrides_parse_values_as_yaml_and_numbers_with_exponents():
    config = apply_overrides(
        Outer(), ["count=7", "inner.size=[1, 2]", "inner.rate=3e-3", "limit=null", "mode=b"]
    )
    assert config == Outer(count=7, mode="b", inner=Inner(rate=0.003, size=(1, 2)))


@pytest.mark.parametrize(
    "data, message",
    [
        ({"cuont": 1}, "unknown config key 'cuont'; known keys: count, inner, limit, mode, name"),
        ({"count": "many"}, "count: expected an integer, got 'many'"),
        ({"count": True}, "count: expected an integer"),
        ({"mode": "c"}, r"mode: must be one of \['a', 'b'\]"),
        ({"inner": {"size": [1, 2, 3]}}, r"inner.size: expected 2 values, got 3"),
        ({"inner": {"rate": "fast"}}, "inner.rate: expected a number, got 'fast'"),
        ({"inner": {"rate": "nan"}}, "inner.rate: expected a number, got 'nan'"),
    ],
)
def test_bad_values_name_the_key(data, message):
    with pytest.raises(ConfigError, match=message):
        from_dict(Outer, data)


def test_bad_override_names_the_key():
    with pytest.raises(ConfigError, match="unknown config key 'inner.speed'"):
        apply_overrides(Outer(), ["inner.speed=1"])
    with pytest.raises(ConfigError, match="must look like key=value"):
        apply_overrides(Outer(), ["count"])


def test_diff_lists_every_difference():
    a = to_dict(Outer())
    b = to_dict(Outer(count=2, inner=Inner(rate=1.0)))
    assert diff(a, b) == ["count: 1 != 2", "inner.rate: 0.5 != 1.0"]


def test_missing_and_invalid_files(tmp_path):
    with pytest.raises(ConfigError, match="config file not found"):
        load_yaml(Outer, tmp_path / "absent.yaml")
    (tmp_path / "bad.yaml").write_text("name: [unclosed")
    with pytest.raises(ConfigError, match="bad.yaml: not valid YAML"):
        load_yaml(Outer, tmp_path / "bad.yaml")


def _alias_bomb(levels: int, fan_out: int = 9) -> str:
    """A YAML value whose ``levels`` nested aliases repeat ``fan_out`` items ``fan_out ** levels`` times."""
    lines = [f"- &a0 [{', '.join(['lol'] * fan_out)}]"]
    for level in range(1, levels + 1):
        lines.append(f"- &a{level} [{', '.join([f'*a{level - 1}'] * fan_out)}]")
    return "[" + ", ".join(line[2:] for line in lines) + "]"


def test_an_alias_bomb_is_refused_in_a_file_and_in_an_override_in_a_short_line(tmp_path):
    # Five levels: 9**5 = 59,049 values from 300 bytes; the eight made a 351 MB error line.
    bomb = _alias_bomb(5)
    path = tmp_path / "bomb.yaml"
    path.write_text(f"name: {bomb}\n")
    with pytest.raises(ConfigError, match="aliases are not accepted at line 1") as raised:
        load_yaml(Outer, path)
    assert str(raised.value).startswith(f"{path}: not valid YAML (found the alias *a0")
    with pytest.raises(ConfigError, match="aliases are not accepted") as raised:
        apply_overrides(Outer(), [f"name={bomb}"])
    assert len(str(raised.value)) < 400 and "\n" not in str(raised.value)


def test_an_error_quotes_at_most_a_bounded_part_of_a_long_value():
    long_list = list(range(100_000))
    with pytest.raises(ConfigError, match=r"expected a string, got \[0, 1, 2") as raised:
        from_dict(Outer, {"name": long_list})
    assert len(str(raised.value)) < 300 and "characters)" in str(raised.value)


def test_files_the_package_wrote_may_hold_aliases_but_not_a_bomb_or_a_cycle():
    from evstereo.config import MAX_YAML_VALUES, dump_yaml, parse_yaml

    shared = [1.0, 2.0]
    assert parse_yaml("a: &m [1.0, 2.0]\nb: *m\n", aliases=True) == {"a": shared, "b": shared}
    assert "*" not in dump_yaml({"a": shared, "b": shared})  # the package writes none
    assert 9**7 > MAX_YAML_VALUES
    with pytest.raises(yaml.YAMLError, match="its aliases expand to more than 1,000,000 values"):
        parse_yaml(f"name: {_alias_bomb(7)}\n", aliases=True)
    with pytest.raises(yaml.YAMLError, match="a node contains itself"):
        parse_yaml("a: &loop [1, *loop]\n", aliases=True)
