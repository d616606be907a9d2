"""The paper's six-sequence suite (1-1 .. 3-2) with the default settings, on the built-in
office and on the paper's building (OGM_empty): overlap levels, every room visited, no
collision at any ground-truth step, ranges consistent with a numpy reference ray cast of the
same world at the same instant; and the robot's tour (motion only) of every world for seeds
0..9 on both buildings.

Twelve 120 s sequences and 120 tours take minutes on two cores: these run only with
``OGM2PGBM_ACCURACY=1`` (``pytest -s`` prints the overlap of each sequence and each tour).
"""

import os

import numpy as np
import pytest
from conftest import SHARED_DATA
from test_sim_run import collisions, reference_ranges, tour

import ogm2pgbm_jax as og
from ogm2pgbm_jax.sim import SUITE, WORLDS, SimConfig, find_rooms, simulate
from ogm2pgbm_jax.sim.pipeline import suite_configs
from reference.sim_agents_ref import disc_clearance

pytestmark = pytest.mark.skipif(os.environ.get("OGM2PGBM_ACCURACY") != "1",
                                reason="slow: set OGM2PGBM_ACCURACY=1")

OGM_EMPTY = SHARED_DATA / "maps" / "ogm2pgbm_office" / "OGM_empty.yaml"
OVERLAP = {"empty": (0.95, 1.0), "reality": (0.45, 0.80), "disaster": (0.15, 0.45)}


def run(bim):
    results, worlds = {}, {}
    for name, cfg in suite_configs(SimConfig()):
        res = simulate(bim, cfg, world=worlds.get(cfg.world))
        worlds[cfg.world] = res.world
        results[name] = res
        print(f"{name}: world {cfg.world:<8} humans {res.agents.num_agents}  "
              f"Scan-BIM overlap {res.overlap:.3f}  rooms {len(res.motion.visited)}")
    return results


@pytest.fixture(scope="module", params=["builtin", "OGM_empty"])
def suite(request):
    if request.param == "builtin":
        return run(og.builtin_map())
    if not OGM_EMPTY.exists():
        pytest.skip("../shared/data not present")
    return run(og.load_map(OGM_EMPTY))


def test_the_six_sequences(suite):
    assert list(suite) == [s[0] for s in SUITE] == ["1-1", "1-2", "2-1", "2-2", "3-1", "3-2"]
    for name, world, humans in SUITE:
        res = suite[name]
        assert res.world.name == world
        assert res.agents.num_agents == (0 if not humans else 6 if world == "disaster" else 5)
        assert res.sequence.num_scans == 4800 and res.sequence.num_beams == 1081
    # x-1 and x-2 happen in the same world.
    for w in ("1", "2", "3"):
        assert np.array_equal(suite[f"{w}-1"].world.lidar.data, suite[f"{w}-2"].world.lidar.data)
    assert suite["3-2"].agents.mode == "evacuate" and suite["1-2"].agents.mode == "exit"
    assert suite["3-2"].agents.speeds.min() >= 1.5 and suite["2-2"].agents.speeds.max() <= 1.4


def test_overlap_levels(suite):
    for name, res in suite.items():
        lo, hi = OVERLAP[res.world.name]
        assert lo <= res.overlap <= hi, (name, res.overlap)
    # Clearly separated.
    o = {n: r.overlap for n, r in suite.items()}
    assert min(o["1-1"], o["1-2"]) > max(o["2-1"], o["2-2"]) + 0.15
    assert min(o["2-1"], o["2-2"]) > max(o["3-1"], o["3-2"]) + 0.15


def test_every_room_is_visited(suite):
    for name, res in suite.items():
        rooms = res.world.rooms.num_rooms
        assert len(res.world.reachable) == rooms
        assert res.motion.visited == list(range(rooms)), name


def test_no_collision_at_any_ground_truth_step(suite):
    for name, res in suite.items():
        m, world = res.motion, res.world
        r_robot, r_human = res.config.robot.radius, res.config.agents.radius
        d = disc_clearance(world.solid.data, world.solid.resolution, world.solid.origin,
                           m.poses[:, :2], r_robot)
        assert d.min() >= r_robot, name
        if res.agents.num_agents:
            gap = np.hypot(*(m.agent_xy - m.poses[:, None, :2]).transpose(2, 0, 1))
            assert gap.min() >= r_robot + r_human, name
            dh = disc_clearance(world.solid.data, world.solid.resolution, world.solid.origin,
                                m.agent_xy[::4].reshape(-1, 2), r_human)
            assert dh.min() >= r_human, name


def test_ranges_consistent_with_reference(suite):
    """Noisy ranges against the noise-free numpy reference at the same instants."""
    for name, res in suite.items():
        idx = np.linspace(0, 4799, 5).astype(int)
        want, _ = reference_ranges(res, idx)
        got = res.sequence.ranges[idx].astype(np.float64)
        lid = res.config.lidar_noise
        both = np.isfinite(got) & np.isfinite(want)
        sigma = lid.range_sigma + lid.range_sigma_per_m * np.where(both, want, 0.0)
        # Within 5 sigma, but for beams grazing a cell corner (one cell off).
        with np.errstate(invalid="ignore"):   # inf - inf where neither has a return
            close = np.abs(np.where(both, got - want, 0.0)) <= 5 * sigma
        assert close[both].mean() > 0.995, name
        # Validity agrees but for the 0.5 % dropouts and noise at the range limits.
        assert (np.isfinite(got) == np.isfinite(want)).mean() > 0.985, name


@pytest.fixture(scope="module", params=["builtin", "OGM_empty"])
def building(request):
    if request.param == "builtin":
        bim = og.builtin_map()
    elif not OGM_EMPTY.exists():
        pytest.skip("../shared/data not present")
    else:
        bim = og.load_map(OGM_EMPTY)
    return request.param, bim, find_rooms(bim)


@pytest.mark.parametrize("world_name", WORLDS)
def test_every_room_visited_for_ten_seeds(building, world_name):
    """Seeds 0..9, without and with humans: every room visited, no collision (the robot and
    the humans at every ground-truth step)."""
    label, bim, rooms = building
    bad = []
    for seed in range(10):
        for humans in (False, True):
            world, cfg, plan, m = tour(bim, world_name, seed, humans, rooms=rooms)
            hits = collisions(world, cfg, m)
            print(f"{label} {world_name:<8} seed {seed} humans {plan.num_agents}: rooms "
                  f"{len(m.visited)}/{rooms.num_rooms}, collisions {hits}, waited "
                  f"{m.wait_time:.1f} s, path {m.path_length:.1f} m")
            if m.visited != list(range(rooms.num_rooms)) or hits != (0, 0, 0):
                bad.append((seed, humans, m.visited, hits))
    assert not bad
