"""An autonomous explorer that covers a scene's traversable terrain.

It may use the simulator's ground truth for what is non-traversable, as the paper's data
collection did: obstacle footprints (trees, bushes, pillars, rocks), inflated by the vehicle's
half width and a margin, are blocked on a coarse occupancy grid. Everything else is fair game,
including the terrain that is hard for the vehicle: targets are drawn class by class, so bumps,
rough patches, potholes and slopes are visited as often as plain ground and trails, at varied
speeds and from varied headings. Paths come from A* on the occupancy grid; a pure-pursuit
controller follows them.

Frames: world frame throughout (x, y [m]; yaw about z [rad]).
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from scate_gym.semantics import SemanticClass
from scate_gym.terrain import Pose2D, Terrain
from scate_gym.vehicle import VehicleSpec

__all__ = ["Explorer", "ExplorerConfig", "OccupancyGrid"]


@dataclass(frozen=True)
class ExplorerConfig:
    """How the explorer drives."""

    grid_cell_m: float = 0.5
    """Occupancy grid resolution [m]."""
    obstacle_margin_m: float = 1.0
    """Clearance kept from obstacle footprints beyond the vehicle's half width [m]."""
    edge_margin_m: float = 5.0
    """Clearance kept from the map edge [m]."""
    speed_range_mps: tuple[float, float] = (1.5, 7.0)
    """Cruise speed drawn per target, capped at the vehicle's top speed [m/s]."""
    lookahead_m: float = 3.0
    """Pure-pursuit lookahead distance [m]."""
    max_lateral_accel_mps2: float = 2.0
    """Cruise speed is capped so that the pursued arc stays below this [m/s^2]."""
    target_reached_m: float = 2.0
    stuck_time_s: float = 3.0
    """Below 0.3 m/s for this long: back up, then choose another target [s]."""
    reverse_time_s: float = 1.5

    def __post_init__(self) -> None:
        lo, hi = self.speed_range_mps
        if not 0 < lo <= hi:
            raise ValueError(f"speed_range_mps must satisfy 0 < low <= high, got {lo, hi}")
        if self.grid_cell_m <= 0 or self.lookahead_m <= 0:
            raise ValueError("grid_cell_m and lookahead_m must be > 0")


