"""Every setting of holonav_jax, as frozen dataclasses.

Two kinds of settings live here:

* **static** settings change an array shape or a loop length (map size and resolution, beam count,
  obstacle and crowd maxima, pool size, plan points) or what the compiled code is (the laser's range,
  which sizes its tables; the robot's clearance range, which sizes the clearance window). They are part
  of the hashable `EnvConfig` that is closed over by jitted code; changing one recompiles.
* **numbers** (the stage table, reward weights, robot limits and radius, the map generator's settings,
  the crowd's dynamics, episode length, plan distances) are copied into `EnvParams` (a pytree of arrays,
  see `env.py`) by `NavEnv.default_params` / `params_with_pool`; changing them does not recompile.
  `tests/test_train.py` lists every setting of the trainer in one of these classes.

Sources of the defaults are given next to each field: "paper" = Kästner et al., "arena" = the public
arena-rosnav code, "chosen" = our choice where both are silent.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Mapping

NUM_STAGES = 7

# Map kinds of the stage table.
OUTDOOR, INDOOR, MIXED = 0, 1, 2
MAP_KIND_NAMES = {OUTDOOR: "outdoor", INDOOR: "indoor", MIXED: "mixed"}


@dataclasses.dataclass(frozen=True)
class RobotConfig:
    radius: float = 0.3  # m, paper
    v_min: float = 0.0  # m/s, chosen (paper silent; the burger in arena has no reverse)
    v_max: float = 1.0  # m/s, chosen
    omega_max: float = 2.0  # rad/s, |omega| limit, chosen
    dt: float = 0.1  # s per step, arena (Flatland step_size)
    goal_radius: float = 0.3  # m, arena
    # m, static (the size of the exact clearance window around the robot): static obstacles' clearance is
    # exact up to here and reads this cap beyond. It must reach the radius, reward.safe_distance and, with
    # reward.gate_near_obstacles, safe_distance + gate_margin (0.695 m: set 0.7); a static setting of its
    # own so that changing those reward numbers never recompiles.
    clearance_range: float = 0.4


@dataclasses.dataclass(frozen=True)
class LaserConfig:
    num_beams: int = 360  # paper (static: observation shape)
    max_range: float = 3.5  # m, arena burger
    # Safety cap of the ray marcher's jumps. The marcher is exact and stops as soon as every beam is
    # resolved; on generated maps no beam needed more than 15 jumps (experiments/bench_env.py prints the
    # maximum). A beam still open at the cap would keep its proven lower bound (never seen).
    max_march_iters: int = 48


# The fewest jumps `laser.max_march_iters` may allow: generated maps need up to 15, and a beam stopped
# by the cap reads short, silently.
MIN_MARCH_ITERS = 16


@dataclasses.dataclass(frozen=True)
class MapConfig:
    resolution: float = 0.1  # m per cell, paper cell counts
    size: int = 200  # cells per side of the (square) array shared by every stage; static
    max_static: int = 32  # static obstacles per level (known + unknown), static shape
    obstacle_radius_min: float = 0.2  # m, arena
    obstacle_radius_max: float = 0.6  # m, arena
    box_fraction: float = 0.5  # share of static obstacles that are boxes (the rest are circles), chosen
    wall_thickness: float = 0.2  # m, indoor walls, chosen
    door_width: float = 1.0  # m, indoor doors, chosen (> 2 * robot radius with margin)
    max_walls: int = 3  # indoor: 1 to this many walls per direction (fewer if room_min says so), static
    wall_jitter: float = 0.2  # indoor walls sit at even spacing +- this fraction of it, chosen
    room_min: float = 3.0  # m, chosen: walls per direction are capped so that their even spacing is >= this
    mixed_room_fraction: float = 0.5  # share of a mixed map's side (in x) given to rooms, the rest open, chosen
    spawn_margin: float = 0.15  # m of extra clearance for the robot's start and the goal, chosen
    start_jitter: float = 0.45  # cells: the start is offset from its cell centre by up to this per axis
    num_spawn_points: int = 64  # free points per level where the crowd spawns and takes targets, static
    spawn_clearance: float = 0.5  # m, clearance of those points (> largest crowd radius), chosen
    max_generation_attempts: int = 16  # re-draws of a level whose start and goal cannot be joined
    # Obstacle clusters when a stage's cluster_spread > 0, static; known and unknown obstacles each get
    # their own centres (up to 2 x num_clusters groups on a map).
    num_clusters: int = 4
    cluster_margin: float = 0.2  # cluster centres are drawn in [margin, 1 - margin] x the map side


@dataclasses.dataclass(frozen=True)
class CrowdConfig:
    max_dynamic: int = 16  # dynamic obstacles, static shape; arena2d's stage 7 has 16
    radius_min: float = 0.2  # m, arena
    radius_max: float = 0.4  # m, arena
    relaxation_time: float = 0.5  # s, social-force tau (drive to the desired velocity), pedsim-like
    agent_strength: float = 2.0  # m/s^2, repulsion between agents, chosen
    agent_range: float = 0.3  # m, decay length of the agent repulsion, chosen
    wall_strength: float = 3.0  # m/s^2, repulsion from static obstacles, chosen
    wall_range: float = 0.2  # m, decay length of the wall repulsion, chosen
    target_tolerance: float = 0.3  # m: a target this close counts as reached and a new one is drawn
    stuck_steps: int = 100  # steps without reaching the target before a new target is drawn, chosen
    robot_clearance: float = 1.0  # m, no crowd member spawns closer than this to the robot's start


@dataclasses.dataclass(frozen=True)
class PlanConfig:
    """The global planner and what the agent is given of its plan (paper Table I)."""

    max_points: int = 600  # plan points (one per cell) kept per level, static; a 20 m map needs < 500
    num_waypoints: int = 50  # paper
    waypoint_spacing: int = 5  # every 5th plan point, paper
    subgoal_lookahead: float = 2.0  # m along the plan, DESIGN (arena-rosnav uses 2.3)
    search_window: int = 64  # plan points searched for the closest one each step, static
    search_behind: int = 16  # of which this many lie before the previous closest point
    replan_distance: float = 1.0  # m from the plan beyond which it is re-traced from the robot (issue 3)
    replan_cells_per_step: int = 24  # cells a re-plan traces per step, static; > subgoal_lookahead / resolution + 1.5


@dataclasses.dataclass(frozen=True)
class RewardConfig:
    """Paper Eq. 1-8 (DESIGN.md); every term is logged separately."""

    goal: float = 45.0  # paper r_s
    collision: float = -50.0  # paper r_c
    approach_closer: float = 0.8  # paper: factor of delta-d when the robot got closer
    approach_farther: float = 0.6  # paper: factor when it got farther
    safe_distance: float = 0.345  # m from the robot centre, paper D_s
    safe_distance_penalty: float = -1.25  # paper r_d
    time_cost: float = 0.0  # per step; paper names r_tc but never defines it: an assumption, default 0
    follow_plan: float = 0.1  # paper: + follow_plan * v while within follow_plan_distance of the plan
    follow_plan_distance: float = 0.5  # m, paper
    # Deviation from the paper, on by default: weight the follow-plan term's v by the cosine between the
    # heading and the plan's direction at the closest plan point (over follow_plan_heading_points points).
    # With the paper's plain v, driving back and forth along the plan (or circling on it) earns as much
    # as driving to the goal: 12 M-step runs with it spent > 90 % of stage-2 episodes that way (README).
    follow_plan_heading: bool = True
    follow_plan_heading_points: int = 5  # plan points (one cell apart, diagonally too) ahead of the closest one
    approach_plan: float = 0.2  # paper: + approach_plan * (decrease of the distance to the plan)
    # Option, off by default (the paper measures the goal distance in a straight line): measure the
    # approach term's distance along the global planner's cost-to-go field on the known map instead, so
    # that driving into a dead end that is closer to the goal in a straight line pays nothing.
    approach_geodesic: bool = False
    abrupt_turn: float = 1e-3  # paper: - abrupt_turn * |omega_t - omega_{t-1}|^4 (1/1000)
    # arena-rosnav applies its distance-to-plan and smoothness terms (approach_plan, abrupt_turn here; not
    # follow_plan) only while the nearest obstacle is farther than safe_distance + gate_margin; off by
    # default (the paper does not say).
    gate_near_obstacles: bool = False
    gate_margin: float = 0.35  # m, arena-rosnav


@dataclasses.dataclass(frozen=True)
class StageTable:
    """One column per curriculum stage (paper: 7 stages), in the order of arena2d's 7-stage file. Map kinds
    and sizes are the paper's; which obstacle kinds a stage has follows the paper's stage descriptions
    (DESIGN.md); the counts are chosen, of the order of arena2d's (static / dynamic 0/0, 10/0, 20/0,
    0/10, 10/10, 13/13, 16/16): stage 4 has static obstacles only, as the paper describes it, and the
    outdoor stages 5 and 7 have more static obstacles (20, 24) to fill their 20 m maps."""

    map_kind: tuple[int, ...] = (OUTDOOR, MIXED, OUTDOOR, INDOOR, OUTDOOR, INDOOR, OUTDOOR)
    size: tuple[int, ...] = (100, 150, 200, 200, 200, 200, 200)  # cells per side, paper
    known_static: tuple[int, ...] = (0, 10, 10, 6, 10, 6, 8)  # chosen (see above)
    unknown_static: tuple[int, ...] = (0, 0, 10, 6, 10, 7, 16)  # chosen
    dynamic: tuple[int, ...] = (0, 0, 0, 0, 10, 13, 16)  # chosen
    dynamic_speed_min: tuple[float, ...] = (0.3,) * NUM_STAGES  # m/s, DESIGN (training)
    dynamic_speed_max: tuple[float, ...] = (0.6,) * NUM_STAGES  # m/s, DESIGN (training)
    goal_distance_min: tuple[float, ...] = (2.0, 3.0, 4.0, 4.0, 4.0, 4.0, 4.0)  # m straight line, chosen
    goal_distance_max: tuple[float, ...] = (7.0, 11.0, 15.0, 15.0, 15.0, 15.0, 15.0)  # m, chosen
    cluster_spread: tuple[float, ...] = (0.0,) * NUM_STAGES  # m; > 0 groups static obstacles (evaluation scenarios)


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    agent: int = 2  # paper Table I: which planner outputs the agent observes (observations.LAYOUTS)
    stage: int = 1  # 1..7, the stage the level pool is built for
    episode_steps: int = 500  # steps until truncation, chosen for 20 m maps
    pool_size: int = 64  # levels in the pool, static
    pool_seed: int = 0  # seed of the level pool built by `make`
    robot: RobotConfig = RobotConfig()
    laser: LaserConfig = LaserConfig()
    map: MapConfig = MapConfig()
    crowd: CrowdConfig = CrowdConfig()
    plan: PlanConfig = PlanConfig()
    reward: RewardConfig = RewardConfig()
    stages: StageTable = StageTable()

    # ----------------------------------------------------------------------------------------- derived
    @property
    def window_cells(self) -> int:
        """Half-width (cells) of the exact local collision / clearance window around the robot: the static
        clearance is exact up to `(window_cells - 1) * resolution` = `robot.clearance_range` metres (rounded
        up to whole cells) and capped there."""
        return self.clearance_window(self.robot.clearance_range)

    def clearance_window(self, reach: float) -> int:
        """Half-width (cells) of a window in which the static clearance is exact up to `reach` m (rounded up
        to whole cells)."""
        # The tolerance keeps 0.4 / 0.1 = 4.000000000000001 at 4 cells.
        return int(math.ceil(reach / self.map.resolution - 1e-6)) + 1

    @property
    def run_cap(self) -> int:
        """Largest free-run length the laser tables store (longer runs are capped: still exact)."""
        return min(31, int(math.ceil(self.laser.max_range / self.map.resolution)) + 2)

    def validate(self) -> "EnvConfig":
        """Raise ValueError naming the first setting that cannot work; return self otherwise."""
        _validate(self)
        return self

    def replace(self, **overrides: Any) -> "EnvConfig":
        """A copy with `overrides` applied: keys are dotted paths (`laser.num_beams`) or, where only one
        section has that field, its short name (`num_beams`)."""
        return apply_overrides(self, overrides)


SECTIONS = ("robot", "laser", "map", "crowd", "plan", "reward", "stages")


_AMBIGUOUS = ("ambiguous", "")


def _leaf_index(cfg: EnvConfig) -> dict[str, tuple[str | None, str]]:
    """Setting name -> (section, field). Short names shared by two sections map to _AMBIGUOUS."""
    index: dict[str, tuple[str | None, str]] = {}
    for f in dataclasses.fields(cfg):
        if f.name in SECTIONS:
            for g in dataclasses.fields(getattr(cfg, f.name)):
                index[f"{f.name}.{g.name}"] = (f.name, g.name)
                index[g.name] = _AMBIGUOUS if g.name in index else (f.name, g.name)
        else:
            index[f.name] = (None, f.name)
    return index


def apply_overrides(cfg: EnvConfig, overrides: Mapping[str, Any]) -> EnvConfig:
    index = _leaf_index(cfg)
    top: dict[str, Any] = {}
    per_section: dict[str, dict[str, Any]] = {}
    for key, value in overrides.items():
        if key not in index:
            known = sorted(k for k in index if '.' in k or index[k][0] is None)
            raise ValueError(f"unknown setting {key!r}; known settings: {known}")
        if index[key] == _AMBIGUOUS:
            sections = [k for k in index if k.endswith("." + key)]
            raise ValueError(f"setting {key!r} is ambiguous: write one of {sections}")
        section, name = index[key]
        if section is None:
            top[name] = value
        else:
            per_section.setdefault(section, {})[name] = value
    for section, values in per_section.items():
        top[section] = dataclasses.replace(getattr(cfg, section), **values)
    return dataclasses.replace(cfg, **top)


def _fail(setting: str, message: str) -> None:
    raise ValueError(f"{setting}: {message}")


def check_finite(node: Any, prefix: str = "") -> None:
    """Raise ValueError naming the first float setting of the dataclass `node` (its sections included, each
    entry of a tuple too) that is nan or +-inf. Run before the range checks: a comparison with nan is
    always false, so `x < 0`-style checks let nan through."""
    for f in dataclasses.fields(node):
        value, name = getattr(node, f.name), prefix + f.name
        if dataclasses.is_dataclass(value):
            check_finite(value, name + ".")
            continue
        entries = enumerate(value) if isinstance(value, tuple) else [(None, value)]
        for i, v in entries:
            if isinstance(v, float) and not math.isfinite(v):
                _fail(name if i is None else f"{name}[{i}]", f"must be a finite number, got {v}")


def _validate(cfg: EnvConfig) -> None:
    r, las, m, cr, st, pl = cfg.robot, cfg.laser, cfg.map, cfg.crowd, cfg.stages, cfg.plan
    check_finite(cfg)
    if not 1 <= cfg.agent <= 6:
        _fail("agent", f"must be in 1..6 (paper Table I), got {cfg.agent}")
    if pl.max_points < 2:
        _fail("plan.max_points", f"must be >= 2, got {pl.max_points}")
    if pl.num_waypoints < 1:
        _fail("plan.num_waypoints", f"must be >= 1, got {pl.num_waypoints}")
    if pl.waypoint_spacing < 1:
        _fail("plan.waypoint_spacing", f"must be >= 1, got {pl.waypoint_spacing}")
    if (pl.num_waypoints - 1) * pl.waypoint_spacing >= pl.max_points:
        _fail("plan.num_waypoints", f"{pl.num_waypoints} waypoints every {pl.waypoint_spacing} points do not fit "
              f"plan.max_points ({pl.max_points})")
    if not 1 <= pl.search_window <= pl.max_points:
        _fail("plan.search_window", f"must be in 1..plan.max_points ({pl.max_points}), got {pl.search_window}")
    if not 0 <= pl.search_behind < pl.search_window:
        _fail("plan.search_behind", f"must be in 0..plan.search_window - 1, got {pl.search_behind}")
    # The closest plan point is searched among the points up to search_window - search_behind ahead of the
    # last one (one per cell): a robot passing more in one step would re-plan for nothing.
    ahead = pl.search_window - pl.search_behind
    if m.resolution > 0 and r.v_max * r.dt / m.resolution + 1 >= ahead:
        _fail("plan.search_window", f"robot.v_max x robot.dt ({r.v_max * r.dt:g} m) passes more plan points per step "
              f"than the search looks ahead (plan.search_window - plan.search_behind = {ahead})")
    if pl.subgoal_lookahead < 0:
        _fail("plan.subgoal_lookahead", f"must be >= 0, got {pl.subgoal_lookahead}")
    if not pl.replan_distance > 0:
        _fail("plan.replan_distance", f"must be > 0 m, got {pl.replan_distance}")
    if not 1 <= pl.replan_cells_per_step <= pl.max_points:
        _fail("plan.replan_cells_per_step", f"must be in 1..plan.max_points ({pl.max_points}), "
              f"got {pl.replan_cells_per_step}")
    traced = (pl.replan_cells_per_step - 1) * m.resolution  # m spanned by one re-plan step's points, at least
    if traced < pl.subgoal_lookahead + m.resolution / 2:
        # Otherwise the first step of a re-plan has no plan point as far ahead as the subgoal (whose search
        # then falls back to the goal); half a cell of margin, so that float rounding cannot decide it.
        _fail("plan.subgoal_lookahead", f"{pl.subgoal_lookahead} m is more than one re-plan step traces, less "
              f"half a cell ((plan.replan_cells_per_step - 1) x map.resolution = {traced:.2f} m)")
    w = cfg.reward
    for name in ("safe_distance", "follow_plan_distance", "gate_margin", "time_cost", "abrupt_turn"):
        if not getattr(w, name) >= 0:
            _fail(f"reward.{name}", f"must be >= 0, got {getattr(w, name)}")
    if not r.clearance_range > 0:
        _fail("robot.clearance_range", f"must be > 0 m, got {r.clearance_range}")
    if 2 * cfg.window_cells + 1 > m.size:
        _fail("robot.clearance_range", f"{r.clearance_range} m needs a window of {2 * cfg.window_cells + 1} "
              f"cells a side, more than map.size ({m.size} cells)")
    reach = f"robot.clearance_range ({r.clearance_range} m, static: how far the clearance is exact); raise it"
    if not r.radius <= r.clearance_range:
        _fail("robot.radius", f"{r.radius} m exceeds {reach}")
    if not w.safe_distance <= r.clearance_range:
        _fail("reward.safe_distance", f"{w.safe_distance} m exceeds {reach}")
    if w.gate_near_obstacles and not w.safe_distance + w.gate_margin < r.clearance_range:
        # The gate passes only beyond safe_distance + gate_margin, which a clearance capped there never is.
        _fail("reward.gate_near_obstacles", f"the gate's safe_distance + gate_margin "
              f"({w.safe_distance + w.gate_margin:.3f} m) must be below {reach}")
    if not 0 <= w.follow_plan_heading_points < pl.max_points:
        _fail("reward.follow_plan_heading_points", f"must be in 0..plan.max_points - 1, got "
              f"{w.follow_plan_heading_points}")
    for name in ("relaxation_time", "agent_range", "wall_range", "target_tolerance"):
        if not getattr(cr, name) > 0:
            _fail(f"crowd.{name}", f"must be > 0, got {getattr(cr, name)}")  # a divisor or a distance
    for name in ("agent_strength", "wall_strength", "robot_clearance"):
        if not getattr(cr, name) >= 0:
            _fail(f"crowd.{name}", f"must be >= 0, got {getattr(cr, name)}")
    if cr.stuck_steps < 1:
        _fail("crowd.stuck_steps", f"must be >= 1, got {cr.stuck_steps}")
    if not 1 <= cfg.stage <= NUM_STAGES:
        _fail("stage", f"must be in 1..{NUM_STAGES}, got {cfg.stage}")
    if cfg.episode_steps < 1:
        _fail("episode_steps", f"must be >= 1, got {cfg.episode_steps}")
    if cfg.pool_size < 1:
        _fail("pool_size", f"must be >= 1, got {cfg.pool_size}")
    for name in ("radius", "dt", "goal_radius", "v_max", "omega_max"):
        if not getattr(r, name) > 0:
            _fail(f"robot.{name}", f"must be > 0, got {getattr(r, name)}")
    if r.v_min > r.v_max:
        _fail("robot.v_min", f"must be <= robot.v_max ({r.v_max}), got {r.v_min}")
    # Collisions are checked where each step ends: a longer step than the radius could carry the robot
    # through a thin obstacle, or a pedestrian, unseen.
    for name, speed in (("v_max", r.v_max), ("v_min", -r.v_min)):
        if speed * r.dt > r.radius:
            _fail(f"robot.{name}", f"{abs(speed) * r.dt:g} m a step (|{name}| x robot.dt) exceeds robot.radius "
                  f"({r.radius} m): collisions are checked where a step ends, so the robot could pass through "
                  "thin obstacles")
    if las.num_beams < 1:
        _fail("laser.num_beams", f"must be >= 1, got {las.num_beams}")
    if not las.max_range > r.radius:
        _fail("laser.max_range", f"must exceed robot.radius ({r.radius} m; nearer is already a collision), got "
              f"{las.max_range}")
    if las.max_march_iters < MIN_MARCH_ITERS:
        _fail("laser.max_march_iters", f"must be >= {MIN_MARCH_ITERS} (generated maps need up to 15 jumps; a beam "
              f"the cap stops reads short), got {las.max_march_iters}")
    if not m.resolution > 0:
        _fail("map.resolution", f"must be > 0, got {m.resolution}")
    if not 8 <= m.size <= 4096:
        _fail("map.size", f"must be in 8..4096 cells, got {m.size}")
    # The env reads its pool's ray table through one flat int32 index (4 entries per cell per level).
    if cfg.pool_size * m.size**2 * 4 >= 2**31:
        _fail("pool_size", f"pool_size x map.size^2 x 4 must stay below 2^31 (the pool's flat int32 index), got "
              f"{cfg.pool_size} x {m.size}^2 x 4; lower pool_size or map.size")
    for name in ("wall_jitter", "start_jitter", "cluster_margin"):
        if not 0 <= getattr(m, name) < 0.5:
            _fail(f"map.{name}", f"must be in [0, 0.5), got {getattr(m, name)}")
    for name in ("max_walls", "num_clusters", "max_generation_attempts"):
        if getattr(m, name) < 1:
            _fail(f"map.{name}", f"must be >= 1, got {getattr(m, name)}")
    if not 0 <= m.box_fraction <= 1:
        _fail("map.box_fraction", f"must be in [0, 1], got {m.box_fraction}")
    for name in ("wall_thickness", "room_min"):
        if not getattr(m, name) > 0:
            _fail(f"map.{name}", f"must be > 0 m, got {getattr(m, name)}")
    if any(spread < 0 for spread in st.cluster_spread):
        _fail("stages.cluster_spread", f"every entry must be >= 0 m, got {list(st.cluster_spread)}")
    if not 0 < m.mixed_room_fraction <= 1:
        _fail("map.mixed_room_fraction", f"must be in (0, 1], got {m.mixed_room_fraction}")
    if not 0 < m.obstacle_radius_min <= m.obstacle_radius_max:
        _fail("map.obstacle_radius_min", "need 0 < obstacle_radius_min <= obstacle_radius_max, got "
              f"{m.obstacle_radius_min}, {m.obstacle_radius_max}")
    if not 0 < cr.radius_min <= cr.radius_max:
        _fail("crowd.radius_min", f"need 0 < radius_min <= radius_max, got {cr.radius_min}, {cr.radius_max}")
    if not cr.robot_clearance >= r.radius + cr.radius_max:
        # Spawn points are drawn this far from the robot's start: any nearer, a member can spawn on the robot.
        _fail("crowd.robot_clearance", f"must be >= robot.radius + crowd.radius_max ({r.radius + cr.radius_max:g} m), "
              f"got {cr.robot_clearance}")
    crowd_margin = m.resolution * math.sqrt(0.5)  # the crowd's clearance is a cell centre's, less half a diagonal
    if not m.spawn_clearance - crowd_margin > cr.radius_max:
        # Otherwise the largest members would read themselves blocked at their spawn points and never move.
        _fail("map.spawn_clearance", f"must exceed crowd.radius_max ({cr.radius_max}) + half a cell diagonal "
              f"({crowd_margin:.3f} m), got {m.spawn_clearance}")
    start_offset = m.start_jitter * m.resolution * math.sqrt(2.0)  # the largest sub-cell offset of a start
    if not m.spawn_margin >= start_offset:
        # Start cells are chosen with spawn_margin of clearance beyond the robot's radius at their centre.
        _fail("map.spawn_margin", f"must be >= the start's largest offset from its cell centre, map.start_jitter "
              f"x map.resolution x sqrt 2 = {start_offset:.3f} m, or a start may touch an obstacle; got "
              f"{m.spawn_margin}")
    if cr.max_dynamic > m.num_spawn_points:
        _fail("crowd.max_dynamic", f"{cr.max_dynamic} exceeds map.num_spawn_points ({m.num_spawn_points})")
    if m.door_width <= 2 * r.radius + 2 * m.resolution:
        _fail("map.door_width",
              f"must exceed the robot's diameter plus two cells ({2 * r.radius + 2 * m.resolution:.2f} m)")
    columns = [f.name for f in dataclasses.fields(st)]
    for name in columns:
        if len(getattr(st, name)) != NUM_STAGES:
            _fail(f"stages.{name}", f"needs {NUM_STAGES} entries (one per stage), got {len(getattr(st, name))}")
    for i in range(NUM_STAGES):
        s = i + 1
        if st.map_kind[i] not in MAP_KIND_NAMES:
            _fail(f"stages.map_kind[{s}]", f"must be one of {MAP_KIND_NAMES}, got {st.map_kind[i]}")
        if not 0 < st.size[i] <= m.size:
            _fail(f"stages.size[{s}]", f"must be in 1..map.size ({m.size}), got {st.size[i]}")
        side = st.size[i] * m.resolution
        if side < 2 * (r.radius + m.spawn_margin) + st.goal_distance_min[i] + 2 * m.resolution:
            _fail(f"stages.size[{s}]", f"map of {side:.1f} m is too small for the robot and a goal at "
                  f"{st.goal_distance_min[i]} m")
        if min(st.known_static[i], st.unknown_static[i], st.dynamic[i]) < 0:
            _fail(f"stages (stage {s})", "obstacle counts must be >= 0")
        if st.known_static[i] + st.unknown_static[i] > m.max_static:
            _fail(f"stages.known_static/unknown_static[{s}]", f"{st.known_static[i] + st.unknown_static[i]} "
                  f"static obstacles exceed map.max_static ({m.max_static})")
        if st.dynamic[i] > cr.max_dynamic:
            _fail(f"stages.dynamic[{s}]", f"{st.dynamic[i]} exceeds crowd.max_dynamic ({cr.max_dynamic})")
        if not 0 <= st.dynamic_speed_min[i] <= st.dynamic_speed_max[i]:
            _fail(f"stages.dynamic_speed_min[{s}]", "need 0 <= dynamic_speed_min <= dynamic_speed_max")
        if st.dynamic_speed_max[i] * r.dt > r.radius:  # as the robot's own step: no passing through unseen
            _fail(f"stages.dynamic_speed_max[{s}]", f"{st.dynamic_speed_max[i] * r.dt:g} m a step (x robot.dt) "
                  f"exceeds robot.radius ({r.radius} m): a pedestrian could pass through the robot unseen")
        if not 0 < st.goal_distance_min[i] <= st.goal_distance_max[i]:
            _fail(f"stages.goal_distance_min[{s}]", "need 0 < goal_distance_min <= goal_distance_max")
