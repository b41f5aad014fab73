"""ROS map_server maps: hand-made PGM + YAML files read as map_server reads them, and a round trip."""

from __future__ import annotations

import numpy as np
import pytest

from holonav_jax import ros_map

# A 2 x 3 image, first row at the top. With map_server's trinary rule, occupancy (255 - p) / 255:
# 0 -> 1.0 occupied, 80 -> 0.69 occupied (> 0.65), 100 -> 0.61 unknown, 205 -> 0.196 unknown (not < 0.196),
# 254 -> 0.004 free, 250 -> 0.02 free.
PIXELS = np.array([[0, 80, 100], [205, 254, 250]], np.uint8)
YAML = ("image: {image}\nresolution: 0.05\norigin: [-1.5, 2.0, 0.0]\nnegate: {negate}\n"
        "occupied_thresh: 0.65\nfree_thresh: 0.196\n")


def _write(tmp_path, body: bytes, negate: int = 0, name: str = "map.pgm"):
    (tmp_path / name).write_bytes(body)
    (tmp_path / "map.yaml").write_text(YAML.format(image=name, negate=negate))
    return tmp_path / "map.yaml"


def test_trinary_thresholds_and_the_row_flip(tmp_path):
    m = ros_map.load(_write(tmp_path, b"P5\n3 2\n255\n" + PIXELS.tobytes()))
    # Grid row 0 is the image's bottom row (the origin's y).
    np.testing.assert_array_equal(m.occupied, [[False, False, False], [True, True, False]])
    np.testing.assert_array_equal(m.unknown, [[True, False, False], [False, False, True]])
    assert m.resolution == 0.05 and m.origin == (-1.5, 2.0, 0.0)


def test_negate_reads_bright_pixels_as_occupied(tmp_path):
    m = ros_map.load(_write(tmp_path, b"P5\n3 2\n255\n" + PIXELS.tobytes(), negate=1))
    # occupancy p / 255: 250, 254 occupied; 205 (0.80) occupied; 0 free; 80 (0.31), 100 (0.39) unknown.
    np.testing.assert_array_equal(m.occupied, [[True, True, True], [False, False, False]])
    np.testing.assert_array_equal(m.unknown, [[False, False, False], [False, True, True]])


def test_plain_pgm_with_comments_and_16_bit_pgm_read_the_same(tmp_path):
    binary = ros_map.load(_write(tmp_path, b"P5\n3 2\n255\n" + PIXELS.tobytes(), name="a.pgm"))
    plain = b"P2\n# made by hand\n3 2 # width height\n255\n" + " ".join(map(str, PIXELS.ravel())).encode()
    ascii_map = ros_map.load(_write(tmp_path, plain, name="b.pgm"))
    wide = b"P5\n3 2\n65535\n" + (PIXELS.astype(">u2") * 257).tobytes()  # 257 x p: the same level in 16 bits
    wide_map = ros_map.load(_write(tmp_path, wide, name="c.pgm"))
    for other in (ascii_map, wide_map):
        np.testing.assert_array_equal(other.occupied, binary.occupied)
        np.testing.assert_array_equal(other.unknown, binary.unknown)


def test_save_then_load_round_trips_and_never_overwrites(tmp_path):
    rng = np.random.default_rng(3)
    occupied = rng.random((37, 52)) < 0.3
    unknown = ~occupied & (rng.random((37, 52)) < 0.2)
    folder = tmp_path / "maps"  # not there yet: save creates it
    ros_map.save(folder / "level.yaml", occupied, 0.1, unknown, origin=(1.0, -2.0, 0.0))
    m = ros_map.load(folder / "level.yaml")
    np.testing.assert_array_equal(m.occupied, occupied)
    np.testing.assert_array_equal(m.unknown, unknown)
    assert m.resolution == 0.1 and m.origin == (1.0, -2.0, 0.0)
    # map_saver's convention: the image's first row is the grid's last.
    assert ros_map.read_pgm(folder / "level.pgm")[0, 0] == (0 if occupied[-1, 0] else 205 if unknown[-1, 0] else 254)
    before = (folder / "level.pgm").read_bytes()
    with pytest.raises(FileExistsError, match="level"):
        ros_map.save(folder / "level.yaml", ~occupied, 0.1)
    assert (folder / "level.pgm").read_bytes() == before


