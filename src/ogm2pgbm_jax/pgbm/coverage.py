"""Where the robot drives: free-space regions, their skeleton and a wavefront coverage path.

The method's recipe (REFERENCE section 1.2): skeletonize the free space (Lee 1994 thinning),
dilate the skeleton, and run Zelinsky's wavefront coverage planner over it from one end of the
skeleton to the other, so that every room is visited.

Details chosen here:

* **Traversable** cells are free cells at least ``robot_radius`` from any cell that is not
  free (walls and unknown space alike), so the path never grazes a wall.
* **Regions** are the 8-connected components of the traversable cells.  A region that reaches
  the map border *leaks*: the outside of the building is painted free.  Then the building is
  found by closing the non-free cells over gaps up to ``max_gap`` metres (doorways, gaps in
  the facade) and filling: free cells that the border cannot reach through the closed walls
  are inside.  Each region gets its own trajectory (or only the largest one).
* **Skeleton**: Lee thinning of each region, spurs shorter than ``prune`` metres removed (they
  come from wall noise and add nothing the LiDAR would not see anyway), then a 2 x 2 dilation.
* **Coverage**: the two skeleton cells farthest apart along the skeleton are its ends.  A
  breadth-first wavefront from the goal end gives every cell its distance; from the start end
  the robot steps to the uncovered 8-neighbour with the highest distance (so it sweeps away
  from the goal first and finishes there).  A cell is covered when the robot stands on it or
  next to it (a 3 x 3 footprint covers the 2-cell-wide dilated band).  At a dead end it drives
  through covered cells to the nearest uncovered one (the "backtracking jump"), so the path is
  one continuous, 8-connected walk.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import cv2
import numpy as np

from ..errors import ParameterError
from ..maps.grid import OccupancyGrid

# 8-neighbourhood, in a fixed order (ties in the greedy step are broken by this order).
_NEIGHBOURS = ((0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1), (-1, 0), (-1, 1))


@dataclass(frozen=True)
class Regions:
    """The free-space regions to cover.

    Attributes:
        traversable: (H, W) bool, free cells at least the robot radius from non-free cells.
        masks: one (H, W) bool mask per region to cover, largest first.
        leaked: the free space reached the map border and was cut to the building.
        message: one line saying what was found (printed by the CLI).
        interior: (H, W) bool building interior when the free space was cut to it, else None.
    """

    traversable: np.ndarray
    masks: tuple[np.ndarray, ...]
    leaked: bool
    message: str
    interior: np.ndarray | None = None


def _components(mask: np.ndarray) -> tuple[int, np.ndarray, np.ndarray]:
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    return n, labels, stats


def _touches_border(stats_row: np.ndarray, shape: tuple[int, int]) -> bool:
    x, y, w, h = stats_row[:4]
    return x == 0 or y == 0 or x + w == shape[1] or y + h == shape[0]


def building_interior(grid: OccupancyGrid, max_gap: float) -> np.ndarray:
    """(H, W) bool: cells enclosed by the map's non-free cells once gaps up to ``max_gap``
    metres are closed (the "inside" of a building whose outside is painted free)."""
    walls = (~grid.free).astype(np.uint8)
    radius = max(1, int(np.ceil(max_gap / 2 / grid.resolution)))
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
    # Pad so that the closing does not glue walls to the map border.
    pad = radius + 1
    padded = cv2.copyMakeBorder(walls, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=0)
    closed = cv2.morphologyEx(padded, cv2.MORPH_CLOSE, kernel)
    # Flood the outside from the padded border through cells the closed walls leave open.
    outside = np.zeros((closed.shape[0] + 2, closed.shape[1] + 2), np.uint8)
    open_ = (closed == 0).astype(np.uint8)
    cv2.floodFill(open_, outside, (0, 0), 2, flags=8)
    inside = open_[pad:-pad, pad:-pad] != 2
    return inside & grid.free


def find_regions(
    grid: OccupancyGrid,
    robot_radius: float = 0.2,
    max_gap: float = 2.0,
    leak: str = "auto",
    regions: str = "all",
    min_region_area: float = 1.0,
    where: str = "map",
) -> Regions:
    """Split the map's free space into the regions the robot can and should cover.

    Args:
        robot_radius: metres; traversable cells keep this clearance from non-free cells.
        max_gap: metres; the widest facade gap (doorway) closed when the outside is free.
        leak: ``"auto"`` (cut a leaking free space to the building) or ``"keep"``.
        regions: ``"all"`` (one trajectory per region) or ``"largest"``.
        min_region_area: m^2; smaller traversable regions are ignored.
        where: name of the map for messages.
    """
    if not robot_radius >= 0:
        raise ParameterError(f"robot_radius must be >= 0 m, got {robot_radius!r}")
    if leak not in ("auto", "keep"):
        raise ParameterError(f"leak must be 'auto' or 'keep', got {leak!r}")
    if regions not in ("all", "largest"):
        raise ParameterError(f"regions must be 'all' or 'largest', got {regions!r}")
    free = grid.free
    if not free.any():
        raise ParameterError(f"{where}: the map has no free cell (value 0) to build a trajectory in")
    res = grid.resolution
    # Distance from each free cell centre to the nearest non-free cell centre, in metres.
    # Beyond the border counts as free, so free space that runs off the map stays wide there
    # (and shows up as a leak below).
    padded = np.pad(free, 1, constant_values=True).astype(np.uint8)
    dist = cv2.distanceTransform(padded, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)[1:-1, 1:-1] * res
    # A cell whose neighbour centre is 1 cell away touches it: require radius + half a cell.
    traversable = free & (dist >= robot_radius + 0.5 * res)
    if not traversable.any():
        raise ParameterError(
            f"{where}: no free space is wide enough for the robot (radius {robot_radius:g} m; "
            f"widest clearance {dist.max():.3f} m)"
        )
    n, labels, stats = _components(traversable)
    leaked = any(_touches_border(stats[i], grid.shape) for i in range(1, n))
    note = ""
    interior = None
    if leaked and leak == "auto":
        inside = building_interior(grid, max_gap)
        if (traversable & inside).any():
            interior = inside
            traversable = traversable & inside
            n, labels, stats = _components(traversable)
            note = (f"free space reaches the map border (outside painted free): covering the "
                    f"building only (gaps up to {max_gap:g} m closed)")
        else:
            note = ("free space reaches the map border but no enclosed building was found "
                    f"with gaps up to {max_gap:g} m: covering all of it")
    elif leaked:
        note = "free space reaches the map border: covering all of it (leak='keep')"
    min_cells = max(1, int(round(min_region_area / (res * res))))
    order = sorted(range(1, n), key=lambda i: (-stats[i, 4], i))
    keep = [i for i in order if stats[i, 4] >= min_cells]
    if not keep:
        raise ParameterError(
            f"{where}: no traversable region of at least {min_region_area:g} m^2 for a robot of "
            f"radius {robot_radius:g} m (largest {stats[order[0], 4] * res * res:.2f} m^2)"
        )
    if regions == "largest":
        keep = keep[:1]
    masks = tuple(labels == i for i in keep)
    area = sum(int(stats[i, 4]) for i in keep) * res * res
    message = f"{len(keep)} region(s) to cover, {area:.1f} m^2 traversable"
    if note:
        message = f"{note}; {message}"
    return Regions(traversable, masks, leaked, message, interior)


# --------------------------------------------------------------------------------------
# skeleton
# --------------------------------------------------------------------------------------
def _neighbour_count(mask: np.ndarray) -> np.ndarray:
    k = np.ones((3, 3), np.float32)
    k[1, 1] = 0
    return cv2.filter2D(mask.astype(np.float32), -1, k, borderType=cv2.BORDER_CONSTANT)


def _clustered(cells: list[tuple[int, int]]) -> bool:
    """Whether the cells form one 8-connected cluster."""
    todo, seen = [cells[0]], {cells[0]}
    rest = set(cells[1:])
    while todo:
        r, c = todo.pop()
        for q in [q for q in rest if abs(q[0] - r) <= 1 and abs(q[1] - c) <= 1]:
            rest.discard(q)
            seen.add(q)
            todo.append(q)
    return not rest


def prune_spurs(skel: np.ndarray, max_length_cells: int) -> np.ndarray:
    """Remove end branches of at most ``max_length_cells`` cells (one pass).

    A branch is walked from its end point until the walk reaches a cell whose other
    neighbours do not form one cluster (a junction, which is kept); a cell whose other
    neighbours touch each other still belongs to the branch.
    """
    if max_length_cells <= 0:
        return skel
    skel = skel.copy()
    h, w = skel.shape
    ends = np.argwhere(skel & (_neighbour_count(skel) == 1))
    for r0, c0 in ends:
        branch: list[tuple[int, int]] = []
        visited = set()
        cell = (int(r0), int(c0))
        reached_junction = False
        while len(branch) <= max_length_cells:
            visited.add(cell)
            r, c = cell
            nxt = [(r + dr, c + dc) for dr, dc in _NEIGHBOURS
                   if 0 <= r + dr < h and 0 <= c + dc < w and skel[r + dr, c + dc]
                   and (r + dr, c + dc) not in visited]
            if not nxt:        # an isolated line: not a spur of anything
                break
            branch.append(cell)
            if len(nxt) == 1:
                cell = nxt[0]
                continue
            reached_junction = True
            if not _clustered(nxt):   # `cell` is the junction itself: keep it
                branch.pop()
            break
        if reached_junction and len(branch) <= max_length_cells:
            for q in branch:
                skel[q] = False
    return skel


def skeleton(mask: np.ndarray, resolution: float, prune: float = 0.5) -> np.ndarray:
    """Lee skeleton of ``mask`` with spurs up to ``prune`` metres removed, dilated 2 x 2."""
    from skimage.morphology import skeletonize

    skel = skeletonize(mask, method="lee").astype(bool)
    if not skel.any():  # a region thinner than the thinning can resolve
        r, c = np.argwhere(mask)[len(np.argwhere(mask)) // 2]
        skel[r, c] = True
    skel = prune_spurs(skel, int(round(prune / resolution)))
    band = cv2.dilate(skel.astype(np.uint8), np.ones((2, 2), np.uint8),
                      anchor=(0, 0)).astype(bool)
    return band & mask


# --------------------------------------------------------------------------------------
# wavefront coverage
# --------------------------------------------------------------------------------------
def _graph(cells_mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cells of the mask and, per cell, its 8 neighbour ids (-1 where absent)."""
    h, w = cells_mask.shape
    cells = np.argwhere(cells_mask)
    ids = np.full((h + 2, w + 2), -1, np.int64)
    ids[cells[:, 0] + 1, cells[:, 1] + 1] = np.arange(len(cells))
    nbr = np.stack([ids[cells[:, 0] + 1 + dr, cells[:, 1] + 1 + dc] for dr, dc in _NEIGHBOURS],
                   axis=1)
    return cells, nbr


