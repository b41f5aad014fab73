"""Fixed evaluation scenarios (paper Sec. V: 5 / 15 / 20 obstacles, obstacle clusters, running obstacles).

A scenario is data: the numbers of one stage-table row (map kind and size, static obstacles, crowd
size and speeds, start-goal distance, clustering), how many fixed maps it has, and a seed. The seed
fixes the maps, their start and goal, and the list of per-episode crowd seeds, so every planner meets
exactly the same episodes. Add a scenario by adding an entry to `SCENARIOS`; the evaluator needs no
change. `map:<file.yaml>` in a scenario list evaluates on a ROS map_server map instead (`on_map`).

Every built-in scenario shares one static environment shape (`eval_env_config`), so switching scenarios
never recompiles a planner: only `EnvParams` (the stage table row and the level pool) changes. A ROS map
larger than that shape's 20 m square runs in a larger square (`map_cells`), compiled once more.

Interpretation (the paper does not give numbers): obstacles in the "N obstacles" scenarios are the
moving ones (the paper moves them with Pedsim), on a 20 m outdoor map with a few static obstacles;
"clusters" groups the static obstacles around centres (4 for the known ones, 4 others for the unknown
ones); "running" obstacles walk at 0.6-1.0 m/s.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from holonav_jax import env as env_lib
from holonav_jax.config import NUM_STAGES, OUTDOOR, EnvConfig, MapConfig, StageTable


@dataclasses.dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    dynamic: int  # moving obstacles
    dynamic_speed_min: float = 0.3  # m/s, as in training
    dynamic_speed_max: float = 0.6
    known_static: int = 6
    unknown_static: int = 4
    cluster_spread: float = 0.0  # m; > 0 groups the static obstacles
    map_kind: int = OUTDOOR
    size: int = 200  # cells (0.1 m): 20 m
    goal_distance_min: float = 12.0  # m, start-goal straight line
    goal_distance_max: float = 16.0
    num_maps: int = 1  # fixed maps (each with a fixed start and goal); episodes cycle through them
    seed: int = 0
    # A ROS map_server YAML file: every level lies on that map (its occupied and unknown cells, known to
    # the planner), each with its own start and goal; map_kind, size and the static counts are unused.
    map_file: str = ""

    def stage_table(self) -> StageTable:
        """The scenario as a stage table whose every column holds this scenario's row."""
        return StageTable(**{f.name: (getattr(self, f.name),) * NUM_STAGES for f in dataclasses.fields(StageTable)})


SCENARIOS: dict[str, Scenario] = {s.name: s for s in (
    Scenario("obs5", "5 moving obstacles", dynamic=5, seed=101),
    Scenario("obs15", "15 moving obstacles", dynamic=15, seed=102),
    Scenario("obs20", "20 moving obstacles", dynamic=20, seed=103),
    Scenario("clusters", "static obstacle clusters + 10 moving obstacles", dynamic=10, known_static=10,
             unknown_static=10, cluster_spread=0.8, seed=104),
    Scenario("running", "10 running obstacles (0.6-1.0 m/s)", dynamic=10, dynamic_speed_min=0.6,
             dynamic_speed_max=1.0, seed=105),
)}

# Static shape shared by every scenario: the largest crowd and pool any of them needs.
MAX_DYNAMIC = 20
MAX_MAPS = 4
MAP_PREFIX = "map:"  # in a scenario list, `map:<file.yaml>` is a scenario on that ROS map
# A ROS map larger than the shared square runs in a square grown in steps of MAP_SIZE_STEP cells (each
# size compiles every planner once more), up to MAX_MAP_CELLS: building its levels takes memory growing
# with the square's area (peak 2.1 GB at 600 cells, 4.9 GB at 1000: experiments/bench_map_pool.py), and
# a 100 m evaluation of agent 1 and DWA peaked at 5.5 GB.
MAP_SIZE_STEP = 100
MAX_MAP_CELLS = 1000


@dataclasses.dataclass(frozen=True)
class MapScenarioSettings:
    """The numbers of a scenario on a ROS map (`map:<file.yaml>`), the same for every such map."""

    dynamic: int = 5  # moving obstacles
    goal_distance_min: float = 3.0  # m, start-goal straight line
    goal_distance_max: float = 10.0


