"""Seed-axis sharding: the same numbers on one device, on two (forced host devices) and on two
``jax.distributed`` processes on 127.0.0.1; a seed's run does not depend on which other
seeds are computed with it."""

import os
import socket
import subprocess
import sys
import textwrap

import jax
import numpy as np
import pytest

import ogm2pgbm_jax as og
from ogm2pgbm_jax.errors import ParameterError
from ogm2pgbm_jax.eval.distributed import initialize, run_filter_seeds
from ogm2pgbm_jax.filters import amcl
from ogm2pgbm_jax.filters.synthetic import synthetic_sequence

SEEDS = [0, 1, 2, 3, 4]

SETUP = """
import jax, numpy as np
import ogm2pgbm_jax as og
from ogm2pgbm_jax.filters import amcl
from ogm2pgbm_jax.filters.synthetic import synthetic_sequence
from ogm2pgbm_jax.eval.distributed import run_filter_seeds, initialize
def problem():
    grid = og.builtin_map()
    lidar = og.LidarSpec.from_fov(181, 270.0, 10.0, range_min=0.06)
    seq = synthetic_sequence(grid, lidar, rate=10.0, seed=1, duration=8.0)
    return grid, seq, amcl(max_particles=300, min_particles=100, pf_err=0.01,
                           update_min_d=0.2, update_min_a=0.5)
"""


def _problem():
    ns: dict = {}
    exec(SETUP, ns)
    return ns["problem"]()


@pytest.fixture(scope="module")
def single():
    grid, seq, f = _problem()
    assert len(jax.devices()) == 1
    res = run_filter_seeds(jax.random.key(7), f, grid, seq, SEEDS, global_localization=True)
    return grid, seq, f, res.poses


def _env(**extra):
    env = dict(os.environ)
    env.update({"OGM2PGBM_JAX_CACHE": "0", "JAX_PLATFORMS": "cpu", **extra})
    env.pop("XLA_FLAGS", None)
    env.update(extra)
    return env


def test_a_seed_does_not_depend_on_its_batch(single):
    grid, seq, f, poses = single
    sub = run_filter_seeds(jax.random.key(7), f, grid, seq, [3, 1], global_localization=True)
    np.testing.assert_array_equal(sub.poses, poses[[3, 1]])
    with pytest.raises(ParameterError):
        run_filter_seeds(jax.random.key(7), f, grid, seq, [], global_localization=True)


def test_two_host_devices_give_the_same_numbers(single, tmp_path):
    out = tmp_path / "two.npy"
    script = SETUP + textwrap.dedent(f"""
        assert len(jax.devices()) == 2, jax.devices()
        grid, seq, f = problem()
        res = run_filter_seeds(jax.random.key(7), f, grid, seq, {SEEDS}, global_localization=True)
        np.save({str(out)!r}, res.poses)
    """)
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                       timeout=600,
                       env=_env(XLA_FLAGS="--xla_force_host_platform_device_count=2"))
    assert r.returncode == 0, r.stderr[-2000:]
    np.testing.assert_array_equal(np.load(out), single[3])


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_two_distributed_processes_give_the_same_numbers(single, tmp_path):
    port = _free_port()
    procs = []
    for rank in range(2):
        script = SETUP + textwrap.dedent(f"""
            initialize("127.0.0.1:{port}", 2, {rank})
            assert jax.process_count() == 2 and len(jax.devices()) == 2
            grid, seq, f = problem()
            res = run_filter_seeds(jax.random.key(7), f, grid, seq, {SEEDS},
                                   global_localization=True)
            np.save({str(tmp_path)!r} + "/rank{rank}.npy", res.poses)
        """)
        procs.append(subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE,
                                      stderr=subprocess.PIPE, text=True, env=_env()))
    errs = []
    for p in procs:
        try:
            _, err = p.communicate(timeout=600)
        except subprocess.TimeoutExpired:
            p.kill()
            _, err = p.communicate()
        errs.append(err)
    assert [p.returncode for p in procs] == [0, 0], "\n".join(e[-1500:] for e in errs)
    for rank in range(2):  # every process gets all seeds back
        np.testing.assert_array_equal(np.load(tmp_path / f"rank{rank}.npy"), single[3])


def test_initialize_bad_input():
    with pytest.raises(ParameterError, match="process id"):
        initialize("127.0.0.1:1234", 2, 2)
    with pytest.raises(ParameterError, match="HOST:PORT"):
        initialize("localhost", 1, 0)
