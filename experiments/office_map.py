"""Write a synthetic office floor as a ROS map_server map, for evaluating on a map larger than the
training's 20 m square:

    python experiments/office_map.py maps/office.yaml            # 40 x 30 m, 5 cm cells
    python -m holonav_jax.evaluate planners=runs/a1_s0_v19,dwa,teb scenarios=map:maps/office.yaml episodes=150

The floor (deterministic, no randomness): outer walls; a 2.4 m corridor along the long side and one
across it; offices at least 5 m wide (each stretch of wall split evenly: 6.2 m on the 40 m floor) on
both sides of the long corridor, each with a 1 m door onto it; in every
office a desk (1.6 x 0.8 m) against its back wall, a cabinet (0.5 x 1 m) beside its door and a table
(1.2 m square) at its centre. Walls are
0.15 m thick. Refuses to overwrite an existing map (`ros_map.save`).
"""

from __future__ import annotations

import argparse

import numpy as np

from holonav_jax import ros_map

WALL = 0.15  # m
CORRIDOR = 2.4  # m, width of both corridors
OFFICE_WIDTH = 5.0  # m along the corridor, the least: a stretch of wall is split into equal offices
DOOR = 1.0  # m
DESK = (1.6, 0.8)  # m, along and across the back wall
CABINET = (0.5, 1.0)  # m, across and along the corridor wall
CABINET_OFFSET = 0.3  # m from the door's edge
TABLE = 1.2  # m, side of a square table at the office's centre


def office_floor(width: float, height: float, resolution: float) -> np.ndarray:
    """bool[rows, cols], True = occupied, row 0 at y = 0: the floor described in the module docstring,
    `width` x `height` m in cells of `resolution` m."""
    rows, cols = round(height / resolution), round(width / resolution)
    grid = np.zeros((rows, cols), bool)

    def box(x0, y0, x1, y1, value=True):  # metres, clipped to the map
        r0, r1 = max(0, round(y0 / resolution)), min(rows, round(y1 / resolution))
        c0, c1 = max(0, round(x0 / resolution)), min(cols, round(x1 / resolution))
        grid[r0:r1, c0:c1] = value

    box(0, 0, width, WALL)
    box(0, height - WALL, width, height)
    box(0, 0, WALL, height)
    box(width - WALL, 0, width, height)
    mid_y, mid_x = height / 2, width / 2
    low_wall, high_wall = mid_y - CORRIDOR / 2, mid_y + CORRIDOR / 2  # the long corridor's walls
    box(0, low_wall - WALL, width, low_wall)
    box(0, high_wall, width, high_wall + WALL)
    # Offices along both walls of the long corridor, in the two halves left and right of the cross one.
    halves = ((WALL, mid_x - CORRIDOR / 2), (mid_x + CORRIDOR / 2, width - WALL))
    for x_lo, x_hi in halves:
        count = max(1, int((x_hi - x_lo) // OFFICE_WIDTH))
        edges = np.linspace(x_lo, x_hi, count + 1)
        for side in (-1, 1):
            y_wall = low_wall if side < 0 else high_wall
            y_back = WALL if side < 0 else height - WALL
            y_lo, y_hi = sorted((y_wall, y_back))
            for a, b in zip(edges[:-1], edges[1:]):
                box(b - WALL / 2, y_lo, b + WALL / 2, y_hi)  # partition to the next office (or the cross corridor)
                door = (a + b) / 2
                wall_lo, wall_hi = (y_wall - WALL, y_wall) if side < 0 else (y_wall, y_wall + WALL)
                box(door - DOOR / 2, wall_lo, door + DOOR / 2, wall_hi, value=False)
                desk_lo, desk_hi = (y_back, y_back + DESK[1]) if side < 0 else (y_back - DESK[1], y_back)
                box(door - DESK[0] / 2, desk_lo, door + DESK[0] / 2, desk_hi)
                cabinet_x = door + DOOR / 2 + CABINET_OFFSET
                inner = y_wall - WALL if side < 0 else y_wall + WALL  # the office side of the corridor wall
                cabinet_lo, cabinet_hi = sorted((inner, inner + side * CABINET[0]))
                box(cabinet_x, cabinet_lo, cabinet_x + CABINET[1], cabinet_hi)
                centre_y = (y_lo + y_hi) / 2
                box(door - TABLE / 2, centre_y - TABLE / 2, door + TABLE / 2, centre_y + TABLE / 2)
    # The cross corridor: open its crossings with the long corridor's walls, close its ends' partitions.
    box(mid_x - CORRIDOR / 2, low_wall - WALL, mid_x + CORRIDOR / 2, high_wall + WALL, value=False)
    box(mid_x - CORRIDOR / 2 - WALL / 2, WALL, mid_x - CORRIDOR / 2 + WALL / 2, low_wall)
    box(mid_x + CORRIDOR / 2 - WALL / 2, WALL, mid_x + CORRIDOR / 2 + WALL / 2, low_wall)
    box(mid_x - CORRIDOR / 2 - WALL / 2, high_wall, mid_x - CORRIDOR / 2 + WALL / 2, height - WALL)
    box(mid_x + CORRIDOR / 2 - WALL / 2, high_wall, mid_x + CORRIDOR / 2 + WALL / 2, height - WALL)
    return grid


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out", help="the map's .yaml path (its .pgm is written beside it)")
    ap.add_argument("--width", type=float, default=40.0, help="m (default 40)")
    ap.add_argument("--height", type=float, default=30.0, help="m (default 30)")
    ap.add_argument("--resolution", type=float, default=0.05, help="m per cell (default 0.05, common for ROS maps)")
    args = ap.parse_args(argv)
    if not (args.width >= 4 * OFFICE_WIDTH and args.height >= 2 * CORRIDOR + 4.0):
        ap.error(f"--width must be >= {4 * OFFICE_WIDTH:g} m and --height >= {2 * CORRIDOR + 4:g} m")
    if not 0 < args.resolution <= 0.1:
        ap.error("--resolution must be in (0, 0.1] m")
    grid = office_floor(args.width, args.height, args.resolution)
    try:
        ros_map.save(args.out, grid, args.resolution)
    except FileExistsError as err:
        ap.error(str(err))
    print(f"wrote {args.out}: {args.width:g} x {args.height:g} m, {grid.shape[1]} x {grid.shape[0]} cells of "
          f"{args.resolution} m, {grid.mean():.0%} occupied")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