def on_map(path: str, settings: MapScenarioSettings = MapScenarioSettings()) -> Scenario:
    """The scenario of a ROS map_server map (named `map_<file stem>`): MAX_MAPS starts and goals on it."""
    if not Path(path).is_file():
        raise ValueError(f"scenarios: {MAP_PREFIX}{path}: no such map file")
    return Scenario(f"map_{Path(path).stem}", f"ROS map {path}, {settings.dynamic} moving obstacles",
                    dynamic=settings.dynamic, known_static=0, unknown_static=0,
                    goal_distance_min=settings.goal_distance_min, goal_distance_max=settings.goal_distance_max,
                    num_maps=MAX_MAPS, map_file=str(path))


def describe(name: str) -> str:
    """The description of a built-in scenario; other names (maps) describe themselves."""
    return SCENARIOS[name].description if name in SCENARIOS else name


def resolve(names: str, map_settings: MapScenarioSettings = MapScenarioSettings()) -> list[Scenario]:
    """Scenarios from a comma-separated list of names, `map:<file.yaml>` entries, or "all"; ValueError
    names an unknown one."""
    if names == "all":
        return list(SCENARIOS.values())
    out = []
    for name in (n.strip() for n in names.split(",") if n.strip()):
        if name.startswith(MAP_PREFIX):
            out.append(on_map(name[len(MAP_PREFIX):], map_settings))
            continue
        if name not in SCENARIOS:
            raise ValueError(f"scenarios: unknown scenario {name!r}; known: {', '.join(SCENARIOS)}, all, or "
                             f"{MAP_PREFIX}<map_server file.yaml>")
        out.append(SCENARIOS[name])
    if not out:
        raise ValueError("scenarios: empty list")
    return out


def eval_env_config(agent: int, episode_steps: int, base: EnvConfig | None = None,
                    map_size: int | None = None) -> EnvConfig:
    """The static environment a scenario runs in (for `agent`'s observation): the one every built-in
    scenario shares, or with a map of `map_size` cells a side (`map_cells(scenario)`, for a large ROS map)."""
    base = base or EnvConfig()
    crowd = dataclasses.replace(base.crowd, max_dynamic=max(base.crowd.max_dynamic, MAX_DYNAMIC))
    num_spawn = max(base.map.num_spawn_points, crowd.max_dynamic)
    shape = dataclasses.replace(base.map, num_spawn_points=num_spawn, size=map_size or base.map.size)
    # Routes grow with the map: a larger square keeps the base's plan points per cell of side (a level
    # whose route would not fit is refused, not cut; level_pool).
    points = max(base.plan.max_points, math.ceil(base.plan.max_points * shape.size / base.map.size))
    plan = dataclasses.replace(base.plan, max_points=points)
    return dataclasses.replace(base, agent=agent, stage=1, episode_steps=episode_steps, pool_size=MAX_MAPS,
                               crowd=crowd, map=shape, plan=plan).validate()


def check(scenario: Scenario) -> None:
    """ValueError naming the field of a scenario that does not fit the shared static shape."""
    if not 1 <= scenario.num_maps <= MAX_MAPS:
        raise ValueError(f"scenario {scenario.name}: num_maps must be in 1..{MAX_MAPS}, got {scenario.num_maps}")
    if not 0 <= scenario.dynamic <= MAX_DYNAMIC:
        raise ValueError(f"scenario {scenario.name}: dynamic must be in 0..{MAX_DYNAMIC}, got {scenario.dynamic}")
    if not 0 < scenario.goal_distance_min <= scenario.goal_distance_max:
        raise ValueError(f"scenario {scenario.name}: need 0 < goal_distance_min <= goal_distance_max, got "
                         f"{scenario.goal_distance_min}, {scenario.goal_distance_max}")


def _load_map(scenario: Scenario):
    from holonav_jax import ros_map

    try:
        return ros_map.load(scenario.map_file)
    except ValueError as err:  # MapFileError
        raise ValueError(f"scenarios: {MAP_PREFIX}{scenario.map_file}: {err}") from None


