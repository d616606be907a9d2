"""One config loader (``configfiles.from_mapping``) behind every config type: unknown names
with a suggestion, values of the field's type, nested configs, the class's range checks with
the file in front, and a round trip of every packaged default."""

from __future__ import annotations

import dataclasses

import pytest

from ogm2pgbm_jax.configfiles import from_mapping
from ogm2pgbm_jax.errors import ParameterError
from ogm2pgbm_jax.filters.config import FilterConfig
from ogm2pgbm_jax.gbl.config import GBLConfig, load_config
from ogm2pgbm_jax.pgbm import PgbmConfig
from ogm2pgbm_jax.sensors.lidar import LidarSpec
from ogm2pgbm_jax.sim import SimConfig
from ogm2pgbm_jax.sim.agents import AgentSpec
from ogm2pgbm_jax.sim.world import WorldConfig

LOADERS = {
    "filter": (FilterConfig, FilterConfig.from_dict),
    "gbl": (GBLConfig, lambda d, where: load_config(d)),
    "world": (WorldConfig, WorldConfig.from_dict),
    "agents": (AgentSpec, AgentSpec.from_dict),
    "lidar": (LidarSpec, LidarSpec.from_dict),
    "pgbm": (PgbmConfig, PgbmConfig.from_dict),
    "sim": (SimConfig, SimConfig.from_dict),
}


def _load(kind, d):
    cls, fn = LOADERS[kind]
    return fn(d, "config")


def _a_number_field(cls):
    # (not alpha1 .. alpha5: a typo of one is as close to the others)
    for f in dataclasses.fields(cls):
        if type(f.default) is float and not f.name[-1].isdigit():
            return f.name, f.default
    raise AssertionError(cls)


@pytest.mark.parametrize("kind", sorted(LOADERS))
def test_a_misspelled_field_is_one_line_with_the_right_name(kind):
    cls = LOADERS[kind][0]
    name, _ = _a_number_field(cls)
    typo = name[:-1] + ("x" if name[-1] != "x" else "y")
    with pytest.raises(ParameterError) as err:
        _load(kind, {typo: 1.0})
    text = str(err.value)
    assert "\n" not in text and repr(typo) in text and f"did you mean {name!r}" in text


@pytest.mark.parametrize("kind", sorted(LOADERS))
def test_a_value_of_the_wrong_type_names_the_field(kind):
    cls = LOADERS[kind][0]
    name, _ = _a_number_field(cls)
    with pytest.raises(ParameterError, match=name) as err:
        _load(kind, {name: "fast"})
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("kind", sorted(LOADERS))
def test_numbers_take_their_field_type_and_the_defaults_round_trip(kind):
    cls = LOADERS[kind][0]
    name, default = _a_number_field(cls)
    whole = float(int(default) + 1)
    got = _load(kind, {name: int(whole)})          # YAML writes 2 for 2.0
    assert getattr(got, name) == whole and type(getattr(got, name)) is float
    base = cls()
    d = base.to_dict() if hasattr(base, "to_dict") else dataclasses.asdict(base)
    assert _load(kind, d) == base


def test_nested_configs_are_checked_with_their_path():
    with pytest.raises(ParameterError, match=r"config: world_config: unknown world field "
                                              r"'tabel_area'; did you mean 'table_area'"):
        SimConfig.from_dict({"world_config": {"tabel_area": 3.0}})
    sim = SimConfig.from_dict({"lidar": {"num_beams": 181, "fov_deg": 180.0, "range_max": 8.0},
                               "agents": {}})
    assert sim.lidar.num_beams == 181 and sim.agents == AgentSpec()
    with pytest.raises(ParameterError, match="expected a mapping of AgentSpec fields"):
        SimConfig.from_dict({"agents": [1, 2]})


def test_range_checks_speak_with_the_source_in_front():
    with pytest.raises(ParameterError, match=r"^my.yaml: .*window must be an integer >= 1"):
        from_mapping(GBLConfig, {"window": 0}, "my.yaml", "GBL parameter")
    with pytest.raises(ParameterError, match=r"^my.yaml: GBL parameter window must be like 10"):
        from_mapping(GBLConfig, {"window": 2.5}, "my.yaml", "GBL parameter")
    with pytest.raises(ParameterError, match=r"odom_sigma_xy must be like \(0.005, 0.03\)"):
        from_mapping(GBLConfig, {"odom_sigma_xy": [0.1]}, "my.yaml", "GBL parameter")