def _bfs(nbr: np.ndarray, source: int) -> np.ndarray:
    """Hop distances from ``source`` over the 8-connected graph (-1 = unreachable)."""
    dist = np.full(len(nbr), -1, np.int64)
    dist[source] = 0
    frontier = np.array([source])
    d = 0
    while len(frontier):
        d += 1
        cand = nbr[frontier].ravel()
        cand = np.unique(cand[cand >= 0])
        cand = cand[dist[cand] < 0]
        dist[cand] = d
        frontier = cand
    return dist


def coverage_path(band: np.ndarray) -> np.ndarray:
    """Zelinsky wavefront coverage walk over the cells of ``band`` (one connected region).

    Returns (K, 2) int (row, col) cells, consecutive cells 8-neighbours, starting at one end of
    the band and covering (standing on or next to) every band cell.
    """
    cells, nbr = _graph(band)
    n = len(cells)
    if n == 0:
        raise ParameterError("coverage_path: empty band")
    # Ends: the two cells farthest apart along the band (double sweep), in the component of
    # the first cell (the band of one region is connected; guard against stray pieces).
    d0 = _bfs(nbr, 0)
    a = int(np.argmax(d0))
    goal_dist = _bfs(nbr, a)
    b = int(np.argmax(goal_dist))
    wave = _bfs(nbr, b)  # wavefront from the goal end b; start at a, the farthest cell
    reachable = wave >= 0
    covered = ~reachable  # cells in other pieces never count
    # Footprint: a cell covers itself and its neighbours.
    foot = np.concatenate([np.arange(n)[:, None], nbr], axis=1)

    def cover(i: int) -> int:
        f = foot[i]
        f = f[f >= 0]
        new = int((~covered[f]).sum())
        covered[f] = True
        return new

    remaining = int((~covered).sum())
    order = [a]
    remaining -= cover(a)
    cur = a
    while remaining > 0:
        # Greedy: the uncovered neighbour farthest from the goal; else a neighbour that
        # covers an uncovered cell; else jump to the nearest uncovered cell.
        best, best_val = -1, -1
        for j in nbr[cur]:
            if j >= 0 and not covered[j] and wave[j] > best_val:
                best, best_val = j, wave[j]
        if best < 0:
            gain_best = 0
            for j in nbr[cur]:
                if j >= 0:
                    f = foot[j]
                    gain = int((~covered[f[f >= 0]]).sum())
                    if gain > gain_best or (gain == gain_best and gain and wave[j] > best_val):
                        best, gain_best, best_val = j, gain, wave[j]
        if best >= 0:
            order.append(best)
            cur = best
            remaining -= cover(cur)
        else:
            steps = _path_to_nearest_uncovered(nbr, cur, covered)
            for j in steps:
                remaining -= cover(j)
            order.extend(steps)
            cur = steps[-1]
    return cells[np.asarray(order)]


def _path_to_nearest_uncovered(nbr: np.ndarray, start: int, covered: np.ndarray) -> list[int]:
    """Shortest 8-connected walk from ``start`` to the nearest uncovered cell (excl. start)."""
    parent = {start: -1}
    queue = deque([start])
    while queue:
        i = queue.popleft()
        for j in nbr[i]:
            if j < 0 or j in parent:
                continue
            parent[j] = i
            if not covered[j]:
                path = [int(j)]
                while parent[path[-1]] != start:
                    path.append(int(parent[path[-1]]))
                return path[::-1]
            queue.append(j)
    raise RuntimeError("coverage_path: uncovered cells unreachable")  # guarded by `reachable`
