"""Configuration: defaults, TOML round trip, and clear errors for bad input."""

import pytest

from pyotm import config
from pyotm.errors import UserError


def test_toml_round_trip(tmp_path):
    c = config.merge(config.defaults(), {"run": {"t_end_s": 1e-5, "threads": 2},
                                         "material": {"yield_stress": 2.5e8}}, "test")
    path = tmp_path / "c.toml"
    path.write_text(config.to_toml(c))
    assert config.load_toml(path) == c


@pytest.mark.parametrize("overrides, message", [
    ({"nonsense": {}}, "unknown section"),
    ({"run": {"t_end": 1.0}}, "unknown parameter 't_end'"),
    ({"run": {"frames": "ten"}}, "frames"),
    ({"erosion": {"enabled": 1}}, "enabled"),
    ({"solver": {"cfl": True}}, "cfl"),
])
def test_bad_keys_and_types_are_named(overrides, message):
    with pytest.raises(UserError, match=message):
        config.merge(config.defaults(), overrides, "test")


@pytest.mark.parametrize("section, key, value", [
    ("run", "t_end_s", 0.0), ("run", "t_end_s", -1e-6), ("resolution", "spacing_m", -1e-3),
    ("resolution", "layers", 0), ("solver", "cfl", 1.5), ("solver", "tol0", 1.0),
    ("geometry", "thickness_m", 0.0), ("run", "threads", 0),
])
def test_out_of_range_values_are_named(section, key, value):
    c = config.merge(config.defaults(), {section: {key: value}}, "test")
    with pytest.raises(UserError, match=rf"\[{section}\] {key} = "):
        config.validate(c)


def test_unparsable_and_missing_files(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[run\nt_end_s = ")
    with pytest.raises(UserError, match="does not parse"):
        config.load_toml(bad)
    with pytest.raises(UserError, match="does not exist"):
        config.load_toml(tmp_path / "missing.toml")
