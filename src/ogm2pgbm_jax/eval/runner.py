"""The ``reproduce`` job: building -> OGM -> PGBM -> six sequences -> every method x sequence
x seed -> metrics, with a cache of finished cells.

Jobs (method, mode):

* pose tracking (the paper's Table 1): ``amcl``, ``gmcl`` (``seeds`` runs each, started at
  the ground truth's first pose with the config's initial covariance), ``gbl`` (graph-based
  localization on the PGBM from ``gbl_starts`` perturbed starts);
* global localization (the convergence table): ``amcl``, ``gmcl`` (no initial pose) and
  ``gmcl+gbl`` (GMCL until its covariance is below 0.05, then GBL).

The particle filters run all their seeds in one call per (method, sequence), the seed axis
sharded over ``jax.devices()`` (:mod:`.distributed`).  Every finished (sequence, method,
mode, seed) cell is stored under ``OUTDIR/cache/`` keyed by a hash of everything it depends
on (the sequence's data, the method's configuration, the root seed, the package version), so
an interrupted run resumes without recomputing finished cells; seed ``i`` of a job uses the
key ``fold_in(job_key, i)``, independent of how many seeds are computed together, so a
resumed run gives the same numbers.  A cache entry that cannot be read is recomputed (one
line says so).
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import os
import platform
import sys
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .._version import __version__
from .._fileio import check_output_dir as check_dir
from .._provenance import git_revision, revision
from ..configfiles import read_config
from ..errors import ParameterError
from ..filters.config import IGNORED_NAMES, VALID_NAMES
from ..progress import Progress


def _paper_settings(name: str) -> dict[str, Any]:
    """The filter parameters of a built-in paper config (ROS 1 names, the ignored frame ids
    and rates left out): the files are the one place that holds the paper's settings."""
    _, data = read_config(name, "filter config")
    return {k: v for k, v in data.items() if k in VALID_NAMES and k not in IGNORED_NAMES}


# The paper's filter settings: configs/amcl_paper.yaml and configs/gmcl_paper.yaml.
PAPER_AMCL: dict[str, Any] = _paper_settings("amcl_paper")
PAPER_GMCL: dict[str, Any] = _paper_settings("gmcl_paper")

SEQUENCES = ("1-1", "1-2", "2-1", "2-2", "3-1", "3-2")
METHODS = ("amcl", "gmcl", "gbl", "gmcl+gbl")
#: (method, mode) in the order they run.
JOBS = (("amcl", "tracking"), ("gmcl", "tracking"), ("gbl", "tracking"),
        ("amcl", "global"), ("gmcl", "global"), ("gmcl+gbl", "global"))
LABELS = {"amcl": "AMCL", "gmcl": "GMCL", "gbl": "GBL", "gmcl+gbl": "GMCL+GBL"}
CACHE_FORMAT = 3


