"""Settings of the particle filters, under the names every ROS user knows.

:class:`FilterConfig` holds every setting of AMCL and GMCL under nav2_amcl's parameter
names (defaults = nav2's), plus GMCL's switches.  It reads, unchanged:

* nav2 parameter files: ``amcl: ros__parameters: {alpha1: ..., robot_model_type: ...}``;
* ROS 1 amcl parameter files / dicts (``odom_alpha1``, ``laser_z_hit``, ``kld_err``,
  ``laser_max_beams``, ``odom_model_type: omni``, ...);
* GMCL's ROS 1 parameters (``use_optimal_filter``, ``N_aux_particles``,
  ``mutation_probability``, ``energy_map_resolution_x``, ``energy_threshold_value``, ...).

Frame ids, topics, publishing rates and the like are accepted and ignored.  An unknown name
is an error that names the closest valid one.

A config splits into the two things a jitted kernel needs (STYLE: shapes static, numbers
traced): :meth:`FilterConfig.static_fields` (model choices, particle and beam counts,
switches) and :meth:`FilterConfig.params` (a :class:`FilterParams` NamedTuple of float32 /
int32 scalars: alphas, z weights, thresholds, ...), so sweeping a number never recompiles.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import os
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from ..configfiles import from_mapping, read_config, unknown_name
from ..errors import ParameterError
from .motion import MOTION_MODELS
from .resampling import RESAMPLERS
from .sensor import LASER_MODELS


class FilterParams(NamedTuple):
    """The traced numbers of a filter (float32 / int32 scalars; see :class:`FilterConfig`)."""

    alphas: Any            # (5,) alpha1 .. alpha5
    z_hit: Any
    z_short: Any
    z_max: Any
    z_rand: Any
    sigma_hit: Any
    lambda_short: Any
    laser_likelihood_max_dist: Any
    laser_max_range: Any
    laser_min_range: Any
    beam_skip_distance: Any
    beam_skip_threshold: Any
    beam_skip_error_threshold: Any
    min_particles: Any     # int32
    pf_err: Any
    pf_z: Any
    recovery_alpha_slow: Any
    recovery_alpha_fast: Any
    resample_interval: Any  # int32
    resample_ess_ratio: Any
    update_min_d: Any
    update_min_a: Any
    dist_threshold: Any
    crossover_alpha: Any
    mutation_probability: Any
    energy_threshold: Any
    max_odom_jump: Any


# Field name -> (default, kind).  kind: "static" (shapes / structure, hashable) or
# "param" (traced).  Defaults are nav2_amcl's; GMCL's own are in GMCL_DEFAULTS.
_FIELDS: dict[str, tuple[Any, str]] = {
    # motion model
    "odom_model_type": ("diff-corrected", "static"),
    "alpha1": (0.2, "param"), "alpha2": (0.2, "param"), "alpha3": (0.2, "param"),
    "alpha4": (0.2, "param"), "alpha5": (0.2, "param"),
    # laser model
    "laser_model_type": ("likelihood_field", "static"),
    "max_beams": (60, "static"),
    "z_hit": (0.5, "param"), "z_short": (0.05, "param"), "z_max": (0.05, "param"),
    "z_rand": (0.5, "param"), "sigma_hit": (0.2, "param"), "lambda_short": (0.1, "param"),
    "laser_likelihood_max_dist": (2.0, "param"),
    "laser_max_range": (100.0, "param"), "laser_min_range": (-1.0, "param"),
    "do_beamskip": (False, "static"),
    "beam_skip_distance": (0.5, "param"), "beam_skip_threshold": (0.3, "param"),
    "beam_skip_error_threshold": (0.9, "param"),
    # filter
    "min_particles": (500, "param"), "max_particles": (2000, "static"),
    "pf_err": (0.05, "param"), "pf_z": (0.99, "param"),
    "use_kld_sampling": (True, "static"),
    "recovery_alpha_slow": (0.0, "param"), "recovery_alpha_fast": (0.0, "param"),
    "recovery_reset": (False, "static"),
    "resample_interval": (1, "param"),
    "resampler": ("systematic", "static"),
    "selective_resampling": (False, "static"), "resample_ess_ratio": (0.5, "param"),
    "update_min_d": (0.25, "param"), "update_min_a": (0.2, "param"),
    "dist_threshold": (0.5, "param"),
    # initial pose (pose tracking) and its covariance (ROS 1 defaults)
    "initial_pose_x": (0.0, "init"), "initial_pose_y": (0.0, "init"),
    "initial_pose_a": (0.0, "init"),
    "initial_cov_xx": (0.25, "init"), "initial_cov_yy": (0.25, "init"),
    "initial_cov_aa": ((math.pi / 12) ** 2, "init"),
    # GMCL
    "use_optimal_filter": (False, "static"), "use_intelligent_filter": (False, "static"),
    "use_self_adaptive": (False, "static"), "N_aux_particles": (10, "static"),
    "crossover_alpha": (0.5, "param"), "mutation_probability": (0.1, "param"),
    "energy_map_resolution": (0.2, "static"), "energy_threshold": (0.05, "param"),
    "energy_headings": (0, "static"),
    "max_odom_jump": (math.inf, "param"),
}

GMCL_DEFAULTS: dict[str, Any] = {
    "use_optimal_filter": True, "use_intelligent_filter": True, "use_self_adaptive": True,
    "N_aux_particles": 10, "crossover_alpha": 0.5, "mutation_probability": 0.1,
    "energy_map_resolution": 0.2, "energy_threshold": 0.05, "max_odom_jump": 2.0,
}
_GMCL_SWITCHES = ("use_optimal_filter", "use_intelligent_filter", "use_self_adaptive")

# Other names -> canonical.  ROS 1 amcl, then GMCL.
_ALIASES: dict[str, str] = {
    **{f"odom_alpha{i}": f"alpha{i}" for i in range(1, 6)},
    "laser_z_hit": "z_hit", "laser_z_short": "z_short", "laser_z_max": "z_max",
    "laser_z_rand": "z_rand", "laser_sigma_hit": "sigma_hit",
    "laser_lambda_short": "lambda_short", "laser_max_beams": "max_beams",
    "kld_err": "pf_err", "kld_z": "pf_z",
    "energy_threshold_value": "energy_threshold",
    "mutation_prob": "mutation_probability",
}
# Names with a value to translate.
_SPECIAL = ("robot_model_type", "initial_pose", "energy_map_resolution_x",
            "energy_map_resolution_y")
# Accepted and ignored: frames, topics, rates, service behaviour (nav2 and ROS 1).
_IGNORED = frozenset({
    "base_frame_id", "global_frame_id", "odom_frame_id", "scan_topic", "map_topic",
    "tf_broadcast", "transform_tolerance", "save_pose_rate", "set_initial_pose",
    "always_reset_initial_pose", "first_map_only", "use_sim_time", "bond_heartbeat_period",
    "introspection_mode", "use_map_topic", "gui_publish_rate", "restore_defaults",
    "force_update_after_initialpose", "force_update_after_set_map", "publish_ser",
    "initial_cov_xy", "initial_cov_xa", "initial_cov_ya", "initial_pose_z",
    "beam_search_increment", "angular_search_increment", "laser_filter_weight",
})
_NAV2_ROBOT_MODELS = {
    "nav2_amcl::DifferentialMotionModel": "diff-corrected",
    "nav2_amcl::OmniMotionModel": "omni-corrected",
    "differential": "diff-corrected", "omnidirectional": "omni-corrected",
    "omni": "omni-corrected", "diff": "diff-corrected",
}
IGNORED_NAMES = _IGNORED
VALID_NAMES = tuple(sorted(set(_FIELDS) | set(_ALIASES) | set(_SPECIAL) | _IGNORED))


def _suggest(name: str, options) -> str:
    close = difflib.get_close_matches(str(name), list(options), n=1, cutoff=0.5)
    return f"; did you mean {close[0]!r}?" if close else ""


@dataclasses.dataclass(frozen=True)
class FilterConfig:
    """All settings of an AMCL / GMCL filter (nav2 names, nav2 defaults; SI units).

    Motion: ``odom_model_type`` (``diff``, ``omni``, ``diff-corrected`` = nav2
    differential, ``omni-corrected`` = nav2 omni), ``alpha1 .. alpha5``.
    Laser: ``laser_model_type`` (``likelihood_field``, ``beam``, ``likelihood_field_prob``),
    ``max_beams``, ``z_hit``, ``z_short``, ``z_max``, ``z_rand``, ``sigma_hit``,
    ``lambda_short``, ``laser_likelihood_max_dist``, ``laser_max_range``, ``laser_min_range``,
    ``do_beamskip``, ``beam_skip_distance``, ``beam_skip_threshold``,
    ``beam_skip_error_threshold``.
    Filter: ``min_particles``, ``max_particles``, ``pf_err``, ``pf_z`` (used directly as the
    standard-normal quantile, as nav2 does), ``use_kld_sampling``, ``recovery_alpha_slow``,
    ``recovery_alpha_fast``, ``recovery_reset`` (reset the averages after an injection, as
    nav2 does; off: Augmented MCL as published, which recovers a kidnapped robot far more
    reliably, see :mod:`.core`), ``resample_interval``, ``resampler`` (``systematic``,
    the default: O(N) and lower variance; ``multinomial``: nav2's independent draws, a
    binary search each, 3 ms of a 30-seed step; ``stratified``, ``residual``),
    ``selective_resampling`` (resample only when the effective sample size is below
    ``resample_ess_ratio`` x particles),
    ``update_min_d``, ``update_min_a``, ``dist_threshold`` (the convergence test of
    ``pf_update_converged``: all particles within this of their mean in x and y).
    Initial pose (tracking): ``initial_pose_x/y/a``, ``initial_cov_xx/yy/aa``.
    GMCL: ``use_optimal_filter``, ``use_intelligent_filter``, ``use_self_adaptive``,
    ``N_aux_particles``, ``crossover_alpha``, ``mutation_probability``,
    ``energy_map_resolution`` (m), ``energy_threshold``, ``energy_headings`` (headings of
    the energy map; 0 = 1 for a 360-degree LiDAR, else 36), ``max_odom_jump`` (m; an
    update whose odometry moved more than this is skipped; inf = off).
    """

    odom_model_type: str = "diff-corrected"
    alpha1: float = 0.2
    alpha2: float = 0.2
    alpha3: float = 0.2
    alpha4: float = 0.2
    alpha5: float = 0.2
    laser_model_type: str = "likelihood_field"
    max_beams: int = 60
    z_hit: float = 0.5
    z_short: float = 0.05
    z_max: float = 0.05
    z_rand: float = 0.5
    sigma_hit: float = 0.2
    lambda_short: float = 0.1
    laser_likelihood_max_dist: float = 2.0
    laser_max_range: float = 100.0
    laser_min_range: float = -1.0
    do_beamskip: bool = False
    beam_skip_distance: float = 0.5
    beam_skip_threshold: float = 0.3
    beam_skip_error_threshold: float = 0.9
    min_particles: int = 500
    max_particles: int = 2000
    pf_err: float = 0.05
    pf_z: float = 0.99
    use_kld_sampling: bool = True
    recovery_alpha_slow: float = 0.0
    recovery_alpha_fast: float = 0.0
    recovery_reset: bool = False
    resample_interval: int = 1
    resampler: str = "systematic"
    selective_resampling: bool = False
    resample_ess_ratio: float = 0.5
    update_min_d: float = 0.25
    update_min_a: float = 0.2
    dist_threshold: float = 0.5
    initial_pose_x: float = 0.0
    initial_pose_y: float = 0.0
    initial_pose_a: float = 0.0
    initial_cov_xx: float = 0.25
    initial_cov_yy: float = 0.25
    initial_cov_aa: float = (math.pi / 12) ** 2
    use_optimal_filter: bool = False
    use_intelligent_filter: bool = False
    use_self_adaptive: bool = False
    N_aux_particles: int = 10
    crossover_alpha: float = 0.5
    mutation_probability: float = 0.1
    energy_map_resolution: float = 0.2
    energy_threshold: float = 0.05
    energy_headings: int = 0
    max_odom_jump: float = math.inf

    def __post_init__(self) -> None:
        self.validate()

    # --- validation ----------------------------------------------------------------------
    def validate(self, where: str = "filter config") -> None:
        def num(name, lo=None, hi=None, lo_open=False, integer=False):
            v = getattr(self, name)
            ok_type = (isinstance(v, (int, np.integer)) if integer
                       else isinstance(v, (int, float, np.integer, np.floating)))
            if isinstance(v, bool) or not ok_type or (not integer and math.isnan(float(v))):
                kind = "an integer" if integer else "a number"
                raise ParameterError(f"{where}: {name} must be {kind}, got {v!r}")
            v = float(v)
            if lo is not None and (v <= lo if lo_open else v < lo):
                raise ParameterError(f"{where}: {name} must be {'>' if lo_open else '>='} {lo:g}, "
                                     f"got {getattr(self, name)!r}")
            if hi is not None and v > hi:
                raise ParameterError(f"{where}: {name} must be <= {hi:g}, got "
                                     f"{getattr(self, name)!r}")

        def choice(name, options):
            v = getattr(self, name)
            if v not in options:
                raise ParameterError(f"{where}: {name} {v!r} is not one of {', '.join(options)}"
                                     f"{_suggest(v, options)}")

        def flag(name):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ParameterError(f"{where}: {name} must be true or false, got "
                                     f"{getattr(self, name)!r}")

        choice("odom_model_type", MOTION_MODELS)
        choice("laser_model_type", LASER_MODELS)
        choice("resampler", tuple(RESAMPLERS))
        for i in range(1, 6):
            num(f"alpha{i}", 0.0)
        for name in ("z_hit", "z_short", "z_max", "z_rand"):
            num(name, 0.0)
        num("sigma_hit", 0.0, lo_open=True)
        num("lambda_short", 0.0, lo_open=True)
        num("laser_likelihood_max_dist", 0.0, lo_open=True)
        num("laser_max_range")
        num("laser_min_range")
        num("max_beams", 2, integer=True)
        for name in ("beam_skip_distance",):
            num(name, 0.0)
        for name in ("beam_skip_threshold", "beam_skip_error_threshold"):
            num(name, 0.0, 1.0)
        num("min_particles", 1, integer=True)
        num("max_particles", 1, integer=True)
        if self.min_particles > self.max_particles:
            raise ParameterError(f"{where}: min_particles ({self.min_particles}) must not "
                                 f"exceed max_particles ({self.max_particles})")
        num("pf_err", 0.0, 1.0, lo_open=True)
        num("pf_z", 0.0, lo_open=True)
        num("recovery_alpha_slow", 0.0, 1.0)
        num("recovery_alpha_fast", 0.0, 1.0)
        num("resample_interval", 1, integer=True)
        num("resample_ess_ratio", 0.0, 1.0)
        num("update_min_d", 0.0)
        num("update_min_a", 0.0)
        num("dist_threshold", 0.0, lo_open=True)
        for name in ("initial_pose_x", "initial_pose_y", "initial_pose_a"):
            num(name)
        for name in ("initial_cov_xx", "initial_cov_yy", "initial_cov_aa"):
            num(name, 0.0)
        num("N_aux_particles", 1, integer=True)
        num("crossover_alpha", 0.0, 1.0)
        num("mutation_probability", 0.0, 1.0)
        num("energy_map_resolution", 0.0, lo_open=True)
        num("energy_threshold", 0.0, lo_open=True)
        num("energy_headings", 0, integer=True)
        num("max_odom_jump", 0.0, lo_open=True)
        for name in ("do_beamskip", "use_kld_sampling", "selective_resampling", "recovery_reset",
                     *_GMCL_SWITCHES):
            flag(name)

    # --- views ---------------------------------------------------------------------------
    @property
    def is_gmcl(self) -> bool:
        return any(getattr(self, s) for s in _GMCL_SWITCHES)

    def static_fields(self) -> dict[str, Any]:
        """The settings that fix shapes and structure (hashable; changing one recompiles)."""
        return {k: getattr(self, k) for k, (_, kind) in _FIELDS.items() if kind == "static"}

    def params(self) -> FilterParams:
        """The traced numbers as float32 / int32 numpy scalars."""
        f = lambda v: np.float32(v)  # noqa: E731
        return FilterParams(
            alphas=np.array([self.alpha1, self.alpha2, self.alpha3, self.alpha4, self.alpha5],
                            np.float32),
            z_hit=f(self.z_hit), z_short=f(self.z_short), z_max=f(self.z_max),
            z_rand=f(self.z_rand), sigma_hit=f(self.sigma_hit),
            lambda_short=f(self.lambda_short),
            laser_likelihood_max_dist=f(self.laser_likelihood_max_dist),
            laser_max_range=f(self.laser_max_range), laser_min_range=f(self.laser_min_range),
            beam_skip_distance=f(self.beam_skip_distance),
            beam_skip_threshold=f(self.beam_skip_threshold),
            beam_skip_error_threshold=f(self.beam_skip_error_threshold),
            min_particles=np.int32(self.min_particles), pf_err=f(self.pf_err), pf_z=f(self.pf_z),
            recovery_alpha_slow=f(self.recovery_alpha_slow),
            recovery_alpha_fast=f(self.recovery_alpha_fast),
            resample_interval=np.int32(self.resample_interval),
            resample_ess_ratio=f(self.resample_ess_ratio),
            update_min_d=f(self.update_min_d), update_min_a=f(self.update_min_a),
            dist_threshold=f(self.dist_threshold), crossover_alpha=f(self.crossover_alpha),
            mutation_probability=f(self.mutation_probability),
            energy_threshold=f(self.energy_threshold), max_odom_jump=f(self.max_odom_jump),
        )

    @property
    def initial_pose(self) -> np.ndarray:
        return np.array([self.initial_pose_x, self.initial_pose_y, self.initial_pose_a])

    @property
    def initial_cov(self) -> np.ndarray:
        return np.diag([self.initial_cov_xx, self.initial_cov_yy, self.initial_cov_aa])

    def replace(self, **changes: Any) -> FilterConfig:
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    # --- loading -------------------------------------------------------------------------
    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str = "filter config",
                  base: dict[str, Any] | None = None) -> FilterConfig:
        """Build from canonical, nav2, ROS 1 or GMCL names (see the module docstring);
        ``base`` supplies defaults that differ from nav2's (e.g. :data:`GMCL_DEFAULTS`)."""
        values = {**(base or {}), **canonical_parameters(d, where)}
        # The package's one loader: each value takes its field's type, the range checks
        # speak with ``where`` in front (ROS names are translated above).
        try:
            return from_mapping(cls, values, where, "parameter")
        except ParameterError as exc:
            msg = str(exc)
            default = f"{where}: filter config: "
            if msg.startswith(default):
                msg = f"{where}: " + msg[len(default):]
            raise ParameterError(msg) from None

    @classmethod
    def from_yaml(cls, path: str | os.PathLike, base: dict[str, Any] | None = None
                  ) -> FilterConfig:
        """Read a nav2 (``<node>: ros__parameters: ...``), ROS 1 or flat parameter file, or
        a built-in config by name (``"amcl_paper"``, :mod:`ogm2pgbm_jax.configfiles`)."""
        path, data = read_config(path, "filter config")
        return cls.from_dict(unwrap_ros_parameters(data, str(path)), where=str(path), base=base)


