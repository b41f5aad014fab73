"""`python -m holonav_jax.evaluate planners=runs/agent1_seed0,runs/agent2_seed0,dwa,mppi,teb scenarios=all episodes=150`

Runs every planner on every scenario (`scenarios.py`) for the same episodes (same maps, starts, goals and
crowd seeds), vmapped over episodes inside one jitted `lax.scan` per planner and scenario, in evaluation
mode (a collision stops the robot instead of ending the episode; contact events are counted on their
rising edge; an episode ends at the goal or the time limit). Success = goal reached within the time
limit with at most `max_collisions` collisions.

Writes into `out` (default `eval_results/`): `results.csv` (planner, scenario, metric, mean, 95 %
interval, episodes), `episodes.csv` (every metric of every episode), `results.md` (one table per
scenario, like the paper's), `eval_config.yaml` (the settings, which `experiments/merge_eval.py` and
`paired_eval.py` compare), `bars_<metric>.png`, and `trajectories_<scenario>.png` (the first episode of
every planner on the scenario's first map: robot poses with time stamps, obstacle tracks with start and
end times). `min_clearance` is measured from the robot's centre (its radius, `env.robot.radius`, is 0.3 m
by default: below that is contact; negative where a pedestrian's disc covers the centre).

Every planner runs with the evaluation's robot, laser and plan settings (`env.robot.*`, `env.laser.*`,
`env.plan.*`, keys as in training; the defaults unless given): a run is evaluated only with the ones it
was trained with (otherwise exit 2, naming each differing key and the value to pass).

An `out` that holds an earlier evaluation's results is refused (exit 2, nothing runs) unless
`overwrite=true`. Everything is written to a hidden folder inside `out` first and moved into place when
the evaluation has finished: one that fails or is stopped leaves `out` as it was, and one that replaces an
earlier evaluation (`overwrite=true`) leaves no file of it behind (not even the figure of a scenario it
did not run again).

Scenarios: the built-in ones (`scenarios.SCENARIOS`, or `all`) and `map:<file.yaml>`, a ROS map_server
map (resampled to 0.1 m cells, at most 100 m a side; one larger than 20 m runs in a larger square, for
which every planner compiles once more) with `map_dynamic` pedestrians and start-goal pairs
`map_goal_distance_min`..`map_goal_distance_max` m apart, named `map_<file stem>` in the results.

Planners: a run folder of `python -m holonav_jax.train` (its latest checkpoint, acting with the mean
action; `runs/x/checkpoints/<update>` one of its kept checkpoints, labelled with the update;
`runs/x@S` picks seed S of a `num_seeds` run, default its first seed), `dwa` (ROS DWA
semantics, arena-rosnav weights; `dwa_ros` with the ROS defaults),
`mppi` ("MPPI (MPC)") and `teb` ("TEB-like (JAX)"; `teb_1trial` with one trial per LM iteration, as
before 2026-12-21). Bad input (an unknown planner or scenario, a folder
that is not a run) exits with status 2 and names it before anything heavy runs.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import functools
import inspect
import json
import math
import re
import shutil
import sys
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from holonav_jax import cli, run_folder
from holonav_jax import scenarios as scenarios_lib
from holonav_jax.cli import UsageError
from holonav_jax.config import EnvConfig, LaserConfig, PlanConfig, RobotConfig, check_finite

METRICS = ("success", "collisions", "timeout", "path_length", "time_to_goal", "spl", "mean_abs_jerk",
           "mean_curvature", "min_clearance")
RATES = ("success", "timeout")
UNITS = {"path_length": "m", "time_to_goal": "s", "mean_abs_jerk": "m/s³", "mean_curvature": "1/m",
         "min_clearance": "m"}
# The values each metric can take; its interval is clipped to them. Clearance goes negative inside a
# pedestrian (it is measured from the robot's centre to the circle's edge).
RANGES = {"success": (0.0, 1.0), "collisions": (0.0, math.inf), "timeout": (0.0, 1.0),
          "path_length": (0.0, math.inf), "time_to_goal": (0.0, math.inf), "spl": (0.0, 1.0),
          "mean_abs_jerk": (0.0, math.inf), "mean_curvature": (0.0, math.inf),
          "min_clearance": (-math.inf, math.inf)}
LEGEND = ("Means over episodes with 95 % intervals: rates with the Wilson interval [low, high]; other metrics "
          "mean ± half Student's t interval (n - 1 degrees of freedom), or [low, high] where that interval was "
          "clipped to the "
          "metric's range. Time to goal counts successful episodes only.")
# m, default `clearance_reach`: the environment's step measures static clearance only up to
# robot.clearance_range (0.4 m, all its rewards need), which most episodes' minimum clearance exceeds.
CLEARANCE_REACH = 5.0
# The settings an evaluation writes to `eval_config.yaml` (COMPARABLE_SETTINGS, below the config).
SETTINGS_FILE = "eval_config.yaml"
# What `eval_config.yaml` records besides: {scenario: sha256 of its map's YAML and image}, for the
# map:<file> scenarios (since 2026-12-18): two files of the same name are not the same map.
MAP_HASHES = "map_sha256"
# The environment sections a trained policy's observation and actions depend on (EvalConfig.env).
POLICY_SECTIONS = ("robot", "laser", "plan")
# The files an evaluation writes whose presence in `out` means earlier results (refused unless overwrite).
RESULT_FILES = ("results.csv", "episodes.csv", "results.md", SETTINGS_FILE)
# The figures written beside them, removed with them when `overwrite=true` replaces an evaluation.
FIGURE_PATTERNS = ("bars_*.png", "trajectories_*.png")
# The hidden folder inside `out` an evaluation writes to until it has finished.
STAGING_PREFIX = ".evaluate-"
# robot.STRAIGHT_TURN_RAD (rad per step), recorded since 2026-12-17 (experiments/eval_straight_threshold.py
# changes it); folders written before it was recorded all ran on the step fixed that day, with this value.
STRAIGHT_TURN_RAD_UNRECORDED = 1e-3
# eval_config.yaml: {label: config} of the classic planners that ran (recorded since 2026-12-25; the
# TEB-like planner retries rejected LM steps since 2026-12-21, one trial before), beside `code_commit`.
CLASSIC_SETTINGS = "classic_planners"


def _classic(module: str, preset: str | None = None) -> Callable[[Any], tuple]:
    """env -> (prepare, init, act) of `holonav_jax.baselines.<module>` (imported when first made); its
    `settings()` is the planner's config as a dict (recorded in eval_config.yaml: a label such as
    "TEB-like (JAX)" does not say which version of the planner ran)."""
    import importlib

    def config():
        planner = importlib.import_module(f"holonav_jax.baselines.{module}")
        return planner.PRESETS[preset] if preset else inspect.signature(planner.make).parameters["cfg"].default

    def make(env):
        return importlib.import_module(f"holonav_jax.baselines.{module}").make(env, config())

    make.settings = lambda: json.loads(json.dumps(dataclasses.asdict(config())))  # tuples as lists, for YAML
    return make


# The classic planners by name: (label in tables and figures, maker). A new planner is one entry here.
CLASSIC_PLANNERS = {"dwa": ("DWA", _classic("dwa", "arena")), "dwa_ros": ("DWA (ROS defaults)", _classic("dwa", "ros")),
                    "mppi": ("MPPI (MPC)", _classic("mppi")), "teb": ("TEB-like (JAX)", _classic("teb")),
                    "teb_1trial": ("TEB-like, 1 LM trial", _classic("teb", "single_trial"))}
CLASSIC = tuple(CLASSIC_PLANNERS)
LABELS = {name: label for name, (label, _) in CLASSIC_PLANNERS.items()}


@dataclasses.dataclass(frozen=True)
class PolicySettings:
    """The environment settings every planner of an evaluation runs with, and a trained policy's
    observation and actions depend on (its run's `env.robot`, `env.laser` and `env.plan`, which must match).
    The rest of the environment (maps, crowd, levels) is the scenarios'."""

    robot: RobotConfig = RobotConfig()
    laser: LaserConfig = LaserConfig()
    plan: PlanConfig = PlanConfig()

    def env_config(self) -> EnvConfig:
        """The default environment with these sections (the base of `scenarios.eval_env_config`)."""
        return dataclasses.replace(EnvConfig(), **{s: getattr(self, s) for s in POLICY_SECTIONS})


def policy_setting_keys() -> tuple[str, ...]:
    """`env.robot.radius`, ...: the dotted key of every field of PolicySettings."""
    return tuple(f"env.{section}.{f.name}" for section in POLICY_SECTIONS
                 for f in dataclasses.fields(getattr(PolicySettings(), section)))


# The settings with which results may be merged (experiments/merge_eval.py) or paired only when they
# match: they change the episodes or a metric. The robot, laser and plan settings are compared key by key
# (`env.robot.radius`, ...); folders written before they were recorded (2026-12-21) ran on the defaults.
COMPARABLE_SETTINGS = ("max_steps", "max_collisions", "clearance_reach", "map_dynamic", "map_goal_distance_min",
                       "map_goal_distance_max", "straight_turn_rad", *policy_setting_keys())
# ... of which these shape only the episodes of ROS map scenarios: compared between evaluations that ran one
MAP_SCENARIO_SETTINGS = ("map_dynamic", "map_goal_distance_min", "map_goal_distance_max")


@dataclasses.dataclass(frozen=True)
class EvalConfig:
    planners: str = "dwa,mppi,teb"  # comma-separated: run folders and/or dwa, dwa_ros, mppi, teb, teb_1trial
    scenarios: str = "all"  # comma-separated names (scenarios.SCENARIOS), map:<ROS map .yaml> entries, or all
    map_dynamic: int = 5  # moving obstacles of a map:<file> scenario
    map_goal_distance_min: float = 3.0  # m, start-goal straight line on a map:<file> scenario
    map_goal_distance_max: float = 10.0
    episodes: int = 150  # per planner and scenario (paper)
    max_steps: int = 600  # time limit in steps of env.robot.dt (0.1 s: 60 s)
    max_collisions: int = 0  # a successful episode has at most this many collisions
    # m: static obstacles' clearance is exact up to this far (farther reads as this); it sizes the window
    # of cells searched at every step: from robot.clearance_range (0.4 m) to 9.8 m (the 20 m map)
    clearance_reach: float = CLEARANCE_REACH
    out: str = "eval_results"
    overwrite: bool = False  # replace the results of an earlier evaluation in `out` (refused by default)
    progress: str = "auto"  # auto, bar or log
    # robot, laser and plan settings of every planner (env.robot.radius=0.25 ...): a run's must match
    env: PolicySettings = PolicySettings()


class Policy(NamedTuple):
    """A planner as the evaluator drives it; `act` works on one environment (the evaluator vmaps it)."""

    name: str
    agent: int  # observation layout it needs (classic planners read only the scan part)
    prepare: Callable  # (env, params) -> context, once per scenario
    init: Callable  # batch -> per-episode state (leading axis = batch)
    act: Callable  # (context, state, obs, env_state, env_params) -> (action (v, omega), state)


# ------------------------------------------------------------------------------------------ planners
_CLASSIC_CACHE: dict = {}
_ENV_CACHE: dict = {}


def env_for(agent: int, max_steps: int, map_size: int | None = None, settings: PolicySettings | None = None):
    """The evaluation environment for `agent`'s observation, on the shared map shape or (`map_size`
    cells a side, `scenarios.map_cells`) a large ROS map's, with the robot, laser and plan of `settings`
    (default: the defaults); one per configuration, cached."""
    from holonav_jax.env import NavEnv

    base = (settings or PolicySettings()).env_config()
    cfg = scenarios_lib.eval_env_config(agent, max_steps, base=base, map_size=map_size)
    if cfg not in _ENV_CACHE:
        _ENV_CACHE[cfg] = NavEnv(cfg)
    return _ENV_CACHE[cfg]


def split_run_seed(name: str) -> tuple[Path, int | None]:
    """`runs/x@3` -> (runs/x, 3); `runs/x` -> (runs/x, None): the run's first seed. A folder that exists
    is a folder, even with an @ in its path."""
    folder, at, seed = name.rpartition("@")
    if not at or Path(name).is_dir():
        return Path(name), None
    try:
        return Path(folder), int(seed)
    except ValueError:
        raise UsageError(f"planners: {name!r}: the part after @ must be a seed number") from None


def split_run(name: str) -> tuple[Path, int | None, int | None]:
    """`runs/x[/checkpoints/<update>][@S]` -> (run folder, checkpoint update or None for the latest, seed
    or None for the first); UsageError if it names neither a run folder nor one of its checkpoints."""
    path, seed = split_run_seed(name)
    found = run_folder.locate(path)
    if found is None:
        raise UsageError(f"planners: {name!r} is neither a classic planner ({', '.join(CLASSIC)}) nor a run "
                         "folder (no config.yaml) nor one of its checkpoints (runs/<name>/checkpoints/<update>)")
    return (*found, seed)


def _seed_index(name: str, cfg) -> int:
    """Position of the requested seed among the run's seeds (`cfg.seed` .. `cfg.seed + num_seeds - 1`)."""
    _, seed = split_run_seed(name)
    if seed is None:
        return 0
    if not cfg.seed <= seed < cfg.seed + cfg.num_seeds:
        raise UsageError(f"planners: {name!r}: the run trained seeds {cfg.seed}..{cfg.seed + cfg.num_seeds - 1}")
    return seed - cfg.seed


def _run_label(run: Path, cfg, seed_index: int, update: int | None = None) -> str:
    """A trained run's name in the tables and figures: its agent, folder name, (of several) seed and (if
    not the latest) checkpoint update."""
    parts = [run.absolute().name] + ([f"seed {cfg.seed + seed_index}"] if cfg.num_seeds > 1 else [])
    parts += [f"update {update}"] if update is not None else []
    return f"agent {cfg.agent} ({', '.join(parts)})"


def check_planner(name: str) -> str:
    """The label of planner `name` in the tables and figures, without loading it; UsageError if it
    cannot be evaluated."""
    if name in CLASSIC:
        return LABELS[name]
    run, update, _ = split_run(name)
    if not (run / "checkpoints").is_dir():
        raise UsageError(f"planners: run folder {name!r} has no checkpoints")
    if update is not None and update not in run_folder.saved_checkpoints(run):
        raise UsageError(f"planners: {name}: no checkpoint {update} in {run / 'checkpoints'} "
                         f"(kept: {run_folder.saved_checkpoints(run) or 'none'})")
    cfg = run_config(name)
    return _run_label(run, cfg, _seed_index(name, cfg), update)


def run_config(name: str):
    """The TrainConfig saved in the run folder of planner `name`; UsageError naming it if unreadable (a
    malformed file, or a key this version of the code does not know)."""
    from holonav_jax.train_config import TrainConfig

    run, _, _ = split_run(name)
    try:
        return cli.from_yaml(TrainConfig, (run / "config.yaml").read_text())
    except Exception as err:  # noqa: BLE001 - any parse failure means the same thing here
        reason = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise UsageError(f"planners: {name}: cannot read {run / 'config.yaml'} ({reason})") from None


def run_settings(name: str) -> PolicySettings:
    """The robot, laser and plan settings planner `name` needs: a run's from its config.yaml (UsageError
    naming it if unreadable), the defaults for a classic planner (which drives any robot)."""
    if name in CLASSIC:
        return PolicySettings()
    env = run_config(name).env
    return PolicySettings(**{section: getattr(env, section) for section in POLICY_SECTIONS})


def _differences(trained: Any, evaluated: Any, prefix: str) -> list[tuple[str, Any, Any]]:
    """(key, value in the run, value in the evaluation) for each field of two config sections that differs."""
    return [(f"{prefix}.{f.name}", getattr(trained, f.name), getattr(evaluated, f.name))
            for f in dataclasses.fields(trained) if getattr(trained, f.name) != getattr(evaluated, f.name)]


def load_policy(name: str, env_for_agent: Callable[[int], Any]) -> Policy:
    """The planner `name` (a classic one, `runs/<name>[/checkpoints/<update>][@<seed>]`) as a Policy, with
    `env_for_agent(agent)` the evaluation's environment for an agent; a classic planner is cached per
    (name, environment), so its compiled rollout is reused. A run's network is restored from the named
    checkpoint, by default its latest; its context (`prepare`) is (parameters, `networks.NetworkHyper`
    from the run's config.yaml: its input scale). UsageError if the run cannot be read, differs in the settings its
    policy depends on, or has no loadable checkpoint (of that update)."""
    import jax
    import jax.numpy as jnp

    if name in CLASSIC:
        env = env_for_agent(2)
        if (name, env) not in _CLASSIC_CACHE:  # the same object again: its compiled rollout is reused
            label, make = CLASSIC_PLANNERS[name]
            _CLASSIC_CACHE[(name, env)] = Policy(label, 2, *make(env))
        return _CLASSIC_CACHE[(name, env)]

    from holonav_jax import checkpoint, networks, trainer

    run, update, _ = split_run(name)
    cfg = run_config(name)
    seed_index = _seed_index(name, cfg)
    eval_cfg = env_for_agent(cfg.agent).config
    differing = [d for section in POLICY_SECTIONS  # what the policy's observation and actions read
                 for d in _differences(getattr(cfg.env, section), getattr(eval_cfg, section), f"env.{section}")]
    if differing:
        found = "; ".join(f"{key} ({run_value!r} in the run, {value!r} here)" for key, run_value, value in differing)
        needed = " ".join(f"{key}={run_value}" for key, run_value, _ in differing)
        raise UsageError(f"planners: {name} was trained with other settings than this evaluation's: {found}. "
                         f"Pass {needed} to evaluate every planner with the run's settings")
    if cfg.env.map.resolution != eval_cfg.map.resolution:  # the waypoints' spacing in metres, the scan's grid
        raise UsageError(f"planners: {name} was trained on maps of {cfg.env.map.resolution} m cells; the scenarios "
                         f"are built of {eval_cfg.map.resolution} m cells (the run's env.map.resolution, which an "
                         "evaluation cannot change)")
    prog = trainer.make_program(cfg)
    abstract = jax.eval_shape(trainer.make_init(prog), jax.random.split(jax.random.PRNGKey(0), cfg.num_seeds))
    try:
        params = checkpoint.Store(run / "checkpoints", cfg.keep_checkpoints).restore_params(
            abstract.params, jax.sharding.SingleDeviceSharding(jax.devices()[0]), update)
    except checkpoint.CheckpointError as err:
        raise UsageError(f"planners: {name}: {err}") from None
    net_params = jax.tree_util.tree_map(lambda x: np.asarray(x)[seed_index], params)
    net_hyper = networks.NetworkHyper.from_config(cfg.network)
    network = prog.network
    env = env_for_agent(cfg.agent)
    space = env.action_space(None)
    low, high = jnp.asarray(space.low), jnp.asarray(space.high)

    def init(batch):
        return networks.initial_carry(cfg.network, (batch,)), jnp.ones(batch, bool)

    def act(ctx, st, obs, env_state, env_params):
        (params, hyper), (carry, start) = ctx, st  # the context: the parameters and the network's numbers
        carry, mean, _, _ = network.apply(params, carry, obs, start, hyper)
        return networks.to_command(mean, low, high), (carry, jnp.zeros_like(start))

    return Policy(_run_label(run, cfg, seed_index, update), cfg.agent, lambda env, params: (net_params, net_hyper),
                  init, act)


# ------------------------------------------------------------------------------------------ episodes
class Record(NamedTuple):
    """Per step (leading axes [T, E]) of every episode, after the step. The clearance is m from the robot's
    centre to the nearest obstacle at the pose the step attempted (the environment's `info["clearance"]`
    where that is below its cap, `robot.clearance_range`), static obstacles exact up to the rollout's
    `clearance_reach` rounded up to whole cells and capped there."""

    position: Any  # f32[T, E, 2]
    speed: Any  # f32[T, E] executed linear velocity
    collided: Any  # bool[T, E]
    clearance: Any  # f32[T, E]
    valid: Any  # bool[T, E] the step belongs to the episode
    reached: Any  # bool[T, E] the goal was reached at this step
    crowd: Any  # f32[T, E, M, 2]
    crowd_active: Any  # bool[E, M]
    crowd_radius: Any  # f32[E, M] m


def run_episodes(env, params, policy: Policy, scenario, episodes: int, max_steps: int,
                 clearance_reach: float = CLEARANCE_REACH):
    """Roll `episodes` episodes of `scenario` out with `policy`: (start poses [E, 3], Record)."""
    keys = scenarios_lib.episode_keys(scenario, episodes)
    levels = scenarios_lib.episode_levels(scenario, episodes)
    return rollout_levels(env, params, policy, keys, levels, max_steps, clearance_reach)


def rollout_levels(env, params, policy: Policy, keys, levels, max_steps: int,
                   clearance_reach: float = CLEARANCE_REACH):
    """One episode per pool level in `levels` (int32[E]), crowds from `keys` ([E] PRNG keys), up to
    `max_steps` steps, `policy` acting: (start poses [E, 3], Record) as numpy arrays; the Record's static
    clearance exact up to `clearance_reach` m."""
    import jax

    ctx = policy.prepare(env, params)
    start, rec = _rollout_fn(env, policy, len(levels), max_steps, clearance_reach)(keys, levels, ctx, params)
    return jax.device_get(start), jax.device_get(rec)


def _clearance_fn(env, reach: float):
    """(info clearance [E], next state, params) -> f32[E]: the step's clearance with static obstacles exact
    up to `reach` m, re-measured at the new pose only where the step's own measure hit its cap (no
    collision then, so no refused move: the new pose is the attempted one, and the crowd has not moved)."""
    import jax
    import jax.numpy as jnp

    from holonav_jax import robot

    cfg = env.config
    if cfg.clearance_window(reach) <= cfg.window_cells:
        return lambda clearance, state, params: clearance
    cap = np.float32((cfg.window_cells - 1) * cfg.map.resolution)

    def exact(level_id, xy, crowd, params):
        static = env.static_clearance(params, level_id, xy, reach)
        return jnp.minimum(static, robot.crowd_clearance(xy, crowd.circles()))

    def clearance_of(clearance, state, params):
        far = jax.vmap(exact, in_axes=(0, 0, 0, None))(state.level_id, state.pose[:, :2], state.crowd, params)
        return jnp.where(clearance >= cap, far, clearance)
    return clearance_of


@functools.lru_cache(maxsize=32)
def _rollout_fn(env, policy: Policy, episodes: int, max_steps: int, clearance_reach: float):
    """The jitted rollout of one planner (compiled once; every scenario reuses it: same shapes)."""
    import jax
    import jax.numpy as jnp

    clearance_of = _clearance_fn(env, clearance_reach)

    @jax.jit
    def rollout(keys, levels, ctx, params):
        obs, state = jax.vmap(env.reset_on_level, in_axes=(0, None, 0))(keys, params, levels)
        start = state.pose
        crowd_active, crowd_radius = state.crowd.active, state.crowd.radius

        def step(carry, t):
            obs, state, pst, done = carry
            action, pst = jax.vmap(policy.act, in_axes=(None, 0, 0, 0, None))(ctx, pst, obs, state, params)
            step_keys = jax.vmap(lambda k: jax.random.fold_in(k, t))(keys)
            obs2, state2, _, terminated, truncated, info = jax.vmap(env.step_env, in_axes=(0, 0, 0, None))(
                step_keys, state, action, params)
            valid = ~done
            rec = Record(position=state2.pose[:, :2], speed=state2.velocity[:, 0], collided=info["collision"] & valid,
                         clearance=clearance_of(info["clearance"], state2, params), valid=valid,
                         reached=info["success"] & valid,
                         crowd=state2.crowd.position, crowd_active=None, crowd_radius=None)
            keep = lambda new, old: jnp.where(done.reshape(done.shape + (1,) * (new.ndim - 1)), old, new)  # noqa: E731
            state2 = jax.tree_util.tree_map(keep, state2, state)
            obs2 = keep(obs2, obs)
            done = done | terminated | (t + 1 >= max_steps)
            return (obs2, state2, pst, done), rec

        init = (obs, state, policy.init(episodes), jnp.zeros(episodes, bool))
        _, rec = jax.lax.scan(step, init, jnp.arange(max_steps))
        return start, rec._replace(crowd_active=crowd_active, crowd_radius=crowd_radius)

    return rollout


def shortest_paths(env, params, scenario, start: np.ndarray) -> np.ndarray:
    """f64[E] metres: each episode's shortest path from its start to the goal region, for SPL.

    The any-angle (string-pulled) path on the grid inflated by the robot radius, less the goal radius
    (an episode succeeds on entering that disc), so that the optimal path scores SPL 1 but for its last
    step's way into the disc (at most 0.1 m).
    """
    from holonav_jax import shortest_path

    levels = params.pool.levels
    res, radius = env.config.map.resolution, env.config.robot.radius
    goal_radius = float(params.robot.goal_radius)
    episode_levels = np.asarray(scenarios_lib.episode_levels(scenario, len(start)))
    cache: dict[tuple, float] = {}
    out = np.empty(len(start))
    for e, lid in enumerate(episode_levels):
        key = (int(lid), *np.round(start[e, :2], 6))
        if key not in cache:
            length = shortest_path.any_angle_length(np.asarray(levels.distance[lid]) > radius, start[e, :2],
                                                    np.asarray(levels.goal[lid]), res)
            cache[key] = max(length - goal_radius, 0.0)
        out[e] = cache[key]
    return out


def episode_table(start, rec: Record, shortest, dt: float, max_collisions: int) -> dict[str, np.ndarray]:
    """Per-episode metrics (numpy arrays [E]) from a rollout; `shortest` [E] metres for SPL."""
    import jax
    import jax.numpy as jnp

    from holonav_jax import metrics

    positions = np.concatenate([start[None, :, :2], rec.position], axis=0)  # the start pose first
    speeds = np.concatenate([np.zeros_like(rec.speed[:1]), rec.speed], axis=0)
    valid = np.concatenate([np.ones_like(rec.valid[:1]), rec.valid], axis=0)
    collided = np.concatenate([np.zeros_like(rec.collided[:1]), rec.collided], axis=0)
    clearance = np.concatenate([rec.clearance[:1], rec.clearance], axis=0)
    reached = rec.reached.any(axis=0)
    eps = metrics.Episode(positions=jnp.asarray(positions.swapaxes(0, 1)), speeds=jnp.asarray(speeds.T),
                          collided=jnp.asarray(collided.T), clearance=jnp.asarray(clearance.T),
                          valid=jnp.asarray(valid.T), success=jnp.asarray(reached), shortest=jnp.asarray(shortest))
    table = {k: np.asarray(v) for k, v in jax.vmap(lambda e: metrics.episode_metrics(e, dt))(eps).items()}
    ok = reached & (table["collisions"] <= max_collisions)
    table["success"] = ok.astype(float)
    table["timeout"] = (~reached).astype(float)
    table["time_to_goal"] = np.where(ok, table["time_to_goal"], np.nan)
    table["spl"] = np.where(ok, table["spl"], 0.0)
    return table


# ------------------------------------------------------------------------------------------ outputs
def _write_csv(path: Path, columns: Sequence[str], rows: list[dict]) -> None:
    """Write through a temporary file, so an interrupted write never leaves a half table."""
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", newline="") as f:
        w = csv.DictWriter(f, list(columns))
        w.writeheader()
        w.writerows(rows)
    tmp.replace(path)


def write_results(out: Path, rows: list[dict]) -> None:
    """`results.csv`: one row per planner, scenario and metric (mean, 95 % interval, episodes counted)."""
    _write_csv(out / "results.csv", ["planner", "scenario", "metric", "mean", "ci_low", "ci_high", "episodes"],
               rows)


def classic_settings(planners: str) -> dict[str, dict]:
    """{label: the planner's config} of the classic planners in a `planners=` list (since 2026-12-25)."""
    names = [p.strip() for p in planners.split(",")]
    return {CLASSIC_PLANNERS[n][0]: CLASSIC_PLANNERS[n][1].settings() for n in dict.fromkeys(names)
            if n in CLASSIC_PLANNERS and hasattr(CLASSIC_PLANNERS[n][1], "settings")}


def code_commit() -> str | None:
    """The git commit of the checkout the package runs from (with "+changes" where its tracked files
    differ from it), or None outside a git checkout."""
    import subprocess

    root = Path(__file__).resolve().parents[1]
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                              timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return head + ("+changes" if dirty else "")


def write_settings(out: Path, settings: dict) -> None:
    """`out/eval_config.yaml`: the settings the results in `out` were computed with."""
    import yaml

    (out / SETTINGS_FILE).write_text(yaml.safe_dump(settings, sort_keys=False))


def _flatten(node: dict, prefix: str) -> dict:
    """{"robot": {"radius": 0.3}} -> {prefix + "robot.radius": 0.3}."""
    flat = {}
    for key, value in node.items():
        flat.update(_flatten(value, f"{prefix}{key}.") if isinstance(value, dict) else {f"{prefix}{key}": value})
    return flat


def read_settings(folder: Path) -> dict | None:
    """The settings of an evaluation folder (`write_settings`), None for one written before they were kept;
    the `env` section as dotted keys (`env.robot.radius`, the defaults where not recorded: before
    2026-12-21 every evaluation ran on them) and `straight_turn_rad` filled in where it was not yet recorded."""
    import yaml

    path = Path(folder) / SETTINGS_FILE
    if not path.is_file():
        return None
    recorded = yaml.safe_load(path.read_text())
    env = recorded.pop("env", None) or {}
    return {"straight_turn_rad": STRAIGHT_TURN_RAD_UNRECORDED, **_flatten(dataclasses.asdict(PolicySettings()), "env."),
            **_flatten(env, "env."), **recorded}


def _ran_a_map(settings: dict) -> bool:
    """Whether an evaluation's settings include a ROS map scenario (its map hashes, or a `map:` entry in
    the scenarios of a folder written before the hashes were kept)."""
    return bool(settings.get(MAP_HASHES)) or "map:" in str(settings.get("scenarios", ""))


def settings_conflict(settings: dict) -> str | None:
    """Why evaluations with these settings ({source: read_settings(...) or None}) may not be merged or
    paired, or None if they may: a COMPARABLE_SETTINGS value that differs (the MAP_SCENARIO_SETTINGS only
    between evaluations that ran a ROS map scenario), or a map scenario they share that ran on different
    map files. Sources without settings (None) are not checked."""
    checked = {source: s for source, s in settings.items() if s is not None}
    with_maps = {source: s for source, s in checked.items() if _ran_a_map(s)}
    for key in COMPARABLE_SETTINGS:
        among = with_maps if key in MAP_SCENARIO_SETTINGS else checked
        values = {source: s.get(key) for source, s in among.items()}
        if len(set(values.values())) > 1:
            return (f"{key} differs between the evaluations ({', '.join(f'{f}: {v}' for f, v in values.items())}): "
                    "their episodes or metrics are not comparable")
    scenarios = {name for s in checked.values() for name in (s.get(MAP_HASHES) or {})}
    for name in sorted(scenarios):
        hashes = {source: (s.get(MAP_HASHES) or {}).get(name) for source, s in checked.items()}
        known = {source: h for source, h in hashes.items() if h is not None}
        if len(set(known.values())) > 1:
            return (f"scenario {name} ran on different map files in {' and '.join(map(str, known))} (their "
                    f"{MAP_HASHES} differ): the episodes are not the same")
    return None


def map_hashes(scenario_list) -> dict[str, str]:
    """{scenario name: sha256 hex of its map's YAML file followed by its image} for map:<file> scenarios."""
    import hashlib

    import yaml

    hashes = {}
    for scenario in scenario_list:
        if scenario.map_file:
            yaml_path = Path(scenario.map_file)
            meta = yaml.safe_load(yaml_path.read_text())
            digest = hashlib.sha256(yaml_path.read_bytes())
            digest.update((yaml_path.parent / str(meta["image"])).read_bytes())
            hashes[scenario.name] = digest.hexdigest()
    return hashes


def read_table(path: Path, columns: Sequence[str]) -> list[dict[str, str]]:
    """The rows of an evaluation's CSV file (`results.csv`, `episodes.csv`), values as text; ValueError
    naming the file when its header lacks one of `columns` (another kind of file)."""
    with Path(path).open(newline="") as f:
        reader = csv.DictReader(f)
        missing = [c for c in columns if c not in (reader.fieldnames or [])]
        if missing:
            raise ValueError(f"{path}: not an evaluation's table (no {', '.join(missing)} column)")
        return list(reader)


def earlier_results(out: Path) -> list[str]:
    """The files of an earlier evaluation in `out` (RESULT_FILES that exist)."""
    return [name for name in RESULT_FILES if (Path(out) / name).exists()]


def write_episodes(out: Path, rows: list[dict]) -> None:
    """`episodes.csv`: every metric of every episode (NaN where undefined), for statistics of your own;
    `map` is the scenario's fixed map (start, goal, obstacles) the episode ran on (empty in rows merged
    from evaluations written before 2026-12-18, which did not record it)."""
    _write_csv(out / "episodes.csv", ["planner", "scenario", "episode", "map", *METRICS], rows)


def markdown(rows: list[dict], planners: list[str], scenario_names: list[str],
             descriptions: dict[str, str] | None = None) -> str:
    """`results.md`: one table per scenario (`descriptions` by name; default the built-in scenarios')."""
    cell = {(r["planner"], r["scenario"], r["metric"]): r for r in rows}
    descriptions = descriptions or {}
    lines = [LEGEND, ""]
    for sc in scenario_names:
        lines += [f"### {sc}: {descriptions.get(sc) or scenarios_lib.describe(sc)}", "",
                  "| planner | " + " | ".join(f"{m} ({UNITS[m]})" if m in UNITS else m for m in METRICS) + " |",
                  "|---|" + "---|" * len(METRICS)]
        for p in planners:
            vals = []
            for m in METRICS:
                r = cell[(p, sc, m)]
                if r["episodes"] == 0 or not np.isfinite(r["mean"]):
                    vals.append("–")
                elif not np.isfinite(r["ci_high"] - r["ci_low"]):  # one episode: no interval
                    vals.append(f"{r['mean']:.2f}")
                elif m in RATES or _asymmetric(r):  # Wilson, or clipped at the metric's bound: print the ends
                    vals.append(f"{r['mean']:.2f} [{r['ci_low']:.2f}, {r['ci_high']:.2f}]")
                else:
                    vals.append(f"{r['mean']:.2f} ± {(r['ci_high'] - r['ci_low']) / 2:.2f}")
            lines.append(f"| {p} | " + " | ".join(vals) + " |")
        lines.append("")
    return "\n".join(lines)


def _asymmetric(row: dict) -> bool:
    """Whether an interval is not centred on the mean (it was clipped to the metric's range)."""
    below, above = row["mean"] - row["ci_low"], row["ci_high"] - row["mean"]
    return not np.isclose(below, above, rtol=1e-6, atol=1e-9)


def bar_charts(out: Path, rows: list[dict], planners: list[str], scenario_names: list[str]) -> None:
    """`out/bars_<metric>.png` for every metric: one group of bars per scenario, one bar per planner, with
    the 95 % interval of `rows` (results.csv's rows) as error bars."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cell = {(r["planner"], r["scenario"], r["metric"]): r for r in rows}
    width = 0.8 / max(len(planners), 1)
    for m in METRICS:
        fig, ax = plt.subplots(figsize=(1.6 + 1.4 * len(scenario_names), 3.6))
        for i, p in enumerate(planners):
            means = np.array([cell[(p, s, m)]["mean"] for s in scenario_names], float)
            lo = np.array([cell[(p, s, m)]["ci_low"] for s in scenario_names], float)
            hi = np.array([cell[(p, s, m)]["ci_high"] for s in scenario_names], float)
            # Clipped: a Wilson bound can round a hair past a rate of exactly 0 or 1.
            err = np.clip(np.nan_to_num(np.stack([means - lo, hi - means])), 0.0, None)
            ax.bar(np.arange(len(scenario_names)) + i * width, np.nan_to_num(means), width, yerr=err, capsize=2,
                   label=p)
        ax.set_xticks(np.arange(len(scenario_names)) + width * (len(planners) - 1) / 2, scenario_names)
        ax.set_ylabel(f"{m} ({UNITS[m]})" if m in UNITS else m)
        ax.grid(axis="y", alpha=0.3)
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(out / f"bars_{m}.png", dpi=110)
        plt.close(fig)


def trajectory_figure(out: Path, scenario, occupied, goal, runs: list[tuple[str, Any, Record]], dt: float,
                      res: float) -> None:
    """The first episode of every planner on map 0, in the style of the paper's qualitative figure
    (`dt` seconds per step, `res` metres per grid cell)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    width, height = scenarios_lib.extent(scenario, res)
    fig, ax = plt.subplots(figsize=(7, min(max(7 * height / width, 3.5), 10)))
    ax.imshow(occupied, origin="lower", cmap="Greys", extent=(0, occupied.shape[1] * res, 0, occupied.shape[0] * res),
              alpha=0.6)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    stamp_every = int(round(2.0 / dt))
    for (label, start, rec), color in zip(runs, colors * 4):
        valid = rec.valid[:, 0]
        path = np.concatenate([start[0, None, :2], rec.position[valid, 0]])
        ax.plot(path[:, 0], path[:, 1], color=color, lw=1.5, label=label)
        for t in range(0, len(path), stamp_every):
            ax.plot(*path[t], "o", color=color, ms=3)
            ax.annotate(f"{t * dt:.0f}", path[t], fontsize=6, color=color, xytext=(2, 2), textcoords="offset points")
    label, start, rec = runs[0]
    valid = rec.valid[:, 0]
    tracks = rec.crowd[valid, 0]  # the crowd is the same for every planner (same seeds)
    for m in np.nonzero(rec.crowd_active[0])[0]:
        track = tracks[:, m]
        ax.plot(track[:, 0], track[:, 1], color="tab:red", lw=0.8, alpha=0.6)
        ax.annotate("0 s", track[0], fontsize=6, color="tab:red")
        ax.annotate(f"{len(track) * dt:.0f} s", track[-1], fontsize=6, color="tab:red")
    ax.plot(*start[0, :2], "s", color="k", ms=6, label="start")
    ax.plot(*goal, "*", color="k", ms=12, label="goal")
    ax.set_xlim(0, width)
    ax.set_ylim(0, height)
    ax.set_aspect("equal")
    ax.set_title(f"{scenario.name}: {scenario.description}\nobstacle tracks red; times in s; "
                 "tracks as long as the first planner's episode", fontsize=8)
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(out / f"trajectories_{scenario.name}.png", dpi=120)
    plt.close(fig)


@contextlib.contextmanager
def staged_output(out: Path, replace: bool):
    """A hidden folder inside `out` (created if missing) to write an evaluation to. When the block ends
    normally its files move into `out`, with `replace` after the earlier evaluation's results and figures
    are removed from it; on an error or Ctrl-C the folder is removed and `out` stays as it was (the
    folders this call created, `out` and its missing parents, are removed again)."""
    created = [folder for folder in (out, *out.parents) if not folder.exists()]  # out first
    out.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=STAGING_PREFIX, dir=out))
    try:
        yield staging
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        with contextlib.suppress(OSError):  # not one something else has written into meanwhile
            for folder in created:
                folder.rmdir()
        raise
    if replace:
        for name in RESULT_FILES:
            (out / name).unlink(missing_ok=True)
        for pattern in FIGURE_PATTERNS:
            for path in out.glob(pattern):
                path.unlink()
    for path in sorted(staging.iterdir()):
        path.replace(out / path.name)
    staging.rmdir()