def _positive_int(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ParameterError(f"{name} must be an integer >= 1, got {value!r}")
    return int(value)


@dataclass(frozen=True)
class ReproduceConfig:
    """What a ``reproduce`` run depends on (units: seconds, metres).

    Attributes:
        building: an IFC model or a ROS map YAML; None = the built-in synthetic office.
        seeds: runs per particle-filter job (and GMCL+GBL).
        gbl_starts: perturbed starts of graph-based pose tracking.
        duration: seconds of each simulated sequence.
        sequences, methods: subsets of :data:`SEQUENCES`, :data:`METHODS`.
        seed: root random seed (filters, starts); sim_seed: the simulated worlds' seed.
        quick: the ``--quick`` preset was used (recorded only).
        threshold, horizon: the paper's convergence rules (0.5 m within 95 %).
        amcl, gmcl: filter parameters (ROS / nav2 names), default the paper's.
    """

    building: str | None = None
    seeds: int = 30
    gbl_starts: int = 5
    duration: float = 120.0
    sequences: tuple[str, ...] = SEQUENCES
    methods: tuple[str, ...] = METHODS
    seed: int = 0
    sim_seed: int = 0
    quick: bool = False
    threshold: float = 0.5
    horizon: float = 0.95
    amcl: dict[str, Any] = field(default_factory=lambda: dict(PAPER_AMCL))
    gmcl: dict[str, Any] = field(default_factory=lambda: dict(PAPER_GMCL))

    def __post_init__(self) -> None:
        _positive_int("--seeds", self.seeds)
        _positive_int("--gbl-starts", self.gbl_starts)
        d = self.duration
        if isinstance(d, bool) or not isinstance(d, (int, float)) or not np.isfinite(d) or d <= 0:
            raise ParameterError(f"--duration must be a number of seconds > 0, got {d!r}")
        for name, vals, allowed in (("--sequences", self.sequences, SEQUENCES),
                                    ("--methods", self.methods, METHODS)):
            bad = [v for v in vals if v not in allowed]
            if bad or not vals:
                raise ParameterError(f"{name}: unknown {bad or 'empty list'}; expected some of "
                                     f"{', '.join(allowed)}")
        object.__setattr__(self, "sequences", tuple(s for s in SEQUENCES if s in self.sequences))
        object.__setattr__(self, "methods", tuple(m for m in METHODS if m in self.methods))

    @classmethod
    def preset(cls, quick: bool = False, **changes: Any) -> ReproduceConfig:
        """The full run (30 seeds, 120 s) or ``--quick`` (5 seeds, 30 s, 2 GBL starts)."""
        base = dict(seeds=5, gbl_starts=2, duration=30.0, quick=True) if quick else {}
        base.update({k: v for k, v in changes.items() if v is not None})
        return cls(**base)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["sequences"], d["methods"] = list(self.sequences), list(self.methods)
        return d

    def fingerprint(self, building_digest: str) -> str:
        """Hash of the configuration (with the building's content instead of its path)."""
        d = self.to_dict()
        d["building"] = building_digest
        return _hash(d)


def _hash(obj: Any) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:16]


# --------------------------------------------------------------------------------------
# provenance
# --------------------------------------------------------------------------------------
def provenance() -> dict[str, Any]:
    """Package version, git revision (of the checkout, or recorded when the package was
    built), a digest of the package's sources, JAX version, devices, processes, Python,
    host."""
    import jax

    devs = jax.devices()
    rev = revision()
    return {
        "package": "ogm2pgbm_jax", "version": __version__, **rev,
        "jax": jax.__version__, "device": str(devs[0]), "platform": devs[0].platform,
        "device_kind": getattr(devs[0], "device_kind", devs[0].platform),
        "num_devices": len(devs), "num_processes": jax.process_count(),
        "python": platform.python_version(), "machine": platform.machine(),
    }


# --------------------------------------------------------------------------------------
# building -> map, PGBM, sequences
# --------------------------------------------------------------------------------------
def load_building(building: str | os.PathLike | None, work_dir: Path):
    """``(grid, name, digest)`` of the building: the built-in synthetic office (IFC, storeys
    merged), an IFC model or a ROS map YAML."""
    from ..maps.io import load_map

    if building is None:
        from ..bim import ifc_to_maps, synthetic_office

        work_dir.mkdir(parents=True, exist_ok=True)
        ifc = synthetic_office(work_dir / "synthetic_office.ifc")
        grid = ifc_to_maps(ifc, merge=True).merged
        return grid, f"built-in synthetic office ({ifc.name}, IFC -> OGM, storeys merged)", \
            _digest_file(ifc)
    path = Path(building)
    suffix = path.suffix.lower()
    if suffix not in (".ifc", ".yaml", ".yml"):
        raise ParameterError(f"--building {path}: neither an IFC model (.ifc) nor a ROS map "
                             "YAML (.yaml)")
    if not path.is_file():
        raise ParameterError(f"--building {path}: no such file")
    if suffix == ".ifc":
        from ..bim import ifc_to_maps

        grid = ifc_to_maps(path, merge=True).merged
        return grid, f"{path} (IFC -> OGM, storeys merged)", _digest_file(path)
    grid = load_map(path)
    digest = hashlib.sha256(np.ascontiguousarray(grid.data).tobytes()
                            + json.dumps([grid.resolution, list(grid.origin)]).encode()).hexdigest()
    return grid, str(path), digest[:16]