@pytest.mark.parametrize("body, yaml_text, message", [
    (b"\x89PNG\r\n\x1a\n", None, "not a PGM"),
    (b"P5\n3 2\n255\n" + bytes(3), None, "fewer than 3 x 2 pixels"),
    (b"P5\n3 2\n255\n" + bytes(6), "image: map.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n", "occupied_thresh"),
    (b"P5\n3 2\n255\n" + bytes(6), YAML.format(image="map.pgm", negate=0) + "mode: raw\n", "trinary"),
    (b"P5\n3 2\n255\n" + bytes(6), YAML.format(image="gone.pgm", negate=0), "gone.pgm"),
    (b"P5\n3 2\n255\n" + bytes(6), YAML.format(image="map.pgm", negate=0).replace("0.05", ".inf"), "finite"),
    (b"P5\n3 2\n255\n" + bytes(6), YAML.format(image="map.pgm", negate=0).replace("0.05", "null"),
     "resolution must be a number, got None"),
    (b"P5\n3 2\n255\n" + bytes(6), YAML.format(image="map.pgm", negate=0).replace("0.65", "[0.65]"),
     "occupied_thresh must be a number"),
    (b"P5\n3 2\n255\n" + bytes(6), YAML.format(image="map.pgm", negate="'yes'"), "negate must be 0 or 1"),
    (b"P5\n3 2\n255\n" + bytes(6), YAML.format(image="map.pgm", negate=0).replace("-1.5", "west"),
     "origin must be"),
    (b"P2\n3 2\n100\n0 0 0 0 0 300", None, "300 exceeds the PGM's maxval 100"),
    (b"P2\n3 2\n255\n0 0 0 0 0 x", None, "must be integers"),
    (b"P5\n3 2\n255# a comment, never ended", None, "header ends early"),
])
def test_bad_files_are_clear_errors(tmp_path, body, yaml_text, message):
    path = _write(tmp_path, body)
    if yaml_text is not None:
        path.write_text(yaml_text)
    with pytest.raises(ros_map.MapFileError, match=message):
        ros_map.load(path)


def test_a_comment_after_maxval_is_not_read_as_pixels(tmp_path):
    plain = ros_map.load(_write(tmp_path, b"P5\n3 2\n255\n" + PIXELS.tobytes(), name="a.pgm"))
    commented = ros_map.load(_write(tmp_path, b"P5\n3 2\n255# made by hand\n" + PIXELS.tobytes(), name="b.pgm"))
    np.testing.assert_array_equal(commented.occupied, plain.occupied)
    np.testing.assert_array_equal(commented.unknown, plain.unknown)


def test_a_resolution_stored_in_float32_is_the_resolution_it_rounds(tmp_path):
    """0.1 and 0.05 m written as float32 (0.10000000149..., 0.0500000007...) size and resample a map as
    0.1 and 0.05 do, at any size: the rounding error grows with the cell count, the tolerance with it."""
    rng = np.random.default_rng(11)
    for cells, source in ((150, 0.1), (1000, 0.1), (400, 0.05), (2000, 0.05)):
        grid = rng.random((cells, cells)) < 0.1
        exact = ros_map.RosMap(occupied=grid, unknown=np.zeros_like(grid), resolution=source, origin=(0.0, 0.0, 0.0))
        rounded = exact._replace(resolution=float(np.float32(source)))
        target = round(cells * source / 0.1)
        assert ros_map.resampled_shape(rounded, 0.1) == ros_map.resampled_shape(exact, 0.1) == (target, target)
        np.testing.assert_array_equal(ros_map.fit(rounded, target, 0.1), ros_map.fit(exact, target, 0.1))