# ------------------------------------------------------------------------------------------ main
def evaluate(cfg: EvalConfig, log=print) -> list[dict]:
    """Run everything `cfg` asks for; returns the result rows (also written to `cfg.out`)."""
    from holonav_jax import metrics as metrics_lib
    from holonav_jax import robot

    names = [p.strip() for p in cfg.planners.split(",") if p.strip()]
    scenario_list = scenarios_lib.resolve(cfg.scenarios, map_settings(cfg))

    def env_for_agent(agent: int, map_size: int | None = None):
        return env_for(agent, cfg.max_steps, map_size, cfg.env)

    loaded = [load_policy(n, env_for_agent) for n in names]
    built: dict = {}

    def params_for(env, scenario):  # the same environment and scenario: the same params, built once
        if (env, scenario) not in built:
            try:
                built[env, scenario] = scenarios_lib.build_params(env, scenario)
            except RuntimeError as err:  # params_on_map: no start-goal pair at the distances asked
                raise UsageError(f"scenarios: {scenario.name}: {err} (map_goal_distance_min/max beyond the "
                                 "map?)") from None
        return built[env, scenario]

    for scenario in scenario_list:  # a ROS map without room for its levels: an error before any rollout
        if scenario.map_file:
            params_for(env_for_agent(loaded[0].agent, scenarios_lib.map_cells(scenario)), scenario)
    out = Path(cfg.out)
    with staged_output(out, replace=cfg.overwrite) as staging:
        rows: list[dict] = []
        episode_rows: list[dict] = []
        labels = [p.name for p in loaded]
        bar = _progress(cfg, len(loaded) * len(scenario_list))
        for scenario in scenario_list:
            runs = []
            cells = scenarios_lib.map_cells(scenario)
            # A classic planner is made for its environment's shape; a trained policy acts in any.
            policies = [load_policy(n, functools.partial(env_for_agent, map_size=cells)) if n in CLASSIC else p
                        for n, p in zip(names, loaded)]
            for policy in policies:
                env = env_for_agent(policy.agent, cells)
                params = params_for(env, scenario)
                start, rec = run_episodes(env, params, policy, scenario, cfg.episodes, cfg.max_steps,
                                          cfg.clearance_reach)
                shortest = shortest_paths(env, params, scenario, np.asarray(start))
                table = episode_table(start, rec, shortest, env.config.robot.dt, cfg.max_collisions)
                for m in METRICS:
                    s = metrics_lib.summarize(table[m], rate=m in RATES, bounds=RANGES[m])
                    rows.append({"planner": policy.name, "scenario": scenario.name, "metric": m, "mean": s.mean,
                                 "ci_low": s.low, "ci_high": s.high, "episodes": s.count})
                episode_map = np.asarray(scenarios_lib.episode_levels(scenario, cfg.episodes))
                episode_rows += [{"planner": policy.name, "scenario": scenario.name, "episode": e,
                                  "map": int(episode_map[e]), **{m: float(table[m][e]) for m in METRICS}}
                                 for e in range(cfg.episodes)]
                runs.append((policy.name, start, rec))
                bar(f"{policy.name} / {scenario.name}: success {np.mean(table['success']):.2f}")
            occupied = np.asarray(params.pool.levels.occupied[0])
            trajectory_figure(staging, scenario, occupied, np.asarray(params.pool.levels.goal[0]), runs,
                              env.config.robot.dt, env.config.map.resolution)
        write_results(staging, rows)
        write_episodes(staging, episode_rows)
        settings = {**dataclasses.asdict(cfg), "straight_turn_rad": robot.STRAIGHT_TURN_RAD,
                    CLASSIC_SETTINGS: classic_settings(cfg.planners), "code_commit": code_commit()}
        hashes = map_hashes(scenario_list)
        if hashes:
            settings[MAP_HASHES] = hashes
        write_settings(staging, settings)
        (staging / "results.md").write_text(markdown(rows, labels, [s.name for s in scenario_list],
                                                     {s.name: s.description for s in scenario_list}))
        bar_charts(staging, rows, labels, [s.name for s in scenario_list])
    log(f"[evaluate] wrote {out / 'results.csv'}, episodes.csv, results.md, eval_config.yaml, bars_*.png, "
        "trajectories_*.png")
    return rows