def unwrap_ros_parameters(data: Any, where: str) -> dict[str, Any]:
    """The parameter mapping inside a nav2 file (``<node>: ros__parameters: {...}``, also
    nested under a namespace), a ROS 1 file nested under the node name (``amcl: {...}``,
    ``gmcl: {...}``) or a flat mapping."""
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ParameterError(f"{where}: expected a mapping of parameters, got "
                             f"{type(data).__name__}")
    node = data
    for _ in range(3):  # namespace / node / ros__parameters
        if "ros__parameters" in node:
            inner = node["ros__parameters"]
            if len(node) != 1 or not isinstance(inner, dict):
                raise ParameterError(f"{where}: ros__parameters must be the only key of its "
                                     "node and hold a mapping")
            return inner
        if len(node) == 1:
            (key, inner), = node.items()
            if isinstance(inner, dict) and key not in _FIELDS and key not in _SPECIAL:
                node = inner
                continue
        break
    return node


def canonical_parameters(d: dict[str, Any], where: str = "filter config") -> dict[str, Any]:
    """The parameters of ``d`` (any accepted names) under their canonical names.

    Raises:
        ParameterError: an unknown name (the closest valid one is named), two names for the
            same parameter, or a value that cannot be translated.
    """
    if not isinstance(d, dict):
        raise ParameterError(f"{where}: expected a mapping of parameters, got "
                             f"{type(d).__name__}")
    values: dict[str, Any] = {}
    seen: dict[str, str] = {}

    def put(canonical: str, value: Any, source: str) -> None:
        if canonical in seen and seen[canonical] != source:
            raise ParameterError(f"{where}: {source!r} and {seen[canonical]!r} both set "
                                 f"{canonical}")
        seen[canonical] = source
        values[canonical] = value

    for name, value in d.items():
        name = str(name)
        if name in _IGNORED:
            continue
        if name in _FIELDS:
            put(name, value, name)
        elif name in _ALIASES:
            put(_ALIASES[name], value, name)
        elif name == "robot_model_type":
            if value not in _NAV2_ROBOT_MODELS:
                raise ParameterError(
                    f"{where}: robot_model_type {value!r} is not one of "
                    f"{', '.join(_NAV2_ROBOT_MODELS)}{_suggest(value, _NAV2_ROBOT_MODELS)}")
            put("odom_model_type", _NAV2_ROBOT_MODELS[value], name)
        elif name == "initial_pose":
            if not isinstance(value, dict):
                raise ParameterError(f"{where}: initial_pose must be a mapping of x, y, z, yaw, "
                                     f"got {value!r}")
            unknown = sorted(set(value) - {"x", "y", "z", "yaw"})
            if unknown:
                raise ParameterError(f"{where}: initial_pose has unknown field(s) {unknown}; "
                                     "expected x, y, z, yaw")
            for k, field in (("x", "initial_pose_x"), ("y", "initial_pose_y"),
                             ("yaw", "initial_pose_a")):
                if k in value:
                    put(field, value[k], "initial_pose")
        elif name in ("energy_map_resolution_x", "energy_map_resolution_y"):
            rx = d.get("energy_map_resolution_x", value)
            ry = d.get("energy_map_resolution_y", value)
            if rx != ry:
                raise ParameterError(f"{where}: energy_map_resolution_x and _y must be equal "
                                     f"(square cells), got {rx!r} and {ry!r}")
            put("energy_map_resolution", value, "energy_map_resolution_x/y")
        else:
            raise unknown_name(name, VALID_NAMES, where, "parameter")
    # YAML integers for float fields are fine; integral floats for integer fields too.
    for k, v in values.items():
        default = _FIELDS[k][0]
        if isinstance(default, float) and isinstance(v, (int, np.integer)) \
                and not isinstance(v, bool):
            values[k] = float(v)
        elif isinstance(default, int) and not isinstance(default, bool) \
                and isinstance(v, float) and v.is_integer():
            values[k] = int(v)
    return values