def test_fit_places_the_map_in_the_lower_left_corner(tmp_path):
    room = np.zeros((80, 100), bool)
    room[0, :] = room[-1, :] = room[:, 0] = room[:, -1] = True
    room[40, :80] = True
    ros_map.save(tmp_path / "room.yaml", room, 0.1)
    grid = ros_map.fit(ros_map.load(tmp_path / "room.yaml"), 200, 0.1)
    assert grid.shape == (200, 200) and np.array_equal(grid[:80, :100], room)
    assert grid[80:].all() and grid[:, 100:].all()  # outside the map: occupied


def test_params_on_map_checks_its_grids_before_building_anything():
    """(Building levels on a map is checked in test_evaluate, through a map scenario.)"""
    import holonav_jax

    env = holonav_jax.NavEnv(holonav_jax.EnvConfig())
    with pytest.raises(ValueError, match="known has shape"):
        env.params_on_map(np.zeros((100, 100), bool))
    known = np.zeros((200, 200), bool)
    known[5, 5] = True
    with pytest.raises(ValueError, match="known obstacle must be occupied"):
        env.params_on_map(known, occupied=np.zeros((200, 200), bool))
    with pytest.raises(ValueError, match="stage"):
        env.params_on_map(known, stage=9)


def test_a_map_s_edge_is_a_wall_and_a_route_longer_than_the_plan_buffer_is_refused():
    """`params_on_map` on a grid free up to its edge: the outermost cells become a wall (no robot drives
    off the world, no beam leaves it unread), and a start-goal pair whose global plan would not fit in
    `plan.max_points` points is drawn again instead of being cut; when no pair fits, a RuntimeError names
    the setting. On a free 20 m square with 80 plan points, pairs 12-13 m apart need at least 85 points
    (one per cell, diagonal steps included); pairs 3-5 m apart need at most 51."""
    import dataclasses

    import jax

    import holonav_jax

    env, _ = holonav_jax.make(agent=2, stage=7, pool_size=4, **{"plan.max_points": 80, "plan.num_waypoints": 10})
    free = np.zeros((200, 200), bool)
    stages = env.config.stages

    def apart(low, high):
        return dataclasses.replace(stages, goal_distance_min=(low,) * 7, goal_distance_max=(high,) * 7)

    with pytest.raises(RuntimeError, match="plan.max_points = 80"):
        env.params_on_map(free, stages=apart(12.0, 13.0))
    levels = jax.device_get(env.params_on_map(free, stages=apart(3.0, 5.0)).pool.levels)
    ring = np.ones((200, 200), bool)
    ring[1:-1, 1:-1] = False
    res = env.config.map.resolution
    for i in range(4):
        assert np.array_equal(levels.known[i], ring) and np.array_equal(levels.occupied[i], ring)
        # the cell centre at x = 0.35 m is 0.25 m from the wall cell at the left edge (which ends at x = 0.1 m)
        assert levels.distance[i][100, 3] == pytest.approx(0.25, abs=1e-5)
        length = int(levels.plan_length[i])
        assert 0 < length <= 80
        last = np.floor(levels.plan[i][length - 1] / res).astype(int)
        assert np.array_equal(last, np.floor(levels.goal[i][:2] / res).astype(int)), i  # (col, row) of the goal