def _progress(cfg: EvalConfig, total: int):
    use_bar = cfg.progress == "bar" or (cfg.progress == "auto" and sys.stderr.isatty())
    if use_bar:
        from tqdm import tqdm
        t = tqdm(total=total, unit="run")

        def tick(msg):
            t.set_postfix_str(msg)
            t.update(1)
        return tick
    count = [0]

    def log(msg):
        count[0] += 1
        print(f"[evaluate] {count[0]}/{total} {msg}", flush=True)
    return log


def parse(argv: Sequence[str]) -> EvalConfig:
    """The evaluation's settings from `key=value` arguments, checked: reads every listed run's config.yaml
    and every `map:` scenario's map; UsageError naming the key otherwise."""
    cfg = cli.parse(EvalConfig, list(argv))
    try:
        check_finite(cfg)
    except ValueError as err:
        raise UsageError(str(err)) from None
    if cfg.episodes < 1:
        raise UsageError(f"episodes: must be >= 1, got {cfg.episodes}")
    if cfg.max_steps < 1:
        raise UsageError(f"max_steps: must be >= 1, got {cfg.max_steps}")
    if cfg.max_collisions < 0:
        raise UsageError(f"max_collisions: must be >= 0, got {cfg.max_collisions}")
    try:
        shape = scenarios_lib.eval_env_config(1, cfg.max_steps, base=cfg.env.env_config())
    except ValueError as err:  # `robot.radius: ...`, or a map setting the robot does not fit
        sections = "|".join(POLICY_SECTIONS)
        message = re.sub(rf"(?<![\w.])({sections})\.", r"env.\1.", str(err))  # the keys as typed here
        if message.startswith("env."):
            raise UsageError(message) from None
        raise UsageError(f"env: the settings conflict with one the evaluation keeps at its default (the maps', "
                         f"crowd's and rewards' are not keys here): {message}") from None
    lowest, highest = shape.robot.clearance_range, max_clearance_reach(shape)
    if not lowest <= cfg.clearance_reach <= highest:  # (NaN too)
        raise UsageError(f"clearance_reach: must be in {lowest:g}..{highest:g} m (from the step's own "
                         f"robot.clearance_range to a window as wide as the "
                         f"{shape.map.size * shape.map.resolution:g} m map), got {cfg.clearance_reach}")
    if cfg.progress not in ("auto", "bar", "log"):
        raise UsageError(f"progress: must be auto, bar or log, got {cfg.progress!r}")
    problem = cli.unwritable_folder(cfg.out)
    if problem:
        raise UsageError(f"out: {problem}")
    if not cfg.overwrite and earlier_results(Path(cfg.out)):
        raise UsageError(f"out: {cfg.out} holds an earlier evaluation ({', '.join(earlier_results(Path(cfg.out)))}): "
                         "choose another out, remove it, or pass overwrite=true to replace it")
    names = [p.strip() for p in cfg.planners.split(",") if p.strip()]
    if not names:
        raise UsageError("planners: empty list")
    labels = [check_planner(name) for name in names]
    for label in labels:
        if labels.count(label) > 1:  # their rows in results.csv and the tables could not be told apart
            same = " and ".join(repr(n) for n, other in zip(names, labels) if other == label)
            raise UsageError(f"planners: {same} would share the label {label!r} in the tables and figures (a run "
                             "is labelled by its folder name): list each planner once, or rename a run folder")
    if not 0 <= cfg.map_dynamic <= scenarios_lib.MAX_DYNAMIC:
        raise UsageError(f"map_dynamic: must be in 0..{scenarios_lib.MAX_DYNAMIC}, got {cfg.map_dynamic}")
    if not 0 < cfg.map_goal_distance_min <= cfg.map_goal_distance_max:
        raise UsageError(f"map_goal_distance_min: need 0 < map_goal_distance_min <= map_goal_distance_max, got "
                         f"{cfg.map_goal_distance_min}, {cfg.map_goal_distance_max}")
    try:
        scenario_list = scenarios_lib.resolve(cfg.scenarios, map_settings(cfg))
        goal_radius = cfg.env.robot.goal_radius
        for scenario in scenario_list:  # a start inside the goal disc: an instant success
            if scenario.map_file and cfg.map_goal_distance_min <= goal_radius:
                raise UsageError(f"map_goal_distance_min: must be above env.robot.goal_radius ({goal_radius} m), "
                                 f"got {cfg.map_goal_distance_min}")
            if scenario.goal_distance_min <= goal_radius:
                raise UsageError(f"env.robot.goal_radius: must be below scenario {scenario.name}'s start-goal "
                                 f"distances (from {scenario.goal_distance_min:g} m), got {goal_radius}")
        for scenario in scenario_list:
            if scenario.map_file:  # read it now: a bad map is an error before anything heavy runs
                scenarios_lib.map_cells(scenario, shape.map)
    except ValueError as err:
        raise UsageError(str(err)) from None
    names = [s.name for s in scenario_list]
    for name in names:
        if names.count(name) > 1:
            raise UsageError(f"scenarios: {name!r} is listed twice (two map files with the same name?)")
    robot = cfg.env.robot
    reach = cfg.max_steps * robot.dt * robot.v_max
    short = [s.name for s in scenario_list if reach < s.goal_distance_min - robot.goal_radius]
    if short:  # allowed (a quick trial of the tools), but no such episode can succeed
        print(f"[evaluate] note: max_steps={cfg.max_steps} reaches {reach:g} m at env.robot.v_max, short of every "
              f"goal of {', '.join(short)}: those episodes can only time out or collide", file=sys.stderr)
    return cfg