def _digest_file(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


def sequence_digest(seq: Any) -> str:
    """Hash of what a localizer sees of a sequence (scans, odometry, ground truth, lidar)."""
    from ..localize.sequence import sequence_arrays

    a = sequence_arrays(seq)
    h = hashlib.sha256()
    for arr in (a.stamps, a.ranges, a.odom, a.ground_truth, a.T_base_laser):
        if arr is not None:
            h.update(np.ascontiguousarray(arr).tobytes())
    h.update(json.dumps(a.lidar.to_dict(), sort_keys=True).encode())
    return h.hexdigest()[:16]


# --------------------------------------------------------------------------------------
# the cell cache
# --------------------------------------------------------------------------------------
class CellCache:
    """One ``.npz`` per (sequence, method, mode, key hash, seed) under ``root``."""

    def __init__(self, root: Path, log: Callable[[str], None] = print, write: bool = True):
        self.root = Path(root)
        self.log = log
        self.write = write
        self.recomputed: list[str] = []

    def path(self, seq: str, method: str, mode: str, key: str, seed: int) -> Path:
        return self.root / seq / f"{method.replace('+', '_')}-{mode}" / key / f"seed{seed:03d}.npz"

    def load(self, seq: str, method: str, mode: str, key: str, seed: int,
             num_poses: int, covariances: bool = False):
        """The cached poses (T, 3) of a seed, or ``(poses, covariances (T, 3, 3))`` with
        ``covariances=True``; None when missing (or saved without covariances), corrupt
        entries are reported and recomputed."""
        p = self.path(seq, method, mode, key, seed)
        if not p.exists():
            return None
        try:
            with np.load(p, allow_pickle=False) as z:
                poses = np.array(z["poses"])
                cov = np.array(z["covariances"]) if "covariances" in z.files else None
                meta = json.loads(str(z["meta"]))
                check = str(z["check"])
            if meta.get("key") != key or meta.get("seed") != seed \
                    or poses.shape != (num_poses, 3) or check != _array_check(poses, cov) \
                    or (cov is not None and cov.shape != (num_poses, 3, 3)):
                raise ValueError("content does not match its key")
        except Exception as exc:  # any unreadable / damaged file: recompute
            self.log(f"cache entry {p} is corrupt ({type(exc).__name__}: "
                     f"{str(exc).splitlines()[0] if str(exc) else 'unreadable'}); recomputing it")
            self.recomputed.append(str(p))
            return None
        if covariances:
            return None if cov is None else (poses, cov)
        return poses

    def save(self, seq: str, method: str, mode: str, key: str, seed: int,
             poses: np.ndarray, covariances: np.ndarray | None = None) -> None:
        if not self.write:
            return
        from .._fileio import atomic_write

        p = self.path(seq, method, mode, key, seed)
        p.parent.mkdir(parents=True, exist_ok=True)
        poses = np.asarray(poses, np.float32)
        extra = {} if covariances is None else \
            {"covariances": np.asarray(covariances, np.float32)}
        buf = io.BytesIO()
        np.savez(buf, poses=poses, check=np.asarray(_array_check(poses,
                                                                 extra.get("covariances"))),
                 meta=np.asarray(json.dumps({"key": key, "seed": seed, "sequence": seq,
                                             "method": method, "mode": mode,
                                             "format": CACHE_FORMAT})), **extra)
        with atomic_write(p) as f:
            f.write(buf.getvalue())


def _array_check(a: np.ndarray, b: np.ndarray | None = None) -> str:
    h = hashlib.sha256(np.ascontiguousarray(a).tobytes())
    if b is not None:
        h.update(np.ascontiguousarray(b).tobytes())
    return h.hexdigest()[:16]


# --------------------------------------------------------------------------------------
# methods
# --------------------------------------------------------------------------------------
def gbl_functions() -> tuple[Any, Any, str | None]:
    """``(run_gbl, run_gmcl_gbl, why_missing)`` from :mod:`ogm2pgbm_jax.gbl`."""
    try:
        from .. import gbl
    except Exception as exc:  # pragma: no cover - a broken or partial install
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        return None, None, f"ogm2pgbm_jax.gbl cannot be imported ({type(exc).__name__}: {first})"
    a, b = getattr(gbl, "run_gbl", None), getattr(gbl, "run_gmcl_gbl", None)
    missing = [n for n, f in (("run_gbl", a), ("run_gmcl_gbl", b)) if f is None]
    return a, b, (f"ogm2pgbm_jax.gbl has no {', '.join(missing)} in this install"
                  if missing else None)


def job_key(root_seed: int, method: str, mode: str, seq: str):
    import jax

    return jax.random.fold_in(jax.random.key(root_seed),
                              zlib.crc32(f"{method}/{mode}/{seq}".encode()) & 0x7FFFFFFF)


@dataclass
class JobResult:
    """One (method, mode, sequence) job: poses of every seed and how they were obtained."""

    method: str
    mode: str
    sequence: str
    poses: np.ndarray           # (S, T, 3)
    computed: list[int]         # seeds computed in this run (the others came from the cache)
    wall_s: float               # seconds spent computing them (JIT included)
    key: str


def _broadcast_need(need: np.ndarray) -> np.ndarray:
    """Process 0's list of cells to compute, the same on every process."""
    import jax

    if jax.process_count() == 1:
        return need
    from jax.experimental import multihost_utils

    return np.asarray(multihost_utils.broadcast_one_to_all(need.astype(np.int32))).astype(bool)


class Runner:
    """Runs the jobs of a :class:`ReproduceConfig` with a :class:`CellCache`."""

    def __init__(self, cfg: ReproduceConfig, grid: Any, pgbm: Any, cache: CellCache,
                 log: Callable[[str], None] = print):
        from ..filters import amcl, gmcl

        self.cfg, self.grid, self.pgbm, self.cache, self.log = cfg, grid, pgbm, cache, log
        self.filters = {"amcl": amcl(dict(cfg.amcl)), "gmcl": gmcl(dict(cfg.gmcl))}
        self.run_gbl, self.run_gmcl_gbl, self.gbl_missing = gbl_functions()
        self._fmaps: dict[tuple[str, str], Any] = {}

    def jobs(self) -> list[tuple[str, str]]:
        return [(m, mode) for m, mode in JOBS if m in self.cfg.methods]

    def unavailable(self, method: str) -> str | None:
        if method in ("gbl", "gmcl+gbl") and self.gbl_missing:
            return self.gbl_missing
        return None

    def num_seeds(self, method: str) -> int:
        return self.cfg.gbl_starts if method == "gbl" else self.cfg.seeds

    def method_config(self, method: str) -> dict[str, Any]:
        if method in self.filters:
            return self.filters[method].config.to_dict()
        out: dict[str, Any] = {"gmcl": self.filters["gmcl"].config.to_dict(),
                               "handoff_from": "gmcl/global"} \
            if method == "gmcl+gbl" else {"gbl_starts": self.cfg.gbl_starts}
        try:
            from ..gbl import GBLConfig

            out["gbl"] = dataclasses.asdict(GBLConfig())
        except Exception:  # pragma: no cover
            pass
        return out

    def cell_key(self, method: str, mode: str, seq_digest: str) -> str:
        return _hash({"method": method, "mode": mode, "sequence": seq_digest,
                      "config": self.method_config(method), "seed": self.cfg.seed,
                      "threshold": self.cfg.threshold, "version": __version__,
                      "cache_format": CACHE_FORMAT})

    def _fmap(self, method: str, arrays: Any) -> Any:
        # One prepared map (likelihood field, GMCL's energy map) per method and sensor: every
        # sequence of the suite is localized in the same BIM map.
        fk = (method, json.dumps(arrays.lidar.to_dict(), sort_keys=True),
              tuple(np.asarray(arrays.T_base_laser, float).tolist()))
        if fk not in self._fmaps:
            self._fmaps[fk] = self.filters[method].prepare(self.grid, arrays.lidar,
                                                           arrays.T_base_laser)
        return self._fmaps[fk]

    def _cached(self, method: str, mode: str, seq_name: str, key: str, n: int,
                num_poses: int, covariances: bool):
        """Process 0's cache hits, shared with every process: ``(poses, covs, need)``."""
        import jax

        poses = np.full((n, num_poses, 3), np.nan, np.float32)
        covs = np.full((n, num_poses, 3, 3), np.nan, np.float32) if covariances else None
        need = np.ones(n, bool)
        if jax.process_index() == 0:
            for i in range(n):
                got = self.cache.load(seq_name, method, mode, key, i, num_poses,
                                      covariances=covariances)
                if got is not None:
                    if covariances:
                        poses[i], covs[i] = got
                    else:
                        poses[i] = got
                    need[i] = False
        need = _broadcast_need(need)
        if jax.process_count() > 1 and covariances and not need.all():
            from jax.experimental import multihost_utils

            poses, covs = (np.asarray(a) for a in
                           multihost_utils.broadcast_one_to_all((poses, covs)))
        return poses, covs, need

    def _filter_cell(self, method: str, mode: str, seq_name: str, arrays: Any, key: str,
                     covariances: bool = False):
        """A particle-filter cell: every seed from the cache or computed (batched, sharded)
        and saved.  Returns ``(poses, covs or None, computed seeds, wall seconds)``."""
        from .distributed import run_filter_seeds

        n, num_poses = self.cfg.seeds, arrays.stamps.shape[0]
        poses, covs, need = self._cached(method, mode, seq_name, key, n, num_poses,
                                         covariances)
        todo = [int(i) for i in np.nonzero(need)[0]]
        wall = 0.0
        if todo:
            t0 = time.perf_counter()
            res = run_filter_seeds(job_key(self.cfg.seed, method, mode, seq_name),
                                   self.filters[method], self.grid, arrays, todo,
                                   global_localization=(mode == "global"),
                                   fmap=self._fmap(method, arrays))
            wall = time.perf_counter() - t0
            new_p = np.asarray(res.poses, np.float32)
            new_c = np.asarray(res.covariances, np.float32)
            for j, i in enumerate(todo):
                poses[i] = new_p[j]
                if covs is not None:
                    covs[i] = new_c[j]
                # Global runs keep their covariances: GMCL+GBL hands off from GMCL's, and
                # a global run is judged from where it first claims the pose (confident).
                keep = new_c[j] if mode == "global" else None
                self.cache.save(seq_name, method, mode, key, i, new_p[j], keep)
        return poses, covs, todo, wall

    def claimed(self, method: str, mode: str, seq_name: str, num_poses: int,
                seq_digest: str) -> np.ndarray | None:
        """(S, T) bool, where a global cell's runs claim the pose
        (:func:`~ogm2pgbm_jax.localize.metrics.claimed_from_covariance` on the filter's
        covariances; GMCL+GBL: its GMCL's, which it hands off from by the same test); None
        for pose tracking.  Call after :meth:`run` (the covariances are in the cache)."""
        from ..localize.metrics import claimed_from_covariance

        if mode != "global":
            return None
        src = "gmcl" if method == "gmcl+gbl" else method
        key = self.cell_key(src, "global", seq_digest)
        _, covs, need = self._cached(src, "global", seq_name, key, self.cfg.seeds, num_poses,
                                     True)
        if need.any():
            raise ParameterError(f"{LABELS[src]} global on {seq_name}: covariances missing from "
                                 f"the cache (run the cell first)")
        return claimed_from_covariance(covs)

    def run(self, method: str, mode: str, seq_name: str, seq: Any, seq_digest: str) -> JobResult:
        """One (method, mode, sequence) cell.

        Every method computes only the seeds missing from the cache (seed ``i`` gives the
        same numbers in any batch: the particle filters' keys, see
        :func:`~.distributed.run_filter_seeds`; GBL's start ``i``, see
        :func:`~ogm2pgbm_jax.gbl.perturbed_starts`, and each start tracks on its own).
        GMCL+GBL hands off from the cell ``gmcl / global`` of the same sequence (read from
        the cache, or computed and cached now), so GMCL runs once for both rows.
        """
        from ..localize import RunResult, sequence_arrays

        arrays = sequence_arrays(seq)
        num_poses = arrays.stamps.shape[0]
        key = self.cell_key(method, mode, seq_digest)
        if method in self.filters:
            poses, _, todo, wall = self._filter_cell(method, mode, seq_name, arrays, key)
            return JobResult(method, mode, seq_name, poses, todo, wall, key)
        n = self.num_seeds(method)
        poses, _, need = self._cached(method, mode, seq_name, key, n, num_poses, False)
        todo = [int(i) for i in np.nonzero(need)[0]]
        wall = 0.0
        if todo:
            t0 = time.perf_counter()
            jkey = job_key(self.cfg.seed, method, mode, seq_name)
            if method == "gbl":
                res = self.run_gbl(jkey, self.pgbm, seq, num_starts=todo, grid=self.grid)
            else:
                g_key = self.cell_key("gmcl", "global", seq_digest)
                g_poses, g_covs, _, _ = self._filter_cell("gmcl", "global", seq_name, arrays,
                                                          g_key, covariances=True)
                g = RunResult(method="gmcl", sequence=seq_name, stamps=arrays.stamps,
                              poses=g_poses[todo], covariances=g_covs[todo], info=None,
                              ground_truth=arrays.ground_truth, global_localization=True,
                              wall_s=0.0)
                res = self.run_gmcl_gbl(jkey, self.pgbm, self.grid, seq, num_seeds=todo,
                                        gmcl=self.filters["gmcl"], gmcl_result=g)
            allp = np.asarray(res.poses, np.float32)
            if allp.shape != (len(todo), num_poses, 3):
                raise ParameterError(f"{method} returned poses of shape {allp.shape}, "
                                     f"expected {(len(todo), num_poses, 3)}")
            wall = time.perf_counter() - t0
            for j, i in enumerate(todo):
                poses[i] = allp[j]
                self.cache.save(seq_name, method, mode, key, i, allp[j])
        return JobResult(method, mode, seq_name, poses, todo, wall, key)


# --------------------------------------------------------------------------------------
# the whole job
# --------------------------------------------------------------------------------------
MANIFEST = "reproduce.json"


def check_output_dir(out: Path, fingerprint: str, force: bool) -> None:
    """Refuse an output folder holding results of another configuration (unless ``force``)."""
    check_dir(out)
    man = out / MANIFEST
    if man.exists():
        try:
            old = json.loads(man.read_text()).get("fingerprint")
        except (OSError, ValueError, AttributeError):
            old = "unreadable"
        if old != fingerprint and not force:
            raise ParameterError(f"{out} holds results of another configuration (fingerprint "
                                 f"{old} != {fingerprint}); use --force to overwrite or "
                                 "choose another -o")
    elif (out / "results.json").exists() and not force:
        raise ParameterError(f"{out} holds results.json of an unknown configuration; use "
                             "--force to overwrite or choose another -o")


def _seq_summary(seq: Any) -> dict[str, Any]:
    meta = getattr(seq, "metadata", {}) or {}
    return {"scans": int(seq.num_scans), "duration_s": float(seq.duration),
            "overlap": meta.get("overlap"), "world": (meta.get("world") or {}).get("name")
            if isinstance(meta.get("world"), dict) else meta.get("world")}


def prepare_sequences(grid: Any, name: str, out: Path, cfg: ReproduceConfig,
                      log: Callable[[str], None], write: bool = True) -> dict[str, Any]:
    """Simulate (or reuse from ``out/sequences``) the requested sequences of the paper's suite."""
    from ..sim import load_sequence_dir, save_simulation, simulate
    from ..sim.pipeline import SimConfig, suite_configs

    base = SimConfig(duration=float(cfg.duration), seed=int(cfg.sim_seed))
    seq_root = out / "sequences"
    index_path = seq_root / "index.json"
    try:
        index = json.loads(index_path.read_text()) if index_path.exists() else {}
    except (OSError, ValueError):
        index = {}
    grid_digest = hashlib.sha256(np.ascontiguousarray(grid.data).tobytes()).hexdigest()[:16]
    out_seqs: dict[str, Any] = {}
    worlds: dict[str, Any] = {}
    for seq_name, sim_cfg in suite_configs(base):
        if seq_name not in cfg.sequences:
            continue
        skey = _hash({"grid": grid_digest, "sim": sim_cfg.to_dict(), "version": __version__})
        d = seq_root / seq_name
        seq = None
        if write and index.get(seq_name) == skey and (d / "meta.yaml").exists():
            try:
                seq = load_sequence_dir(d)
            except Exception as exc:  # damaged: simulate again
                log(f"sequence {d} cannot be read ({exc}); simulating it again")
        if seq is None:
            t0 = time.perf_counter()
            res = simulate(grid, sim_cfg, map_name=name, world=worlds.get(sim_cfg.world),
                           name=seq_name)
            worlds[sim_cfg.world] = res.world
            if write:
                save_simulation(res, d, name=seq_name)
                seq = load_sequence_dir(d)  # what a resumed run reads: the same bits
                index[seq_name] = skey
                from .._fileio import write_text_atomic

                write_text_atomic(index_path, json.dumps(index, indent=2) + "\n")
            else:
                seq = res.sequence
            log(f"simulated {seq_name} ({sim_cfg.world}, {sim_cfg.num_agents} humans, "
                f"{seq.num_scans} scans) in {time.perf_counter() - t0:.1f} s")
        out_seqs[seq_name] = seq
    return out_seqs


def _prepare(cfg: ReproduceConfig, out: Path, work: Path, rank0: bool, force: bool,
             timings: dict[str, float], log: Callable[[str], None], prep: Progress):
    """Stages 1-3 of :func:`reproduce`: building -> map, pose-graph map, sequences."""
    from .._fileio import write_text_atomic
    from ..maps.io import save_map
    from ..pgbm import load_pgbm, ogm_to_pgbm, save_pgbm

    t0 = time.perf_counter()
    grid, name, bdigest = load_building(cfg.building, work / "building")
    fingerprint = cfg.fingerprint(bdigest)
    if rank0:
        check_output_dir(out, fingerprint, force)
    work.mkdir(parents=True, exist_ok=True)
    if rank0:
        write_text_atomic(out / MANIFEST, json.dumps(
            {"fingerprint": fingerprint, "config": cfg.to_dict(), "building_digest": bdigest},
            indent=2) + "\n")
    timings["building_s"] = time.perf_counter() - t0
    log(f"[1/4] building: {name}, {grid.width} x {grid.height} cells at {grid.resolution:g} m")
    prep.update()
    prep.note("pose-graph map")

    t0 = time.perf_counter()
    save_map(grid, work / "map.yaml")
    pg_path = work / "map.pgbm"
    pg_key_path = work / "map.pgbm.key"
    grid_digest = hashlib.sha256(np.ascontiguousarray(grid.data).tobytes()).hexdigest()[:16]
    pgbm = None
    if pg_path.exists() and pg_key_path.exists() and pg_key_path.read_text().strip() == grid_digest:
        try:
            pgbm = load_pgbm(pg_path)
        except Exception as exc:
            log(f"{pg_path} cannot be read ({exc}); building it again")
    if pgbm is None:
        pgbm = ogm_to_pgbm(grid, where=name)
        save_pgbm(pgbm, pg_path)
        write_text_atomic(pg_key_path, grid_digest + "\n")
    timings["pgbm_s"] = time.perf_counter() - t0
    log(f"[2/4] pose-graph map: {pgbm.num_nodes} nodes, {len(pgbm.submaps)} submaps "
        f"({timings['pgbm_s']:.1f} s)")
    prep.update()
    prep.note("sequences")

    t0 = time.perf_counter()
    seqs = prepare_sequences(grid, name, work, cfg, log)
    timings["sequences_s"] = time.perf_counter() - t0
    prep.update()
    return grid, name, bdigest, fingerprint, pgbm, seqs


def reproduce(cfg: ReproduceConfig, out: Path, *, force: bool = False,
              progress: bool | None = None, log: Callable[[str], None] | None = None,
              figures: bool = True) -> dict[str, Any]:
    """Run the whole job into ``out``; returns the ``results.json`` content.

    Files: ``table.md``, ``table.csv``, ``table.tex``, ``results.json``, ``reproduce.json``
    (the configuration fingerprint), figures (``boxplot_trans.png``,
    ``convergence.png``, ``trajectories.png``), ``map.yaml`` / ``map.pgm``, ``map.pgbm``,
    ``sequences/``, ``cache/``.
    """
    import jax

    from .._fileio import write_text_atomic
    from . import report
    from ..localize.metrics import ape_errors, convergence, localization_metrics

    t_start = time.perf_counter()
    out = Path(out)
    rank0 = jax.process_index() == 0
    log = log or (lambda m: print(m, file=sys.stderr, flush=True))
    if not rank0:
        log = lambda m: None  # noqa: E731
    work = out if rank0 else out / f".process{jax.process_index()}"
    # Cheap checks first: the building's kind and the output folder.
    if cfg.building is not None:
        b = Path(cfg.building)
        if b.suffix.lower() not in (".ifc", ".yaml", ".yml"):
            raise ParameterError(f"--building {b}: neither an IFC model (.ifc) nor a ROS map "
                                 "YAML (.yaml)")
        if not b.is_file():
            raise ParameterError(f"--building {b}: no such file")
    if rank0:
        check_output_dir(out, "?", True)  # writability only
    timings: dict[str, float] = {}
    # Stages 1-3 print a line each; in a log file a timer line keeps coming every 30 s too.
    prep = Progress(3, "[1-3/4] prepare", "stages", bar=False,
                    enabled=progress is not False and rank0 and not sys.stderr.isatty())
    prep.note("building")
    try:
        grid, name, bdigest, fingerprint, pgbm, seqs = _prepare(
            cfg, out, work, rank0, force, timings, log, prep)
    finally:
        prep.close()
    digests = {k: sequence_digest(s) for k, s in seqs.items()}
    log(f"[3/4] sequences: {', '.join(seqs)} ({cfg.duration:g} s each, "
        f"{timings['sequences_s']:.1f} s)")

    cache = CellCache(work / "cache", log=log, write=True)
    runner = Runner(cfg, grid, pgbm, cache, log)
    jobs = runner.jobs()
    skipped = {}
    for m, _ in jobs:
        why = runner.unavailable(m)
        if why and m not in skipped:
            skipped[m] = why
            log(f"{LABELS[m]}: skipped: {why}")
    todo = [(m, mode, s) for m, mode in jobs if m not in skipped for s in seqs]
    # Relative cost per seed and simulated second (measured), for the ETA.
    weight = {"amcl": 1.0, "gmcl": 1.4, "gbl": 5.0, "gmcl+gbl": 6.5}
    total = sum(weight[m] * runner.num_seeds(m) * seqs[s].duration for m, _, s in todo)
    # A bar on a terminal, else a line at least every 30 s (weighted seconds of sensor data).
    bar = Progress(total, "[4/4] localize", "weighted s",
                   enabled=progress is not False and rank0)
    log(f"[4/4] localization: {len(todo)} jobs (method x mode x sequence), "
        f"{cfg.seeds} seeds per particle filter on {len(jax.devices())} device(s)")
    cells: list[dict[str, Any]] = []
    t_loc = time.perf_counter()
    try:
        for m, mode, s in todo:
            bar.note(f"{LABELS[m]} {mode} {s}")
            seq = seqs[s]
            jr = runner.run(m, mode, s, seq, digests[s])
            from ..localize.sequence import sequence_arrays

            arr = sequence_arrays(seq)
            claimed = runner.claimed(m, mode, s, arr.stamps.shape[0], digests[s])
            met = localization_metrics(arr.stamps, jr.poses, arr.ground_truth, cfg.threshold,
                                       cfg.horizon, claimed=claimed)
            trans, _ = ape_errors(jr.poses, arr.ground_truth)
            conv_idx = convergence(trans, arr.stamps, cfg.threshold, cfg.horizon,
                                   claimed=claimed)["index"]
            sensor_s = float(arr.stamps[-1] - arr.stamps[0]) if len(arr.stamps) > 1 else 0.0
            cells.append({
                "method": m, "mode": mode, "sequence": s, "cell_key": jr.key,
                "num_seeds": int(jr.poses.shape[0]), "computed_seeds": jr.computed,
                "wall_s": jr.wall_s, "sensor_s": sensor_s,
                "throughput": (sensor_s * len(jr.computed) / jr.wall_s) if jr.wall_s > 0 else None,
                "metrics": met, "_poses": jr.poses, "_trans": trans, "_conv": conv_idx,
            })
            bar.update(weight[m] * runner.num_seeds(m) * seq.duration)
    finally:
        bar.close()
    timings["localization_s"] = time.perf_counter() - t_loc
    timings["total_s"] = time.perf_counter() - t_start
    results = {
        "provenance": provenance(), "config": cfg.to_dict(), "fingerprint": fingerprint,
        "building": {"name": name, "digest": bdigest, "width": grid.width,
                     "height": grid.height, "resolution": grid.resolution},
        "pgbm": {"nodes": pgbm.num_nodes, "submaps": len(pgbm.submaps)},
        "sequences": {k: {**_seq_summary(v), "digest": digests[k]} for k, v in seqs.items()},
        "skipped": skipped, "cache_recomputed": cache.recomputed, "timings": timings,
        "throughput": report.throughput(cells),
        "cells": [{k: v for k, v in c.items() if not k.startswith("_")} for c in cells],
    }
    prov = results["provenance"]
    results["cells"] = [{**c, "config": runner.method_config(c["method"]),
                         "provenance": {k: prov[k] for k in ("version", "git_revision", "jax",
                                                             "device", "num_devices",
                                                             "num_processes")}}
                        for c in results["cells"]]
    if rank0:
        files = report.write_all(out, results, cells, grid, seqs, figures=figures)
        results["files"] = files
        write_text_atomic(out / "results.json", json.dumps(_clean(results), indent=2) + "\n")
    return results


def _clean(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        return float(obj) if np.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.ndarray):
        return _clean(obj.tolist())
    return obj