class OccupancyGrid:
    """Free/blocked cells of a terrain for a vehicle, at ``cell_m`` resolution.

    Cell ``[i, j]`` has its centre at ``(x0 + (j + 0.5) cell, y0 + (i + 0.5) cell)``.
    """

    def __init__(
        self, terrain: Terrain, vehicle: VehicleSpec, cell_m: float, margin_m: float, edge_m: float
    ) -> None:
        x0, x1, y0, y1 = terrain.extent()
        self.x0, self.y0, self.cell = x0, y0, cell_m
        nx, ny = int((x1 - x0) / cell_m), int((y1 - y0) / cell_m)
        xs = x0 + (np.arange(nx) + 0.5) * cell_m
        ys = y0 + (np.arange(ny) + 0.5) * cell_m
        gx, gy = np.meshgrid(xs, ys)
        free = (gx > x0 + edge_m) & (gx < x1 - edge_m) & (gy > y0 + edge_m) & (gy < y1 - edge_m)
        half_width = 0.5 * max(vehicle.chassis_size_m[1], vehicle.track_m + vehicle.wheel_width_m)
        half_diagonal = 0.5 * float(np.hypot(*vehicle.chassis_size_m[:2]))
        # Distance from each cell centre to the nearest obstacle footprint [m].
        clearance = np.full(gx.shape, np.inf)
        window = half_diagonal + margin_m + 1.0
        for ob in terrain.obstacles:
            ox, oy, rad = ob.position_m[0], ob.position_m[1], ob.footprint_radius_m
            reach = rad + window
            j0, j1 = int((ox - reach - x0) / cell_m), int((ox + reach - x0) / cell_m) + 1
            i0, i1 = int((oy - reach - y0) / cell_m), int((oy + reach - y0) / cell_m) + 1
            j0, i0 = max(j0, 0), max(i0, 0)
            d = np.hypot(gx[i0:i1, j0:j1] - ox, gy[i0:i1, j0:j1] - oy) - rad
            np.minimum(clearance[i0:i1, j0:j1], d, out=clearance[i0:i1, j0:j1])
        free &= clearance > half_width + margin_m
        # The map edge (where the episode ends) counts as an obstacle for the outline probes.
        edge = np.minimum.reduce([gx - x0, x1 - gx, gy - y0, y1 - gy]) - 1.5
        self.clearance_m = np.minimum(clearance, edge)
        """(ny, nx) distance from the cell centre to the nearest obstacle footprint or to the
        map edge less 1.5 m [m]."""
        # A* prefers the middle of free space: cells within 3 m of the limit cost up to 4x.
        slack = self.clearance_m - (half_width + margin_m)
        self.penalty = 3.0 * np.clip(1.0 - slack / 3.0, 0.0, 1.0)
        """(ny, nx) extra A* cost per cell entered."""
        self.spawn = free & (clearance > half_diagonal + margin_m)
        """(ny, nx) bool: the whole vehicle fits here at any heading."""
        self.free = free
        # Keep only the connected free region that holds the start.
        labels, _ = ndimage.label(free)
        si, sj = self.index(terrain.start.x_m, terrain.start.y_m)
        if labels[si, sj] > 0:
            free &= labels == labels[si, sj]
            self.spawn &= labels == labels[si, sj]
        self.free = free
        """(ny, nx) bool: reachable and clear of obstacles."""
        self.classes = terrain.class_at(gx, gy)
        """(ny, nx) int8 ground class at each cell centre."""

    def index(self, x: float, y: float) -> tuple[int, int]:
        """(row, column) of the cell holding world (x, y), clamped to the grid."""
        ny, nx = self.free.shape
        j = min(max(int((x - self.x0) / self.cell), 0), nx - 1)
        i = min(max(int((y - self.y0) / self.cell), 0), ny - 1)
        return i, j

    def centre(self, i: int, j: int) -> tuple[float, float]:
        return self.x0 + (j + 0.5) * self.cell, self.y0 + (i + 0.5) * self.cell

    def nearest_free(self, i: int, j: int) -> tuple[int, int]:
        if self.free[i, j]:
            return i, j
        fi, fj = np.nonzero(self.free)
        k = int(np.argmin((fi - i) ** 2 + (fj - j) ** 2))
        return int(fi[k]), int(fj[k])

    def plan(self, start: tuple[int, int], goal: tuple[int, int]) -> list[tuple[int, int]] | None:
        """8-connected A* from ``start`` to ``goal`` cells; ``None`` if unreachable."""
        free = self.free
        penalty = self.penalty
        ny, nx = free.shape
        gi, gj = goal
        steps = [(-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (-1, 1), (1, -1), (1, 1)]
        cost = {start: 0.0}
        parent: dict[tuple[int, int], tuple[int, int]] = {}
        heap = [(math.hypot(start[0] - gi, start[1] - gj), start)]
        while heap:
            _, node = heapq.heappop(heap)
            if node == goal:
                path = [node]
                while node in parent:
                    node = parent[node]
                    path.append(node)
                return path[::-1]
            i, j = node
            for di, dj in steps:
                ni, nj = i + di, j + dj
                if not (0 <= ni < ny and 0 <= nj < nx) or not free[ni, nj]:
                    continue
                new = cost[node] + (1.4142 if di and dj else 1.0) + penalty[ni, nj]
                if new < cost.get((ni, nj), math.inf):
                    cost[(ni, nj)] = new
                    parent[(ni, nj)] = node
                    heapq.heappush(heap, (new + math.hypot(ni - gi, nj - gj), (ni, nj)))
        return None


class Explorer:
    """Chooses targets over the traversable classes and drives to them.

    Args:
        terrain, vehicle: the scene and the vehicle.
        rng: source of every random choice (targets, speeds).
        config: driving parameters.
    """

    def __init__(
        self,
        terrain: Terrain,
        vehicle: VehicleSpec,
        rng: np.random.Generator,
        config: ExplorerConfig | None = None,
    ) -> None:
        self.config = cfg = config or ExplorerConfig()
        self.vehicle = vehicle
        self.rng = rng
        self.grid = OccupancyGrid(
            terrain, vehicle, cfg.grid_cell_m, cfg.obstacle_margin_m, cfg.edge_margin_m
        )
        self.present_classes = [
            int(c)
            for c in SemanticClass
            if c <= SemanticClass.SLOPE and (self.grid.classes[self.grid.free] == c).any()
        ]
        self.path: np.ndarray = np.zeros((0, 2))
        self.speed_mps = 0.0
        self._slow_s = 0.0
        self._reverse_s = 0.0

    def random_free_pose(self) -> Pose2D:
        """A random position where the vehicle fits at any heading, with a random heading."""
        fi, fj = np.nonzero(self.grid.spawn)
        k = int(self.rng.integers(len(fi)))
        x, y = self.grid.centre(int(fi[k]), int(fj[k]))
        return Pose2D(x, y, float(self.rng.uniform(-math.pi, math.pi)))

    def _new_target(self, x: float, y: float) -> None:
        grid, cfg = self.grid, self.config
        start = grid.nearest_free(*grid.index(x, y))
        for _ in range(20):
            cls = self.present_classes[int(self.rng.integers(len(self.present_classes)))]
            fi, fj = np.nonzero(grid.free & (grid.classes == cls))
            k = int(self.rng.integers(len(fi)))
            path = grid.plan(start, (int(fi[k]), int(fj[k])))
            if path is not None and len(path) > 4:
                self.path = np.array([grid.centre(i, j) for i, j in path])
                top = min(cfg.speed_range_mps[1], self.vehicle.top_speed_mps)
                self.speed_mps = float(self.rng.uniform(min(cfg.speed_range_mps[0], top), top))
                return
        self.path = np.zeros((0, 2))

    def _outline_blocked(self, x: float, y: float, cy: float, sy: float, shift_m: float) -> bool:
        """Some point of the vehicle's outline, moved ``shift_m`` along the heading (negative:
        backwards), comes within 0.3 m of an obstacle footprint."""
        length, width = self.vehicle.chassis_size_m[:2]
        hl, hw = 0.5 * length, 0.5 * width + 0.5 * self.vehicle.wheel_width_m
        for fx in (-hl, 0.0, hl):
            for fy in (-hw, hw):
                px = x + cy * (fx + shift_m) - sy * fy
                py = y + sy * (fx + shift_m) + cy * fy
                i, j = self.grid.index(px, py)
                if self.grid.clearance_m[i, j] < 0.3:
                    return True
        return False

    def act(self, x: float, y: float, yaw: float, speed_mps: float, dt_s: float) -> np.ndarray:
        """Action (throttle, steer) in [-1, 1] from the ground-truth pose (x, y [m], yaw [rad])
        and forward speed [m/s]; ``dt_s`` is the control period [s]."""
        cfg = self.config
        cy, sy = math.cos(yaw), math.sin(yaw)
        if self._reverse_s > 0:
            self._reverse_s -= dt_s
            if self._reverse_s <= 0 or self._outline_blocked(x, y, cy, sy, -0.8):
                self._reverse_s = 0.0
                self._new_target(x, y)
            return np.array([-0.5, 0.0])
        if len(self.path) == 0 or math.dist((x, y), self.path[-1]) < cfg.target_reached_m:
            self._new_target(x, y)
            if len(self.path) == 0:
                return np.array([-1.0 if speed_mps > 0.5 else 0.0, 0.0])
        self._slow_s = self._slow_s + dt_s if abs(speed_mps) < 0.3 else 0.0
        if self._slow_s > cfg.stuck_time_s:
            # Back up only where the ground behind is free; else give up this target.
            self._slow_s = 0.0
            if not self._outline_blocked(x, y, cy, sy, -0.8):
                self._reverse_s = cfg.reverse_time_s
                return np.array([-0.5, 0.0])
            self._new_target(x, y)
        # Drop passed waypoints, then pursue the first one beyond the lookahead.
        d = np.hypot(self.path[:, 0] - x, self.path[:, 1] - y)
        nearest = int(np.argmin(d))
        self.path = self.path[nearest:]
        d = d[nearest:]
        ahead = np.nonzero(d > cfg.lookahead_m)[0]
        tx, ty = self.path[ahead[0]] if len(ahead) else self.path[-1]
        dx, dy = tx - x, ty - y
        lx = cy * dx + sy * dy
        ly = -sy * dx + cy * dy
        curvature = 2.0 * ly / max(lx * lx + ly * ly, 1e-6)
        if lx < 0.0:  # target behind: turn fully towards its side
            curvature = math.copysign(1.0 / self.vehicle.wheelbase_m, ly if ly else 1.0)
        steer = math.atan(self.vehicle.wheelbase_m * curvature)
        steer /= math.radians(self.vehicle.max_steer_deg)
        # Speed: lateral acceleration within limits on the pursued arc; crawl when the ground
        # ahead of the bumper is too close to an obstacle.
        target = min(
            self.speed_mps, math.sqrt(cfg.max_lateral_accel_mps2 / max(abs(curvature), 1e-3))
        )
        target = max(target, 0.8)
        if self._outline_blocked(x, y, cy, sy, max(0.5, 0.6 * speed_mps)):
            self._new_target(x, y)
            return np.array([-1.0 if speed_mps > 0.3 else 0.0, 0.0])
        throttle = 0.4 * (target - speed_mps)
        return np.clip(np.array([throttle, steer]), -1.0, 1.0)

    def reset(self) -> None:
        """Forget the current path (after the vehicle was placed elsewhere)."""
        self.path = np.zeros((0, 2))
        self._slow_s = self._reverse_s = 0.0
