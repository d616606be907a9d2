"""Rooms, doors and generated worlds (Scan-BIM deviations)."""

import numpy as np
import pytest
from conftest import SHARED_DATA

import ogm2pgbm_jax as og
from ogm2pgbm_jax.errors import Ogm2PgbmError
from ogm2pgbm_jax.maps.grid import OCCUPIED, OccupancyGrid
from ogm2pgbm_jax.sim import WORLDS, find_rooms, make_world
from ogm2pgbm_jax.sim.motion import RobotRoute, RobotSpec
from ogm2pgbm_jax.sim.world import overlap_mask
from reference.sim_agents_ref import disc_clearance

OGM_EMPTY = SHARED_DATA / "maps" / "ogm2pgbm_office" / "OGM_empty.yaml"
needs_shared = pytest.mark.skipif(not OGM_EMPTY.exists(), reason="../shared/data not present")


@pytest.fixture(scope="module")
def bim():
    return og.builtin_map()


@pytest.fixture(scope="module")
def rooms(bim):
    return find_rooms(bim)


def test_builtin_rooms_and_doors(bim, rooms):
    # The built-in office: nine rooms, a small office inside the north-east room and the
    # corridor (whose columns do not split it).
    assert rooms.num_rooms == 11
    interior = [d for d in rooms.doors if not d.exterior]
    exterior = [d for d in rooms.doors if d.exterior]
    assert len(interior) == 11 and len(exterior) == 2
    # The 0.9 m doorways measure as doors (twice the centre clearance, within a cell).
    assert all(0.85 <= d.width <= 1.05 for d in interior)
    main = rooms.doors[rooms.main_door]
    assert main.exterior and main.xy[0] < 0.5 and 8.2 <= main.xy[1] <= 9.4   # west entrance
    corridor = int(rooms.labels[bim.world_to_cell(np.array([15.0, 8.75]))])
    assert all(corridor in (d.a, d.b) for d in exterior)
    assert len(rooms.room_doors(corridor)) == 9 + 2
    # Every goal lies in its own room, at most a short walk from a door.
    for k, (r, c) in enumerate(rooms.goals):
        assert rooms.labels[r, c] == k
        near = min(np.hypot(*(rooms.goal_xy[k] - np.array(rooms.doors[i].xy)))
                   for i in rooms.room_doors(k))
        assert near <= 1.5 + 4 * bim.resolution   # walk from cells within 3 of the door


@needs_shared
def test_ogm_empty_rooms():
    grid = og.load_map(OGM_EMPTY)
    rooms = find_rooms(grid)
    assert rooms.num_rooms == 6
    assert rooms.main_door is not None and rooms.doors[rooms.main_door].exterior
    assert sum(not d.exterior for d in rooms.doors) == 5


def test_empty_world_is_the_bim_map(bim):
    w = make_world(bim, "empty", 7)
    assert np.array_equal(w.lidar.data, bim.data) and np.array_equal(w.solid.data, bim.data)
    assert w.reachable == tuple(range(11))


@pytest.mark.parametrize("name", ["reality", "disaster"])
def test_worlds_deviate_deterministically(bim, rooms, name):
    a = make_world(bim, name, 3, rooms=rooms)
    b = make_world(bim, name, 3, rooms=rooms)
    c = make_world(bim, name, 4, rooms=rooms)
    assert np.array_equal(a.lidar.data, b.lidar.data) and np.array_equal(a.solid.data, b.solid.data)
    assert not np.array_equal(a.lidar.data, c.lidar.data)
    assert not np.array_equal(a.lidar.data, bim.data)
    # What stops the LiDAR stops the robot; glass and table tops stop only the robot.
    assert np.all(a.solid.occupied[a.lidar.occupied])
    assert (a.solid.occupied & ~a.lidar.occupied).sum() > 0
    # The outside stays unknown.
    assert np.array_equal(a.lidar.unknown & ~a.lidar.free, bim.unknown & ~bim.free) or \
        (a.lidar.unknown == bim.unknown).mean() > 0.999
    kinds = set(a.counts)
    if name == "reality":
        assert {"cabinet", "desk", "table", "chair", "glass", "wall_shift"} <= kinds
    else:
        assert {"wall_collapsed", "rubble_pile", "debris", "fallen_furniture"} <= kinds
    # Scan-BIM deviation grows from reality to disaster: new obstacle cells off the BIM.
    new = a.lidar.occupied & ~bim.occupied
    assert new.sum() > 0.02 * bim.free.sum()


@pytest.mark.parametrize("name", ["reality", "disaster"])
def test_every_room_stays_reachable(bim, rooms, name):
    """The keep-clear band: the robot reaches every room goal in the generated world."""
    for seed in (0, 1):
        world = make_world(bim, name, seed, rooms=rooms)
        route = RobotRoute(world, RobotSpec())
        assert sorted(route.rooms) == list(range(rooms.num_rooms))
        # Its legs keep the robot's radius from every obstacle (exact, to the cell squares).
        path = np.concatenate([route.leg(a, b) for a, b in zip(route.order[:-1], route.order[1:])])
        d = disc_clearance(world.solid.data, bim.resolution, bim.origin, path[::5], 0.35)
        assert d.min() >= 0.35


def test_bad_world_name_and_seed(bim):
    with pytest.raises(Ogm2PgbmError, match="unknown world 'mars'; expected one of empty, "
                                            "reality, disaster"):
        make_world(bim, "mars", 0)
    with pytest.raises(Ogm2PgbmError, match="seed must be an integer >= 0"):
        make_world(bim, "empty", -1)
    assert WORLDS == ("empty", "reality", "disaster")


def _corridors(width_m: float) -> OccupancyGrid:
    """A closed 12 x 8 m box with walls every ``width_m`` metres: only narrow corridors."""
    res = 0.05
    data = np.full((200, 280), -1, np.int8)
    data[20:180, 20:260] = 100
    data[24:176, 24:256] = 0
    step = int(round((width_m + 0.1) / res))
    for c in range(24, 256, step):
        data[24:170, c:c + 2] = 100
    return OccupancyGrid(data, res, (0.0, 0.0, 0.0))


def test_map_without_a_room_for_the_robot():
    with pytest.raises(Ogm2PgbmError) as e:
        make_world(_corridors(0.6), "empty", 0, where="narrow.yaml")
    assert str(e.value).startswith("narrow.yaml: no room is reachable by the robot")
    assert "\n" not in str(e.value)
    # Rooms exist, but a robot wider than any of them fits nowhere.
    with pytest.raises(Ogm2PgbmError, match="no room is reachable by the robot \\(radius 2 m\\)"):
        make_world(og.builtin_map(), "empty", 0, robot_radius=2.0)


def test_overlap_mask_is_ten_centimetres_around_bim_obstacles():
    res = 0.02
    data = np.zeros((50, 50), np.int8)
    data[25, 25] = OCCUPIED
    grid = OccupancyGrid(data, res, (0.0, 0.0, 0.0))
    mask = overlap_mask(grid)
    rr, cc = np.nonzero(np.ones_like(mask))
    d = np.hypot(rr - 25, cc - 25) * res
    np.testing.assert_array_equal(mask[rr, cc], d <= 0.10 + 1e-9)
