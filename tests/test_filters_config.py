"""Filter settings: nav2 / ROS 1 / GMCL parameter files, the configs/ folder, bad input."""

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from ogm2pgbm_jax.errors import ParameterError
from ogm2pgbm_jax.filters import FilterConfig, amcl, gmcl
from ogm2pgbm_jax.filters import config as cfgmod

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def test_field_table_matches_the_dataclass():
    fields = {f.name: f.default for f in dataclasses.fields(FilterConfig)}
    assert set(fields) == set(cfgmod._FIELDS)
    for name, (default, _) in cfgmod._FIELDS.items():
        assert fields[name] == default, name


def test_nav2_defaults_file_is_nav2s_defaults():
    cfg = FilterConfig.from_yaml(CONFIGS / "nav2_amcl_defaults.yaml")
    assert cfg == FilterConfig()
    assert cfg.odom_model_type == "diff-corrected" and cfg.max_beams == 60


def test_paper_configs_load_unchanged():
    a = amcl(CONFIGS / "amcl_paper.yaml").config
    assert (a.odom_model_type, a.alpha3, a.alpha5, a.max_beams) == ("omni", 0.8, 0.1, 30)
    assert (a.min_particles, a.max_particles, a.pf_err, a.laser_likelihood_max_dist) == (500, 5000, 0.01, 2.5)
    assert (a.update_min_d, a.update_min_a, a.recovery_alpha_fast) == (0.2, 0.5, 0.0)
    assert not a.is_gmcl and math.isinf(a.max_odom_jump)
    g = gmcl(CONFIGS / "gmcl_paper.yaml").config
    assert g.use_optimal_filter and g.use_intelligent_filter and g.use_self_adaptive
    assert (g.N_aux_particles, g.crossover_alpha, g.mutation_probability) == (10, 0.5, 0.1)
    assert (g.energy_map_resolution, g.energy_threshold, g.max_particles) == (0.2, 0.05, 2000)
    assert g.max_odom_jump == 2.0
    for name, factory in (("amcl_recovery.yaml", amcl), ("gmcl_recovery.yaml", gmcl)):
        r = factory(CONFIGS / name)
        assert (r.config.recovery_alpha_slow, r.config.recovery_alpha_fast) == (0.001, 0.1)
        assert r.kernel.recovery
        base = (a if name.startswith("amcl") else g).replace(recovery_alpha_slow=0.001,
                                                               recovery_alpha_fast=0.1)
        assert r.config == base
    # AMCL on the GMCL file: the AMCL it is built on.
    a2 = amcl(CONFIGS / "gmcl_paper.yaml").config
    assert not a2.is_gmcl and a2.max_particles == 2000


def test_nav2_names_values_and_nesting(tmp_path):
    doc = {"my_ns": {"amcl": {"ros__parameters": {
        "alpha1": 0.1, "robot_model_type": "nav2_amcl::OmniMotionModel", "max_beams": 30,
        "pf_err": 0.02, "global_frame_id": "map", "initial_pose": {"x": 1.0, "y": 2.0, "yaw": 0.5},
    }}}}
    p = tmp_path / "nav2.yaml"
    p.write_text(yaml.safe_dump(doc))
    cfg = FilterConfig.from_yaml(p)
    assert (cfg.alpha1, cfg.odom_model_type, cfg.max_beams, cfg.pf_err) == (0.1, "omni-corrected", 30, 0.02)
    np.testing.assert_allclose(cfg.initial_pose, [1.0, 2.0, 0.5])
    assert FilterConfig.from_dict({"robot_model_type": "differential"}).odom_model_type == "diff-corrected"


def test_ros1_names_map_to_nav2_names():
    cfg = FilterConfig.from_dict({"odom_alpha2": 0.3, "laser_z_hit": 0.9, "laser_sigma_hit": 0.1,
                                  "kld_err": 0.02, "kld_z": 3.0, "laser_max_beams": 40,
                                  "odom_model_type": "diff", "initial_cov_xx": 0.1})
    assert (cfg.alpha2, cfg.z_hit, cfg.sigma_hit, cfg.pf_err, cfg.pf_z, cfg.max_beams) == \
        (0.3, 0.9, 0.1, 0.02, 3.0, 40)
    assert cfg.odom_model_type == "diff" and cfg.initial_cov[0, 0] == 0.1


def test_overrides_take_precedence_and_keep_floats_traced():
    f = amcl(CONFIGS / "amcl_paper.yaml", max_particles=600, odom_alpha1=0.05)
    assert f.config.max_particles == 600 and f.config.alpha1 == 0.05
    assert f.kernel.max_particles == 600
    p = f.params
    assert p.alphas.dtype == np.float32 and p.alphas[0] == np.float32(0.05)
    assert p.min_particles.dtype == np.int32
    # Equal settings give equal (hashable) kernels: shared compiled code.
    assert hash(amcl(max_particles=700).kernel) == hash(amcl(max_particles=700).kernel)
    assert amcl(max_particles=700).kernel == amcl(max_particles=700, alpha1=0.9).kernel
    assert amcl().kernel != gmcl().kernel


def one_line(exc):
    msg = str(exc.value)
    assert "\n" not in msg
    return msg


def test_unknown_parameter_names_the_closest():
    with pytest.raises(ParameterError) as e:
        FilterConfig.from_dict({"z_hitt": 0.5})
    assert "unknown parameter 'z_hitt'" in one_line(e) and "did you mean 'z_hit'" in one_line(e)
    with pytest.raises(ParameterError) as e:
        amcl(laser_sigma_hi=0.2)
    assert "did you mean 'laser_sigma_hit'" in one_line(e)
    with pytest.raises(ParameterError) as e:
        FilterConfig.from_dict({"laser_model_type": "likelihood_feild"})
    assert "did you mean 'likelihood_field'" in one_line(e)


def test_bad_values_are_one_line_errors(tmp_path):
    with pytest.raises(ParameterError) as e:
        FilterConfig.from_dict({"alpha3": -0.1})
    assert "alpha3 must be >= 0" in one_line(e)
    with pytest.raises(ParameterError) as e:
        amcl(min_particles=3000, max_particles=2000)
    assert one_line(e) == "amcl: min_particles (3000) must not exceed max_particles (2000)"
    for bad in ({"max_beams": 1}, {"pf_err": 0.0}, {"sigma_hit": 0}, {"resample_interval": 0},
                {"max_particles": 2.5}, {"do_beamskip": "yes"}, {"odom_model_type": "tank"},
                {"crossover_alpha": 1.5}, {"z_rand": float("nan")}):
        with pytest.raises(ParameterError) as e:
            FilterConfig.from_dict(bad)
        one_line(e)
    with pytest.raises(ParameterError) as e:
        FilterConfig.from_dict({"odom_alpha1": 0.1, "alpha1": 0.2})
    assert "both set alpha1" in one_line(e)
    p = tmp_path / "bad.yaml"
    p.write_text("amcl:\n  ros__parameters:\n    alpha1: [1\n")
    with pytest.raises(ParameterError) as e:
        FilterConfig.from_yaml(p)
    assert str(p) in one_line(e)
    with pytest.raises(ParameterError, match="not found"):
        FilterConfig.from_yaml(tmp_path / "missing.yaml")