def max_clearance_reach(cfg) -> float:
    """m, the largest `clearance_reach` whose window of cells fits the map of env config `cfg`."""
    return ((cfg.map.size - 1) // 2 - 1) * cfg.map.resolution


def map_settings(cfg: EvalConfig) -> scenarios_lib.MapScenarioSettings:
    """The numbers of `map:<file>` scenarios from the CLI keys."""
    return scenarios_lib.MapScenarioSettings(cfg.map_dynamic, cfg.map_goal_distance_min, cfg.map_goal_distance_max)


def main(argv: Sequence[str] | None = None) -> int:
    """The command line: exit status 0 when done (or after --help), 2 on bad input (the message names it)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if any(a in ("-h", "--help", "help") for a in argv):
        print(__doc__.strip())
        print("\nKeys:")
        keys = cli.describe(EvalConfig)
        width = max(len(key) for key, _, _ in keys)
        for key, kind, default in keys:
            print(f"  {key:<{width}} {kind:<6} {default!r}")
        print(f"\nScenarios: {', '.join(f'{k} ({v.description})' for k, v in scenarios_lib.SCENARIOS.items())}, "
              f"{scenarios_lib.MAP_PREFIX}<ROS map .yaml>")
        return 0
    try:
        cfg = parse(argv)
        evaluate(cfg)
    except UsageError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