# --------------------------------------------------------------------------------------
# settings that fit the robot
# --------------------------------------------------------------------------------------
#: The built-in config (``ogm2pgbm_jax/configs``) ``localize`` runs when none is given, by the
#: sequence's drive, method and mode; None = the filter's defaults (nav2's, differential
#: drive).  Holonomic: the paper's settings, which track best on the simulator's robot; for
#: global localization nav2's defaults with the omni model (AMCL) and the paper's GMCL with
#: recovery, which converge most often (README, "Default settings").  Differential (the real
#: logs' robots): the real-log settings, whose odometry noise fits wheel odometry and scans
#: far apart (nav2's alphas of 0.2 lose the Intel log even with perfect odometry).
DEFAULT_CONFIGS: dict[tuple[str | None, str, bool], str | None] = {
    ("holonomic", "amcl", False): "amcl_paper",
    ("holonomic", "amcl", True): "amcl_omni",
    ("holonomic", "gmcl", False): "gmcl_paper",
    ("holonomic", "gmcl", True): "gmcl_recovery",
    ("differential", "amcl", False): "amcl_logs",
    ("differential", "amcl", True): "amcl_logs",
    ("differential", "gmcl", False): "gmcl_logs",
    ("differential", "gmcl", True): "gmcl_logs",
}

#: The GBL settings ``localize`` runs when ``--gbl-config`` is not given, by drive (else
#: ``gbl.yaml``, the defaults).
DEFAULT_GBL_CONFIGS: dict[str, str] = {"differential": "gbl_logs"}


def default_config_name(method: str, drive: str | None, global_localization: bool = False
                        ) -> str | None:
    """The built-in config that fits a robot of ``drive`` (``"holonomic"``,
    ``"differential"`` or None) for ``method`` (``"amcl"`` / ``"gmcl"``); None = the
    filter's own defaults."""
    return DEFAULT_CONFIGS.get((drive, method, bool(global_localization)))


def motion_model_mismatch(config: FilterConfig, drive: str | None) -> str | None:
    """Why ``config``'s odometry model does not fit a robot of ``drive``, or None."""
    model = config.odom_model_type
    if drive == "holonomic" and model.startswith("diff"):
        return (f"odometry model {model!r} is for a differential drive, but the robot is "
                "holonomic (it moves sideways); use an omni model (e.g. --config amcl_paper)")
    if drive == "differential" and model.startswith("omni"):
        return (f"odometry model {model!r} is for a holonomic robot, but the robot has a "
                "differential drive; the diff models fit it (e.g. --config nav2_amcl_defaults)")
    return None