def _resample_oracle(m: ros_map.RosMap, resolution: float):
    """Cell by cell: the source cells a target cell overlaps by more than float rounding (float64 geometry)."""
    def overlapped(count, j):
        lo, hi = j * resolution, (j + 1) * resolution
        cells = [i for i in range(count) if min((i + 1) * m.resolution, hi) - max(i * m.resolution, lo) > 1e-9]
        return cells, hi > count * m.resolution + 1e-9

    height, width = (int(np.ceil(n * m.resolution / resolution - 1e-6)) for n in m.occupied.shape)
    occupied, unknown = np.zeros((height, width), bool), np.zeros((height, width), bool)
    for r in range(height):
        rows, row_out = overlapped(m.occupied.shape[0], r)
        for c in range(width):
            cols, col_out = overlapped(m.occupied.shape[1], c)
            occupied[r, c] = m.occupied[np.ix_(rows, cols)].any()
            unknown[r, c] = not occupied[r, c] and (m.unknown[np.ix_(rows, cols)].any() or row_out or col_out)
    return occupied, unknown


@pytest.mark.parametrize("source, target",
                         [(0.05, 0.1), (0.05, 0.15), (0.07, 0.1), (0.03, 0.1), (0.2, 0.1), (0.1, 0.1)])
def test_resample_marks_a_cell_occupied_if_any_part_of_it_is(source, target):
    rng = np.random.default_rng(7)
    cells = rng.random((23, 31))
    m = ros_map.RosMap(occupied=cells < 0.08, unknown=(cells > 0.08) & (cells < 0.12), resolution=source,
                       origin=(1.0, -2.0, 0.3))
    out = ros_map.resample(m, target)
    occupied, unknown = _resample_oracle(m, target)
    assert out.resolution == target and out.origin == m.origin
    assert np.array_equal(out.occupied, occupied) and np.array_equal(out.unknown, unknown)
    if (source, target) == (0.05, 0.1):  # whole 2 x 2 blocks, except the 23rd row and 31st column, half outside the map
        assert np.array_equal(out.occupied[:11, :15], m.occupied[:22, :30].reshape(11, 2, 15, 2).any(axis=(1, 3)))
        assert np.all(out.unknown[11, :] | out.occupied[11, :]) and np.all(out.unknown[:, 15] | out.occupied[:, 15])
    if (source, target) == (0.2, 0.1):  # each cell becomes 2 x 2
        assert np.array_equal(out.occupied, np.kron(m.occupied, np.ones((2, 2), int)).astype(bool))


def test_fit_resamples_a_finer_map(tmp_path):
    fine = np.zeros((160, 200), bool)  # a 8 x 10 m room of 5 cm cells, one wall across it
    fine[0, :] = fine[-1, :] = fine[:, 0] = fine[:, -1] = True
    fine[81, :160] = True
    ros_map.save(tmp_path / "room.yaml", fine, 0.05)
    grid = ros_map.fit(ros_map.load(tmp_path / "room.yaml"), 120, 0.1)
    room = np.zeros((80, 100), bool)
    room[0, :] = room[-1, :] = room[:, 0] = room[:, -1] = True
    room[40, :80] = True  # 5 cm row 81 lies in 10 cm row 40
    assert np.array_equal(grid[:80, :100], room) and grid[80:].all() and grid[:, 100:].all()


def test_fit_names_the_setting_that_does_not_match(tmp_path):
    ros_map.save(tmp_path / "m.yaml", np.zeros((30, 50), bool), 0.05)
    m = ros_map.load(tmp_path / "m.yaml")
    with pytest.raises(ValueError, match="map.size"):
        ros_map.fit(m, 40, 0.05)
    with pytest.raises(ValueError, match=r"map.size.*15 x 25 cells of 0.1 m"):
        ros_map.fit(m, 20, 0.1)
    with pytest.raises(ValueError, match="map.resolution"):
        ros_map.fit(m, 40, 0.0)
    huge = m._replace(resolution=50.0)  # e.g. a typo for 0.05: refused before 15,000 x 25,000 cells are built
    with pytest.raises(ValueError, match="map.size: the map is 15000 x 25000 cells"):
        ros_map.fit(huge, 200, 0.1)