def map_cells(scenario: Scenario, base: MapConfig | None = None) -> int:
    """Cells a side of the square `scenario` runs in: `base.size` (default the shared evaluation shape's,
    200 cells of 0.1 m) for a built-in scenario or a map that fits it; for a larger ROS map the smallest
    multiple of MAP_SIZE_STEP cells that holds it resampled to `base.resolution`. ValueError, naming the
    file and its size in metres, for a map larger than MAX_MAP_CELLS cells."""
    base = base or EnvConfig().map
    return _square_cells(scenario, _load_map(scenario), base) if scenario.map_file else base.size


def _square_cells(scenario: Scenario, m, base: MapConfig) -> int:
    from holonav_jax import ros_map

    needed = max(ros_map.resampled_shape(m, base.resolution))
    if needed > MAX_MAP_CELLS:
        rows, cols = m.occupied.shape
        raise ValueError(f"scenarios: {MAP_PREFIX}{scenario.map_file}: the map is {cols * m.resolution:g} x "
                         f"{rows * m.resolution:g} m ({cols} x {rows} cells of {m.resolution} m), larger than the "
                         f"largest evaluation square, {MAX_MAP_CELLS * base.resolution:g} m ({MAX_MAP_CELLS} cells "
                         f"of {base.resolution} m; building it takes memory growing with its area): "
                         "crop it")
    return max(base.size, -(-needed // MAP_SIZE_STEP) * MAP_SIZE_STEP)


def extent(scenario: Scenario, resolution: float) -> tuple[float, float]:
    """(width, height) in m of the area a scenario's levels lie in: its square of `size` cells, or its
    ROS map resampled to cells of `resolution` m (the rest of the environment's square is occupied)."""
    from holonav_jax import ros_map

    if not scenario.map_file:
        return scenario.size * resolution, scenario.size * resolution
    rows, cols = ros_map.resampled_shape(_load_map(scenario), resolution)
    return cols * resolution, rows * resolution


def map_grid(scenario: Scenario, shape: MapConfig) -> np.ndarray:
    """bool[size, size]: the occupancy grid of a `map:<file>` scenario in an environment's map `shape`
    (`ros_map.fit`; `size` = `map_cells(scenario)`). ValueError names the file and what does not fit."""
    from holonav_jax import ros_map

    m = _load_map(scenario)
    cells = _square_cells(scenario, m, shape)
    if cells != shape.size:
        raise ValueError(f"scenarios: {MAP_PREFIX}{scenario.map_file} runs in a square of {cells} cells, not "
                         f"map.size = {shape.size}: build its environment with "
                         "eval_env_config(..., map_size=map_cells(scenario))")
    return ros_map.fit(m, shape.size, shape.resolution)


def build_params(env: env_lib.NavEnv, scenario: Scenario) -> env_lib.EnvParams:
    """EnvParams of `scenario` for `env` (built with `eval_env_config`): its fixed maps in the pool,
    evaluation mode on. The same scenario gives the same maps for every planner."""
    check(scenario)
    cfg = env.config
    table = env_lib.stage_table(dataclasses.replace(cfg, stages=scenario.stage_table()))
    key = jax.random.PRNGKey(scenario.seed)
    if scenario.map_file:
        params = env.params_on_map(map_grid(scenario, cfg.map), key=key, stage=1, stages=scenario.stage_table())
    else:
        numbers = env_lib.level_numbers(env.params_without_pool()._replace(stages=table))
        pool = env_lib.pool_builder(cfg)(key, numbers, jnp.int32(1))
        env_lib.check_pool(pool, scenario.name, cfg)
        params = env.params_with_pool(pool)
    return params._replace(stages=table, eval_mode=jnp.asarray(True))


def episode_levels(scenario: Scenario, episodes: int) -> jax.Array:
    """int32[E]: the fixed map of every episode (episodes cycle through the scenario's maps)."""
    return jnp.arange(episodes, dtype=jnp.int32) % scenario.num_maps


# Offsets a scenario's episode seeds from its map seed, so the two streams never share a key (a prime, no
# other meaning; changing it changes every evaluation episode).
EPISODE_SEED_OFFSET = 7919


def episode_keys(scenario: Scenario, episodes: int) -> jax.Array:
    """The shared per-episode seeds (crowd spawn and motion), the same for every planner."""
    base = jax.random.PRNGKey(scenario.seed + EPISODE_SEED_OFFSET)
    return jax.vmap(lambda e: jax.random.fold_in(base, e))(jnp.arange(episodes))