@pytest.mark.parametrize("width_cells, resolution, square, extent", [
    (400, 0.05, 200, (20.0, 1.5)),  # 20 m: the shared 20 m square
    (50, 0.1, 200, (5.0, 3.0)),  # a small map still runs in the shared square
    (401, 0.05, 300, (20.1, 1.5)),  # 20.05 m: 201 cells of 0.1 m, the next step of 100 cells
    (300, 0.1, 300, (30.0, 3.0)),
    (700, 0.05, 400, (35.0, 1.5)),  # 35 m
    (600, 0.1, 600, (60.0, 3.0)),  # 60 m
    (2000, 0.05, 1000, (100.0, 1.5)),  # 100 m: the largest square
])
def test_a_map_scenario_runs_in_the_smallest_square_step_that_holds_it(tmp_path, width_cells, resolution, square,
                                                                        extent):
    from holonav_jax import scenarios

    ros_map.save(tmp_path / "hall.yaml", np.zeros((30, width_cells), bool), resolution)  # 30 rows
    scenario = scenarios.on_map(str(tmp_path / "hall.yaml"))
    assert scenarios.map_cells(scenario) == square
    assert scenarios.eval_env_config(2, 10, map_size=square).map.size == square
    assert np.allclose(scenarios.extent(scenario, 0.1), extent)  # the trajectory figure's limits
    assert scenarios.extent(scenarios.SCENARIOS["obs5"], 0.1) == pytest.approx((20.0, 20.0))


def test_a_map_beyond_the_largest_square_is_refused_in_metres(tmp_path):
    from holonav_jax import scenarios

    ros_map.save(tmp_path / "hall.yaml", np.zeros((30, 2001), bool), 0.05)  # 100.05 m: 1001 cells of 0.1 m
    with pytest.raises(ValueError, match=r"hall.yaml: the map is 100.05 x 1.5 m .* largest evaluation square, 100 m"):
        scenarios.map_cells(scenarios.on_map(str(tmp_path / "hall.yaml")))


def test_the_office_map_of_the_experiments_is_one_room_for_the_robot(tmp_path):
    """experiments/office_map.py: every cell the robot's centre may occupy (farther than its radius from
    a wall) is reachable from every other one (no door too narrow or closed), and the file reads back."""
    from collections import deque

    from experiments import office_map
    from holonav_jax import maps
    from holonav_jax.config import RobotConfig

    assert office_map.main([str(tmp_path / "office.yaml"), "--resolution", "0.1"]) == 0
    grid = ros_map.load(tmp_path / "office.yaml").occupied
    assert grid.shape == (300, 400) and grid[0].all() and grid[:, -1].all()
    free = np.asarray(maps.distance_transform(grid, 0.1)) > RobotConfig().radius
    seen = np.zeros_like(free)
    queue = deque([tuple(np.argwhere(free)[0])])
    seen[queue[0]] = True
    while queue:
        r, c = queue.popleft()
        for nr, nc in ((r + 1, c), (r - 1, c), (r, c + 1), (r, c - 1)):
            if 0 <= nr < free.shape[0] and 0 <= nc < free.shape[1] and free[nr, nc] and not seen[nr, nc]:
                seen[nr, nc] = True
                queue.append((nr, nc))
    assert free.sum() > 0.7 * grid.size and np.array_equal(seen, free)


def test_fit_counts_unknown_cells_as_occupied_unless_told_otherwise():
    occupied = np.zeros((4, 6), bool)
    occupied[0, 0] = True
    unknown = np.zeros((4, 6), bool)
    unknown[2, 3:5] = True
    m = ros_map.RosMap(occupied=occupied, unknown=unknown, resolution=0.1, origin=(0.0, 0.0, 0.0))
    strict, lenient = ros_map.fit(m, 10, 0.1), ros_map.fit(m, 10, 0.1, unknown_is_occupied=False)
    np.testing.assert_array_equal(strict[:4, :6], occupied | unknown)
    np.testing.assert_array_equal(lenient[:4, :6], occupied)
    assert strict[4:].all() and strict[:, 6:].all() and lenient[4:].all() and lenient[:, 6:].all()
