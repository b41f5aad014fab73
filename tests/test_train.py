"""The trainer end to end: stage switch and pool refresh in jit, the CLI, resume, devices, bad input."""

from __future__ import annotations

import csv
import dataclasses
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from holonav_jax import cli, ppo, train, trainer
from holonav_jax import env as env_lib
from holonav_jax.train_config import PPOConfig, TrainConfig, validate
from tests import jitted
from tests.conftest import tree_equal

ROOT = Path(__file__).resolve().parents[1]

# A tiny run: 2 seeds in one program, 16 environments x 16 steps per update, 2 updates per chunk, a small
# pool. The in-process tests and the one-device CLI runs share its compiled programs (the XLA cache); the
# two-device run has one seed, so that it checks the device split and the seed vmap in one comparison.
TINY = ["agent=1", "num_seeds=2", "num_envs=16", "ppo.rollout_steps=16", "ppo.num_minibatches=2",
        "updates_per_chunk=2", "env.pool_size=8", "env.episode_steps=64", "curriculum.refresh_levels=1",
        "curriculum.min_episodes=50", "progress=log"]
SEEDS = 2
UPDATES = 8  # of the straight CLI run (256 steps each): 4 chunks
TINY_CHUNK = 2  # TINY's updates_per_chunk


@pytest.fixture(autouse=True)
def _keep_xla_flags(monkeypatch):
    """train.main sets XLA_FLAGS for the CPU cores; keep that from leaking into other tests."""
    monkeypatch.setenv("XLA_FLAGS", os.environ.get("XLA_FLAGS", ""))


@pytest.fixture(scope="session")
def compile_cache():
    """The session's persistent XLA cache (conftest), shared with the CLI subprocesses."""
    return os.environ["JAX_COMPILATION_CACHE_DIR"]


def run_cli(args, cache, devices=1, cwd=None):
    env = dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count={devices}",
               JAX_COMPILATION_CACHE_DIR=cache, JAX_PLATFORMS="cpu")
    return subprocess.run([sys.executable, "-m", "holonav_jax.train", *args], cwd=cwd or ROOT, env=env,
                          capture_output=True, text=True, timeout=900)


def read_metrics(run_dir: Path) -> list[dict]:
    with (run_dir / "metrics.csv").open() as f:
        return list(csv.DictReader(f))


def _without_timing(rows):
    return [{k: v for k, v in r.items() if k != "steps_per_s"} for r in rows]


# ------------------------------------------------------------------------------------------ in-process
@pytest.fixture(scope="module")
def tiny_program():
    cfg = validate(cli.parse(TrainConfig, TINY).with_env_resolved(), jax.device_count())
    prog = trainer.make_program(cfg)
    init = trainer.make_init(prog)
    state = init(jax.vmap(jax.random.PRNGKey)(np.arange(SEEDS)))
    chunk = trainer.make_chunk(prog, state)
    return prog, state, chunk, chunk(state)


def _seed(tree, seed: int):
    return jax.tree_util.tree_map(lambda x: np.asarray(x)[seed], tree)


def test_stage_switch_fires_with_forced_success_and_rebuilds_the_pool(tiny_program):
    """Seed 0 succeeds in every episode and switches stage after each update; seed 1, in the same program,
    trains exactly as it does without seed 0's switches."""
    prog, state, chunk, (plain, plain_metrics) = tiny_program
    # Forced success: a goal radius larger than the map ends every episode at the goal on its first step.
    robot = state.env_params.robot._replace(goal_radius=state.env_params.robot.goal_radius.at[0].set(50.0))
    forced = state._replace(env_params=state.env_params._replace(robot=robot))
    new, metrics = chunk(forced)
    assert np.asarray(metrics["successes"])[0, 0] == np.asarray(metrics["episodes"])[0, 0] >= 50
    np.testing.assert_array_equal(np.asarray(metrics["stage"])[0], [1, 2])
    np.testing.assert_array_equal(np.asarray(metrics["next_stage"])[0], [2, 3])
    assert int(new.env_params.stage[0]) == 3
    assert np.all(np.asarray(new.env_params.pool.levels.stage)[0] == 3)  # the whole pool was rebuilt
    assert np.all(np.asarray(new.rollout.start)[0])  # every episode restarted on the new levels
    assert np.all(np.asarray(new.rollout.env_state.step)[0] == 0)
    # Each update splits the seed's key in four (it goes on with the first) and each switch in three (next
    # key, rebuild key, restart key): the pool of the second switch is the one the environment's pool
    # builder makes from its rebuild key (what `init_stage`'s move builds), and every episode starts on the
    # level a reset from its restart key draws.
    key = jax.random.split(jax.random.split(np.asarray(forced.key)[0], 4)[0], 3)[0]  # update 1, switch 1
    next_key, rebuild_key, restart_key = jax.random.split(jax.random.split(key, 4)[0], 3)  # update 2, switch 2
    np.testing.assert_array_equal(np.asarray(new.key)[0], next_key)
    built = env_lib.pool_builder(prog.env.config)(
        rebuild_key, env_lib.level_numbers(_seed(forced.env_params, 0)), jnp.int32(3))
    assert tree_equal(built.levels, _seed(new.env_params.pool.levels, 0))
    drawn = jitted.reset_level_ids(prog.env)(ppo.env_keys(restart_key, jnp.arange(prog.cfg.num_envs)),
                                             _seed(new.env_params, 0))
    np.testing.assert_array_equal(np.asarray(new.rollout.env_state.level_id)[0], np.asarray(drawn))
    np.testing.assert_array_equal(np.asarray(metrics["next_stage"])[1], [1, 1])
    assert tree_equal(_seed(new, 1), _seed(plain, 1)) and tree_equal(_seed(metrics, 1), _seed(plain_metrics, 1))
    # Held in stage 3 (no decision), the round-robin refresh draws the current stage's levels, not the
    # start stage's.
    hold = new.hyper._replace(curriculum=new.hyper.curriculum._replace(
        min_episodes=jnp.full_like(new.hyper.curriculum.min_episodes, 2**30)))
    after, held = chunk(new._replace(env_params=new.env_params._replace(robot=state.env_params.robot), hyper=hold))
    np.testing.assert_array_equal(np.asarray(held["next_stage"])[0], [3, 3])
    assert int(after.env_params.pool.cursor[0]) == 2 * prog.cfg.curriculum.refresh_levels  # refreshed, not rebuilt
    goals_before, goals_after = (np.asarray(t.env_params.pool.levels.goal)[0] for t in (new, after))
    assert not np.array_equal(goals_before, goals_after)
    assert np.all(np.asarray(after.env_params.pool.levels.stage)[0] == 3)


def test_a_move_to_a_stage_is_a_stage_switch_of_every_seed(tiny_program):
    """`trainer.make_stage_move` (what `init_stage=` does at an init_from start): each seed gets the whole
    pool rebuilt for the stage, the levels a curriculum switch would draw (`renew_pool`'s rebuild key),
    every episode restarted with zero carries and an armed sample, the curriculum's counts emptied;
    parameters, optimizer and update count stay bit for bit. A seed already in the stage is moved within
    it, its new pool drawn from the state's stage table as it is now, and a seed's move does not depend
    on the others'."""
    prog, _, _, (trained, _) = tiny_program
    move = trainer.make_stage_move(prog, trained)
    started = trained._replace(curriculum=trained.curriculum._replace(
        episodes=jnp.full_like(trained.curriculum.episodes, 9),
        successes=jnp.full_like(trained.curriculum.successes, 4)))
    moved = move(started, jnp.int32(3))
    assert np.all(np.asarray(started.env_params.stage) == 1)
    np.testing.assert_array_equal(np.asarray(moved.env_params.stage), [3, 3])
    levels = moved.env_params.pool.levels
    assert np.all(np.asarray(levels.stage) == 3) and np.all(np.asarray(levels.valid))
    assert np.all(np.asarray(moved.env_params.pool.cursor) == 0)
    assert np.all(np.asarray(moved.rollout.start)) and np.all(np.asarray(moved.rollout.env_state.step) == 0)
    assert np.all(np.asarray(moved.rollout.sample_armed)) and not np.any(np.asarray(moved.rollout.sampled))
    assert all(not np.any(np.asarray(x)) for x in jax.tree_util.tree_leaves(moved.rollout.carry))
    assert not np.any(np.asarray(moved.curriculum.episodes)) and not np.any(np.asarray(moved.curriculum.successes))
    for kept in ("params", "opt_state", "update", "hyper"):
        assert tree_equal(getattr(moved, kept), getattr(started, kept)), kept
    new_keys, old_keys = np.asarray(moved.key), np.asarray(started.key)
    assert all(not np.array_equal(new_keys[s], old_keys[s]) for s in range(SEEDS))  # the key moves on
    # As a switch in `renew_pool`: the seed's key splits into (next key, rebuild key, restart key), and a
    # pool built from the rebuild key (a level depends on its key alone) is the moved pool.
    builder = env_lib.pool_builder(prog.env.config)
    numbers = env_lib.level_numbers(_seed(started.env_params, 0))
    env_ids = jnp.arange(prog.cfg.num_envs)
    for s in range(SEEDS):
        next_key, rebuild_key, restart_key = jax.random.split(old_keys[s], 3)
        np.testing.assert_array_equal(new_keys[s], next_key)
        assert tree_equal(builder(rebuild_key, numbers, jnp.int32(3)).levels, _seed(levels, s))
        # Every episode reset from the restart key, as `ppo.initial_rollout_state` resets them.
        drawn = jitted.reset_level_ids(prog.env)(ppo.env_keys(restart_key, env_ids), _seed(moved.env_params, s))
        np.testing.assert_array_equal(np.asarray(moved.rollout.env_state.level_id)[s], np.asarray(drawn))
    # Every episode stands at the start of its level of the new pool.
    ids, starts = np.asarray(moved.rollout.env_state.level_id), np.asarray(levels.start)
    for s in range(SEEDS):
        np.testing.assert_array_equal(np.asarray(moved.rollout.env_state.pose)[s], starts[s][ids[s]])
    # Already in stage 3, with stage 3's unknown obstacles taken out of the table (as adopt_numbers puts a
    # changed config's table in): the pool is drawn anew from that table, every level without them.
    assert np.any(np.asarray(levels.occupied) != np.asarray(levels.known))  # the default table's unknown ones
    stages = moved.env_params.stages
    emptied = moved._replace(curriculum=started.curriculum, env_params=moved.env_params._replace(
        stages=stages._replace(unknown_static=stages.unknown_static.at[:, 2].set(0))))
    within = move(emptied, jnp.int32(3))
    np.testing.assert_array_equal(np.asarray(within.env_params.stage), [3, 3])
    np.testing.assert_array_equal(np.asarray(within.env_params.pool.levels.occupied),
                                  np.asarray(within.env_params.pool.levels.known))
    assert np.all(np.asarray(within.env_params.pool.levels.valid))
    assert np.all(np.asarray(within.rollout.start)) and np.all(np.asarray(within.rollout.env_state.step) == 0)
    assert not np.any(np.asarray(within.curriculum.episodes))
    for kept in ("params", "opt_state", "update", "hyper"):
        assert tree_equal(getattr(within, kept), getattr(emptied, kept)), kept
    # Seed 0 already in stage 3, seed 1 not: each moves as it did beside the other seed's own move.
    mixed = jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a[:1], b[1:]]), emptied, started)
    again = move(mixed, jnp.int32(3))
    assert tree_equal(_seed(again, 0), _seed(within, 0)) and tree_equal(_seed(again, 1), _seed(moved, 1))


# Every number the training state holds, changed: PPO, optimizer, curriculum, reward (its switches too),
# robot, episode, plan, the stage table, the map generator, the crowd and the network's input scale.
OTHER_NUMBERS = [
    "ppo.learning_rate=1e-3", "ppo.adam_eps=1e-6", "ppo.max_grad_norm=0.7", "ppo.gamma=0.95", "ppo.gae_lambda=0.9",
    "ppo.clip_epsilon=0.3", "ppo.entropy_coef=0.01", "ppo.value_coef=0.5", "ppo.reward_scale=0.5",
    "curriculum.start_stage=2", "curriculum.advance_success=0.7", "curriculum.min_episodes=7",
    "curriculum.step_back=true", "curriculum.step_back_success=0.5",
    "env.reward.goal=3.0", "env.reward.collision=-9.0", "env.reward.approach_closer=0.7",
    "env.reward.approach_farther=0.5", "env.reward.safe_distance=0.25", "env.reward.safe_distance_penalty=-1.0",
    "env.reward.time_cost=0.01", "env.reward.follow_plan=0.2", "env.reward.follow_plan_distance=0.6",
    "env.reward.follow_plan_heading=false", "env.reward.follow_plan_heading_points=3",
    "env.reward.approach_plan=0.3", "env.reward.approach_geodesic=true", "env.reward.abrupt_turn=0.002",
    "env.reward.gate_near_obstacles=true", "env.reward.gate_margin=0.1",
    "env.robot.v_min=0.1", "env.robot.v_max=0.8", "env.robot.omega_max=1.5", "env.robot.goal_radius=0.4",
    "env.robot.dt=0.2", "env.episode_steps=80", "env.plan.subgoal_lookahead=1.5", "env.plan.replan_distance=1.2",
    "env.stages.map_kind=[1,2,0,1,0,1,0]", "env.stages.size=[120,150,200,200,200,200,200]",
    "env.stages.known_static=[1,10,10,6,10,6,8]", "env.stages.unknown_static=[1,0,10,6,10,7,16]",
    "env.stages.dynamic=[1,0,0,0,10,13,16]", "env.stages.dynamic_speed_min=[0.2,0.3,0.3,0.3,0.3,0.3,0.3]",
    "env.stages.dynamic_speed_max=[0.5,0.6,0.6,0.6,0.6,0.6,0.6]",
    "env.stages.goal_distance_min=[2.5,3,4,4,4,4,4]", "env.stages.goal_distance_max=[8,11,15,15,15,15,15]",
    "env.stages.cluster_spread=[0.5,0,0,0,0,0,0]", "ppo.normalize_advantages=false", "env.robot.radius=0.25",
    "env.map.obstacle_radius_min=0.25", "env.map.obstacle_radius_max=0.5", "env.map.box_fraction=0.4",
    "env.map.wall_thickness=0.3", "env.map.door_width=1.2", "env.map.wall_jitter=0.1", "env.map.room_min=3.5",
    "env.map.mixed_room_fraction=0.6", "env.map.spawn_margin=0.25", "env.map.start_jitter=0.4",
    "env.map.spawn_clearance=0.55", "env.map.max_generation_attempts=12", "env.map.cluster_margin=0.25",
    "env.crowd.radius_min=0.25", "env.crowd.radius_max=0.35", "env.crowd.relaxation_time=0.6",
    "env.crowd.agent_strength=2.5", "env.crowd.agent_range=0.35", "env.crowd.wall_strength=3.5",
    "env.crowd.wall_range=0.25", "env.crowd.target_tolerance=0.35", "env.crowd.stuck_steps=80",
    "env.crowd.robot_clearance=1.2", "network.distance_scale=20.0"]
# Each of these number leaves changes (the episode length changes the pool reserve too); `eval_mode` is set
# by the evaluation, not by a config.
NOT_A_CONFIG_NUMBER = {".env_params.eval_mode"}
# Settings the training chunk does not read at all: the run's bookkeeping (`trainer.RUN_BOOKKEEPING`: where
# it writes, how long it runs, where it starts; a config's resume and init_* together only here) and the
# initial draws. Changed, the chunk is the same program too.
RUN_BOOKKEEPING = ["seed=4", "total_steps=99999", "checkpoint_every=3", "keep_checkpoints=2", "progress=bar",
                   "name=other", "runs_dir=elsewhere", "resume=runs/x", "init_from=runs/y", "init_stage=3",
                   "init_stream=5"]
NOT_IN_THE_CHUNK = [*RUN_BOOKKEEPING, "env.pool_seed=3", "network.initial_log_std=-1.0",
                    "network.actor_init_scale=0.02", "network.critic_init_scale=0.5"]
# Every other setting is compiled into the program, so changing it recompiles: array shapes, loop lengths and
# switches of the program's structure. Listed so that a new setting must be put in one of the classes: a
# number belongs in the state (OTHER_NUMBERS).
SHAPES_AND_STRUCTURE = {
    "agent", "env.agent", "env.stage", "preset", "num_seeds", "num_envs", "updates_per_chunk",
    "network.scan_groups", "network.scan_channels", "network.scan_features", "network.scan_encoder",
    "network.joint_features", "network.lstm_size", "network.head_size", "ppo.rollout_steps", "ppo.epochs",
    "ppo.num_minibatches", "ppo.anneal_learning_rate", "curriculum.refresh_levels", "env.pool_size",
    "env.laser.num_beams", "env.laser.max_march_iters", "env.laser.max_range", "env.map.resolution", "env.map.size",
    "env.map.max_static", "env.map.max_walls", "env.map.num_spawn_points", "env.map.num_clusters",
    "env.crowd.max_dynamic", "env.robot.clearance_range",
    "env.plan.max_points", "env.plan.num_waypoints", "env.plan.waypoint_spacing", "env.plan.search_window",
    "env.plan.search_behind", "env.plan.replan_cells_per_step"}


def test_every_setting_is_a_number_of_the_state_or_named_as_compiled_in():
    keys = lambda args: {a.split("=", 1)[0] for a in args}  # noqa: E731
    classes = [keys(OTHER_NUMBERS), keys(NOT_IN_THE_CHUNK), SHAPES_AND_STRUCTURE]
    every = {key for key, _, _ in cli.describe(TrainConfig)}
    assert sum(map(len, classes)) == len(set().union(*classes))  # each setting in one class
    assert set().union(*classes) == every, (every - set().union(*classes), set().union(*classes) - every)


def _changed_numbers(a, b) -> set[str]:
    """Paths of the leaves where two number trees differ."""
    return {jax.tree_util.keystr(path) for (path, x), y in zip(jax.tree_util.tree_leaves_with_path(a),
                                                                  jax.tree_util.tree_leaves(b))
            if np.any(np.asarray(x) != np.asarray(y))}


def test_a_changed_number_reuses_the_compiled_chunk(tiny_program):
    """The training chunk reads the config's numbers from the state: a config that differs from TINY in
    numbers of every kind (and in every setting the chunk does not read) lowers to the same program (so its
    run finds the chunk in the XLA cache)."""
    prog, state, chunk, _ = tiny_program
    cfg = validate(cli.parse(TrainConfig, [*TINY, *OTHER_NUMBERS, *NOT_IN_THE_CHUNK]).with_env_resolved(),
                   jax.device_count())
    other_prog = trainer.make_program(cfg)
    init, numbers = trainer.init_program(other_prog)
    keys = jax.vmap(jax.random.PRNGKey)(np.arange(SEEDS))
    other_state = jax.eval_shape(init, keys, jax.eval_shape(lambda k: trainer.build_pools(other_prog, k), keys),
                                 numbers)
    base_numbers = trainer.init_numbers(prog)
    every_leaf = {jax.tree_util.keystr(path) for path, _ in jax.tree_util.tree_leaves_with_path(base_numbers)}
    assert _changed_numbers(base_numbers, numbers) == every_leaf - NOT_A_CONFIG_NUMBER
    other_chunk = trainer.make_chunk(other_prog, other_state)
    assert other_chunk is not chunk  # other numbers: a program of its own, traced for this comparison
    assert other_chunk.lower(other_state).as_text() == chunk.lower(state).as_text()


def test_runs_that_differ_in_bookkeeping_only_share_their_programs(tiny_program):
    """Configs that differ in `trainer.RUN_BOOKKEEPING` only (every such setting changed; the test above
    shows that the chunk does not read them) get the jitted chunk, init and stage move already made, so a
    second run in the process traces nothing again; other numbers or another shape get programs of their
    own, and an annealed run's length stays compiled in."""
    prog, state, chunk, _ = tiny_program
    assert {a.split("=", 1)[0] for a in RUN_BOOKKEEPING} == set(trainer.RUN_BOOKKEEPING)

    def program(args):
        return trainer.make_program(validate(cli.parse(TrainConfig, [*TINY, *args]).with_env_resolved(),
                                             jax.device_count()))

    other = program(RUN_BOOKKEEPING)
    assert trainer.program_key(other.cfg) == trainer.program_key(prog.cfg) and other.cfg != prog.cfg
    assert trainer.make_chunk(other, state) is chunk
    assert trainer.init_program(other)[0] is trainer.init_program(prog)[0]
    assert trainer.make_stage_move(other, state) is trainer.make_stage_move(prog, state)
    for args in (["ppo.gamma=0.95"], ["ppo.epochs=2"]):
        assert trainer.init_program(program(args))[0] is not trainer.init_program(prog)[0], args
    annealed = [trainer.program_key(program(["ppo.anneal_learning_rate=true", f"total_steps={steps}"]).cfg)
                for steps in (4096, 8192)]
    assert annealed[0] != annealed[1]


def test_adopting_a_configs_numbers_keeps_everything_learnt_or_drawn(tiny_program):
    """`trainer.adopt_numbers` (what `init_from` does to the restored state): a trained state takes every
    number of a config that differs from TINY in numbers of every kind, and keeps its parameters, Adam
    moments, environments, stage, level pool, curriculum sample, key and update count bit for bit; with
    TINY's own config it returns the state unchanged."""
    prog, _, _, (trained, _) = tiny_program
    assert tree_equal(trainer.adopt_numbers(prog, trained), trained)
    cfg = validate(cli.parse(TrainConfig, [*TINY, *OTHER_NUMBERS]).with_env_resolved(), jax.device_count())
    other_prog = trainer.make_program(cfg)
    adopted = trainer.adopt_numbers(other_prog, trained)
    numbers = trainer.init_numbers(other_prog)
    for seed in range(SEEDS):
        got = _seed(adopted, seed)
        assert _changed_numbers(got.env_params._replace(pool=None, stage=None),
                                numbers.env_params._replace(pool=None, stage=None)) == set()
        assert _changed_numbers(got.hyper, numbers.hyper) == set()
        assert _changed_numbers(got.opt_state.hyperparams, numbers.optimizer) == set()
    kept = lambda ts: (ts.params, ts.opt_state._replace(hyperparams=None), ts.rollout, ts.env_params.pool,  # noqa: E731
                       ts.env_params.stage, ts.curriculum, ts.key, ts.update)
    assert tree_equal(kept(adopted), kept(trained))
    assert not tree_equal(adopted.env_params.reward, trained.env_params.reward)


def _short_episodes_one_per_env(prog, state, steps: int):
    """`state` with episodes cut to `steps` steps and a curriculum sample of one episode per environment
    (both numbers of the state, so the same program)."""
    return state._replace(
        env_params=state.env_params._replace(max_steps=jnp.full_like(state.env_params.max_steps, steps)),
        hyper=state.hyper._replace(curriculum=state.hyper.curriculum._replace(
            min_episodes=jnp.full_like(state.hyper.curriculum.min_episodes, prog.cfg.num_envs))))


def test_a_complete_sample_without_success_keeps_the_stage(tiny_program):
    """Episodes cut to 4 steps, which time out before any goal, and a sample of one episode per
    environment (both numbers of the state, so the same program): every update completes a sample
    with no success, a decision is made, and the stage stays."""
    prog, state, chunk, _ = tiny_program
    short = _short_episodes_one_per_env(prog, state, 4)
    new, metrics = chunk(short)
    assert np.all(np.asarray(metrics["episodes"]) >= prog.cfg.num_envs)
    assert np.all(np.asarray(metrics["successes"]) == 0)
    # each update's sample is one whole episode per environment (each starts and ends within the rollout)
    assert np.all(np.asarray(metrics["sample_episodes"]) == prog.cfg.num_envs)
    assert np.all(np.asarray(new.curriculum.episodes) == 0)  # the last update's sample was decided, restarted
    np.testing.assert_array_equal(np.asarray(metrics["next_stage"]), np.asarray(metrics["stage"]))
    assert np.all(np.asarray(new.env_params.stage) == 1)


def test_a_decision_arms_only_episodes_that_start_after_it(tiny_program):
    """The fair sample: at a decision only the environments whose episode starts right then are armed
    (an episode already running would be counted with its head start, a bias towards long episodes).
    Episodes of 6 steps against rollouts of 16 end mid-rollout, so some run across each decision; half
    the environments start 4 steps into theirs, so that (collisions aside) their episodes start at the
    end of the chunk's 32 steps and the others' do not."""
    prog, state, chunk, _ = tiny_program
    short = _short_episodes_one_per_env(prog, state, 6)
    env_state = short.rollout.env_state
    head_start = jnp.where(jnp.arange(prog.cfg.num_envs) % 2 == 1, 4, 0).astype(env_state.step.dtype)
    short = short._replace(rollout=short.rollout._replace(
        env_state=env_state._replace(step=jnp.broadcast_to(head_start, env_state.step.shape))))
    # Placed as the chunk's outputs are: a new array without the state's sharding is another input
    # signature to jit, which would trace and compile the chunk again (~1 min on a slow 2-core VM).
    new, metrics = chunk(jax.device_put(short, trainer.state_shardings(prog, short)))
    assert np.all(np.asarray(metrics["sample_episodes"]) == prog.cfg.num_envs)  # a decision every update
    start = np.asarray(new.rollout.start)
    assert start.any() and not start.all()
    np.testing.assert_array_equal(np.asarray(new.rollout.sample_armed), start)


def test_training_starts_in_curriculum_start_stage():
    cfg = validate(cli.parse(TrainConfig, [*TINY, "curriculum.start_stage=3"]).with_env_resolved(), jax.device_count())
    state = trainer.make_init(trainer.make_program(cfg))(jax.vmap(jax.random.PRNGKey)(np.arange(SEEDS)))
    assert np.all(np.asarray(state.env_params.stage) == 3)
    assert np.all(np.asarray(state.env_params.pool.levels.stage) == 3)


def test_the_pool_refreshes_round_robin_and_never_under_a_running_episode(tiny_program):
    prog, state, chunk, (new, metrics) = tiny_program
    assert np.all(np.asarray(metrics["next_stage"]) == 1)
    refresh = prog.cfg.curriculum.refresh_levels
    assert int(new.env_params.pool.cursor[0]) == 2 * refresh  # two updates
    old_goal = np.asarray(state.env_params.pool.levels.goal[0])
    new_goal = np.asarray(new.env_params.pool.levels.goal[0])
    assert not np.allclose(old_goal[: 2 * refresh], new_goal[: 2 * refresh])  # slots 0, 1 are fresh levels
    np.testing.assert_array_equal(old_goal[2 * refresh:], new_goal[2 * refresh:])  # the rest untouched
    # The first resets (cursor 0) skip the `reserve` slots next in line, so the episodes still running
    # from them (all 2 x 16 steps of the chunk: episodes last 64) are on levels the refresh left alone.
    reserve, size = prog.cfg.pool_reserve(), prog.cfg.env.pool_size
    assert 2 * refresh <= reserve < size
    first = np.asarray(state.rollout.env_state.level_id)
    assert set(first.ravel().tolist()) <= set(range(reserve, size))
    running = np.asarray(new.rollout.env_state.step) == 2 * prog.cfg.ppo.rollout_steps
    assert running.any()
    np.testing.assert_array_equal(np.asarray(new.rollout.env_state.level_id)[running], first[running])


def test_metric_and_stage_rows_put_each_count_in_its_column():
    """A hand-made chunk of metrics (two seeds x two updates, [S, K] arrays as the trainer returns them)
    gives the rows of metrics.csv and stage_history.csv worked out by hand: rates per finished episode
    (NaN without one), reward terms and re-plans per environment step (N x T per update), the update
    counted on from the chunk's first and the seed from the config's."""
    from holonav_jax.rewards import TERMS

    cfg = dataclasses.replace(TrainConfig(), seed=3, num_envs=8, ppo=PPOConfig(rollout_steps=4))  # 32 steps per update
    losses = ("loss", "policy_loss", "value_loss", "entropy", "approx_kl", "clip_fraction", "grad_norm")
    metrics = {
        "episodes": [[10, 0], [4, 5]], "successes": [[7, 0], [1, 5]], "collisions": [[2, 0], [2, 0]],
        "timeouts": [[1, 0], [1, 0]], "return_sum": [[30.0, 0.0], [-8.0, 10.0]],
        "length_sum": [[400, 0], [100, 50]], "replans": [[16, 0], [8, 4]],
        "stage": [[1, 1], [2, 2]], "next_stage": [[1, 2], [2, 2]],
        **{f"reward_{t}": [[64.0 * (i + 1), 0.0], [-32.0, 16.0]] for i, t in enumerate(TERMS)},
        **{name: [[0.5 + i, 0.0], [0.0, 0.0]] for i, name in enumerate(losses)},
    }
    metrics = {name: np.asarray(value, np.float32) for name, value in metrics.items()}
    rows = train.metric_rows(cfg, metrics, first_update=40, steps_per_s=123.0)
    assert [(r["seed"], r["update"], r["env_steps"], r["stage"], r["episodes"]) for r in rows] == [
        (3, 41, 41 * 32, 1, 10), (3, 42, 42 * 32, 1, 0), (4, 41, 41 * 32, 2, 4), (4, 42, 42 * 32, 2, 5)]
    first = rows[0]
    assert (first["success_rate"], first["collision_rate"], first["timeout_rate"]) == pytest.approx((0.7, 0.2, 0.1))
    assert (first["mean_return"], first["mean_length"], first["replans_per_step"]) == pytest.approx((3.0, 40.0, 0.5))
    assert [first[f"reward_{t}"] for t in TERMS] == pytest.approx([2.0 * (i + 1) for i in range(len(TERMS))])
    assert [first[name] for name in losses] == pytest.approx([0.5 + i for i in range(len(losses))])
    assert first["steps_per_s"] == 123.0
    assert all(np.isnan(rows[1][f"{kind}_rate"]) for kind in ("success", "collision", "timeout"))
    third = rows[2]
    assert (third["success_rate"], third["mean_return"], third["reward_goal"]) == pytest.approx((0.25, -2.0, -1.0))
    assert train.stage_rows(cfg, metrics, first_update=40) == [
        {"seed": 3, "update": 42, "env_steps": 42 * 32, "from_stage": 1, "to_stage": 2}]


def test_an_update_hands_gae_its_own_discounts_and_replays_from_the_rollout_s_first_carry(tiny_program,
                                                                                         monkeypatch):
    """Traced, not compiled (`jax.eval_shape` of a one-device shard_map): `trainer.update` gives
    GAE the state's discount and lambda (set to 0.9 and 0.5, so a swap shows) and replays the PPO epochs
    from the LSTM carry the rollout started with (the state's), not the one it ended with."""
    prog, state, _, _ = tiny_program
    one = jax.tree_util.tree_map(jnp.asarray, _seed(state, 0))
    ts = one._replace(hyper=one.hyper._replace(ppo=one.hyper.ppo._replace(gamma=jnp.float32(0.9),
                                                                          gae_lambda=jnp.float32(0.5))))
    seen = {}
    gae, update_epochs = ppo.gae, ppo.update_epochs

    def recording_gae(rewards, values, dones, last_value, gamma, lam):
        seen["gamma"], seen["lambda"] = gamma, lam
        return gae(rewards, values, dones, last_value, gamma, lam)

    def recording_epochs(network, optimizer, params, net_hyper, opt_state, initial_carry, *args, **kwargs):
        seen["carry"] = initial_carry
        return update_epochs(network, optimizer, params, net_hyper, opt_state, initial_carry, *args, **kwargs)

    monkeypatch.setattr(ppo, "gae", recording_gae)
    monkeypatch.setattr(ppo, "update_epochs", recording_epochs)
    from jax.sharding import Mesh, PartitionSpec

    def traced(_):
        rollout = ppo._per_device(ts.rollout, trainer.ENV_AXIS)  # per-device data, as make_chunk's shard_map has it
        seen["rollout carry"] = rollout.carry
        trainer.update(prog, ts._replace(rollout=rollout))
        return jnp.zeros(())

    one_device = Mesh(np.asarray(jax.devices()[:1]), (trainer.ENV_AXIS,))
    jax.eval_shape(jax.shard_map(traced, mesh=one_device, in_specs=PartitionSpec(), out_specs=PartitionSpec()),
                   jnp.zeros(()))
    assert (float(seen["gamma"]), float(seen["lambda"])) == pytest.approx((0.9, 0.5))
    assert seen["carry"] is seen["rollout carry"]


def test_step_back_threshold_is_checked_only_when_step_back_is_on():
    lenient = ["curriculum.advance_success=0.5"]  # below the default step_back_success (0.6), which is unused
    validate(cli.parse(TrainConfig, lenient).with_env_resolved())
    with pytest.raises(ValueError, match="curriculum.step_back_success"):
        validate(cli.parse(TrainConfig, [*lenient, "curriculum.step_back=true"]).with_env_resolved())


def test_resume_cannot_change_the_length_of_an_annealed_run(tmp_path):
    cfg = cli.parse(TrainConfig, ["ppo.anneal_learning_rate=true", "total_steps=4096"]).with_env_resolved()
    (tmp_path / train.CONFIG_FILE).write_text(cli.to_yaml(cfg))
    with pytest.raises(cli.UsageError, match="total_steps"):
        train.resolve([f"resume={tmp_path}", "total_steps=8192"], 1)
    assert train.resolve([f"resume={tmp_path}", "total_steps=4096"], 1)[0].total_steps == 4096


def test_resume_accepts_only_the_length_and_the_progress(tmp_path):
    (tmp_path / train.CONFIG_FILE).write_text(cli.to_yaml(TrainConfig().with_env_resolved()))
    for args, key in ((["num_envs=64"], "num_envs"), (["ppo.learning_rate=1e-3"], "ppo.learning_rate")):
        with pytest.raises(cli.UsageError, match=f"{key}: cannot change when resuming"):
            train.resolve([f"resume={tmp_path}", *args], 1)
    assert train.resolve([f"resume={tmp_path}", "progress=log"], 1)[0].progress == "log"
    with pytest.raises(cli.UsageError, match="env.agent"):
        train.resolve(["env.agent=2", f"runs_dir={tmp_path}"], 1)


def test_a_saved_config_resumes_with_its_strings_as_they_were(tmp_path):
    """A name or folder with quotes, commas or '=' in it reads back unchanged (it once broke the resume)."""
    odd = "it's a=b, [c]"
    cfg = cli.parse(TrainConfig, ["total_steps=4096"]).with_env_resolved()
    saved = dataclasses.replace(cfg, name=odd, runs_dir=f"{tmp_path}/'x'")
    (tmp_path / train.CONFIG_FILE).write_text(cli.to_yaml(saved))
    resumed = train.resolve([f"resume={tmp_path}"], 1)[0]
    assert (resumed.name, resumed.runs_dir) == (odd, f"{tmp_path}/'x'")


def test_init_from_an_annealed_run_keeps_its_optimizer_steps_per_update(tmp_path):
    """The annealing schedule's position is the optimizer's step count, which the new run takes over:
    other epochs or minibatches would move it (with 1 epoch of 3, a run branched at 40 % of its updates
    would train at a rate of 0). Without annealing they may change."""
    for anneal in (True, False):
        source = tmp_path / f"source_{anneal}"
        source.mkdir()
        cfg = cli.parse(TrainConfig, [f"ppo.anneal_learning_rate={anneal}"]).with_env_resolved()
        (source / train.CONFIG_FILE).write_text(cli.to_yaml(cfg))
        start = [f"init_from={source}", "name=branch", f"runs_dir={tmp_path}"]
        for arg, key in (("ppo.epochs=1", "ppo.epochs"), ("ppo.num_minibatches=8", "ppo.num_minibatches")):
            if anneal:
                with pytest.raises(cli.UsageError, match=f"{key}: cannot change with init_from .*optimizer steps"):
                    train.resolve([*start, arg], 1)
            else:
                assert str(_flatten_value(train.resolve([*start, arg], 1)[0], key)) == arg.split("=")[1]
        assert train.resolve([*start, "ppo.learning_rate=1e-4"], 1)[0].ppo.learning_rate == 1e-4


def _flatten_value(cfg, key):
    for part in key.split("."):
        cfg = getattr(cfg, part)
    return cfg


def test_csv_log_drops_a_row_cut_short_by_a_kill(tmp_path):
    path = tmp_path / "metrics.csv"
    log = train.CsvLog(path, ["seed", "update", "loss"], None)
    log.append([{"seed": 0, "update": u, "loss": u / 10} for u in (1, 2)])
    for partial in ("0", "0,1", "0,3,0.3,extra"):  # a kill in the middle of the next row (update 3 or 17)
        with path.open("a") as f:
            f.write(partial)
        train.CsvLog(path, ["seed", "update", "loss"], keep_until_update=2)
        assert [(r["update"], r["loss"]) for r in csv.DictReader(path.open())] == [("1", "0.1"), ("2", "0.2")]


def test_whole_rows_leave_out_rows_cut_short(tmp_path):
    """A last line without its line break is cut short even with every column (its number may be cut);
    so are rows with fewer or more fields, or an update that is not a whole number."""
    from holonav_jax.run_csv import read_whole_rows

    path = tmp_path / "metrics.csv"
    for text, updates, cut in [("seed,update,loss\r\n0,1,0.1\r\n0,2,0.25\r\n", ["1", "2"], 0),
                               ("seed,update,loss\r\n0,1,0.1\r\n0,2,0.2", ["1"], 1),
                               ("seed,update,loss\r\n0,1,0.1\r\n0,2\r\n0,3,0.3,4\r\n", ["1"], 2),
                               ("seed,update,loss\r\n0,1.5,0.1\r\n", [], 1),
                               ("seed,update,loss\r\n", [], 0), ("seed,upd", [], 0), ("", [], 0)]:
        path.write_bytes(text.encode())
        got = read_whole_rows(path)
        assert ([r["update"] for r in got.rows], got.cut_short) == (updates, cut), text
        assert got.columns == (["seed", "update", "loss"] if "\n" in text else [])


def test_csv_log_drops_the_rows_past_the_checkpoint_on_resume(tmp_path):
    path = tmp_path / "metrics.csv"
    log = train.CsvLog(path, ["seed", "update", "loss"], None)
    log.append([{"seed": s, "update": u, "loss": u / 10} for u in range(1, 7) for s in (0, 1)])
    resumed = train.CsvLog(path, ["seed", "update", "loss"], keep_until_update=4)  # the checkpoint at 4
    resumed.append([{"seed": 0, "update": 5, "loss": 9.0}])
    rows = list(csv.DictReader(path.open()))
    kept = [(str(s), str(u)) for u in range(1, 5) for s in (0, 1)]
    assert [(r["seed"], r["update"]) for r in rows] == [*kept, ("0", "5")]
    assert rows[-1]["loss"] == "9.0"


def test_learning_rate_annealing_decays_linearly_to_zero_over_the_run():
    cfg = PPOConfig(anneal_learning_rate=True, learning_rate=1e-3, epochs=2, num_minibatches=3)
    optimizer = ppo.make_optimizer(cfg, num_updates=5)  # 5 x 2 x 3 = 30 optimizer steps
    params = {"w": jnp.ones(3)}
    state = optimizer.init(params)
    rates = []
    for _ in range(31):
        _, state = optimizer.update({"w": jnp.ones(3)}, state, params)
        rates.append(float(state.hyperparams["learning_rate"]))
    np.testing.assert_allclose(rates[:3], [1e-3, 1e-3 * 29 / 30, 1e-3 * 28 / 30], rtol=1e-5)
    assert rates[29] == pytest.approx(1e-3 / 30, rel=1e-4) and rates[30] == 0.0
    assert float(ppo.make_optimizer(PPOConfig(), 5).init(params).hyperparams["adam_eps"]) == pytest.approx(1e-5)


def test_checkpoints_keep_the_last_few(tmp_path):
    from holonav_jax import checkpoint
    store = checkpoint.Store(tmp_path / "checkpoints", keep=3)
    for step in range(1, 6):
        store.save(step, {"x": jnp.full(2, float(step))})
    assert sorted(int(p.name) for p in (tmp_path / "checkpoints").glob("[0-9]*")) == [3, 4, 5]
    assert store.latest_step() == 5
    restored = store.restore_latest({"x": jax.ShapeDtypeStruct((2,), jnp.float32)},
                                    {"x": jax.sharding.SingleDeviceSharding(jax.devices()[0])})
    np.testing.assert_array_equal(restored["x"], [5.0, 5.0])
    store.close()


def test_a_checkpoint_that_does_not_fit_names_its_arrays_before_restoring(tmp_path):
    """A checkpoint whose arrays differ in shape or dtype from the wanted state is refused from its
    metadata, naming each differing leaf by its path (attribute, dict key, list index), and nothing else."""
    from typing import NamedTuple

    from holonav_jax import checkpoint

    class Inner(NamedTuple):
        pose: jax.Array
        count: jax.Array

    saved = {"env": Inner(jnp.zeros((4, 3)), jnp.zeros(4, jnp.int32)), "layers": [jnp.ones(2), jnp.ones(5)]}
    store = checkpoint.Store(tmp_path / "checkpoints", keep=2)
    store.save(7, saved)
    device = jax.sharding.SingleDeviceSharding(jax.devices()[0])
    abstract = jax.tree_util.tree_map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype), saved)
    shardings = jax.tree_util.tree_map(lambda _: device, saved)
    assert store.misfitting_leaves(7, abstract) == []
    assert tree_equal(store.restore(7, abstract, shardings), saved)

    wanted = {"env": Inner(jax.ShapeDtypeStruct((8, 3), jnp.float32), jax.ShapeDtypeStruct((4,), jnp.float32)),
              "layers": [jax.ShapeDtypeStruct((2,), jnp.float32), jax.ShapeDtypeStruct((6,), jnp.float32)]}
    assert store.misfitting_leaves(7, wanted) == [
        "env.pose: (4, 3) float32 in the checkpoint, (8, 3) float32 wanted",
        "env.count: (4,) int32 in the checkpoint, (4,) float32 wanted",
        "layers.1: (5,) float32 in the checkpoint, (6,) float32 wanted"]
    with pytest.raises(checkpoint.CheckpointError, match=r"3 arrays differ in shape or dtype \(env\.pose: "):
        store.restore(7, wanted, shardings)
    store.close()


# Numbers that joined the training state after checkpoints had been written (they were compiled in).
NUMBERS_OLDER_CHECKPOINTS_LACK = ("env_params.map", "env_params.crowd", "env_params.robot.radius",
                                  "hyper.ppo.normalize_advantages", "opt_state.hyperparams.adam_eps", "hyper.network")


def test_a_checkpoint_written_before_numbers_joined_the_state_restores_with_the_configs(tiny_program, tmp_path):
    """A checkpoint as older code wrote it, without the numbers it compiled in, restores to the state with
    those numbers taken from the config (`trainer.number_leaves`), bit for bit; without them it is refused
    as another structure, and so is one that lacks anything but config numbers."""
    import orbax.checkpoint as ocp

    from holonav_jax import checkpoint

    prog, _, _, (trained, _) = tiny_program
    store = checkpoint.Store(tmp_path / "checkpoints", keep=3)
    store.save(1, trained)
    own = ocp.StandardCheckpointHandler().metadata(store.directory / "1" / checkpoint.ITEM).tree
    values = {checkpoint.leaf_name(path): x for path, x in jax.tree_util.tree_leaves_with_path(trained)}

    def written_without(names):
        older = jax.tree_util.tree_map(lambda leaf: values[leaf.name], own)
        for name in names:
            *parents, last = name.split(".")
            node = older
            for part in parents:
                node = node[part]
            del node[last]
        return older

    store.save(2, written_without(NUMBERS_OLDER_CHECKPOINTS_LACK))
    store.save(3, written_without([*NUMBERS_OLDER_CHECKPOINTS_LACK, "curriculum.episodes"]))
    abstract = jax.eval_shape(lambda: trained)
    shardings = trainer.state_shardings(prog, abstract)
    lacking = trainer.number_leaves(prog, SEEDS)
    assert {"env_params.map.door_width", "env_params.crowd.stuck_steps", "hyper.ppo.normalize_advantages",
            "opt_state.hyperparams.learning_rate", "env_params.stages.size",
            "hyper.network.distance_scale"} <= lacking.keys()
    assert not any(".pool." in name or name == "env_params.stage" for name in lacking)  # drawn, not configured
    assert tree_equal(store.restore(2, abstract, shardings, lacking), trained)
    with pytest.raises(checkpoint.CheckpointError, match="another structure"):
        store.restore(2, abstract, shardings)
    with pytest.raises(checkpoint.CheckpointError, match="another structure"):
        store.restore(2, abstract, shardings,
                      {k: v for k, v in lacking.items() if not k.startswith("env_params.crowd.")})
    with pytest.raises(checkpoint.CheckpointError, match="another structure"):
        store.restore(3, abstract, shardings, lacking)
    store.close()


def test_pool_reserve_must_fit_the_pool():
    with pytest.raises(ValueError, match="curriculum.refresh_levels"):
        validate(cli.parse(TrainConfig, ["curriculum.refresh_levels=4", "env.pool_size=16"]).with_env_resolved())


# ------------------------------------------------------------------------------------------ bad input
@pytest.mark.parametrize("args, key", [
    (["bogus=1"], "bogus"),
    (["num_envs=many"], "num_envs"),
    (["agent=7"], "agent"),
    (["num_envs=10", "ppo.num_minibatches=4"], "ppo.num_minibatches"),
    (["ppo.learning_rate=-1"], "ppo.learning_rate"),
    (["network.scan_groups=[7,3]"], "network.scan_groups"),
    (["preset=tpu"], "preset"),
    (["agent"], "agent"),
    (["ppo.clip_epsilon=50"], "ppo.clip_epsilon"),
    (["ppo.entropy_coef=-0.1"], "ppo.entropy_coef"),
    (["network.distance_scale=0"], "network.distance_scale"),
    (["env.crowd.relaxation_time=0"], "env.crowd.relaxation_time"),
    (["env.robot.radius=0"], "env.robot.radius"),
    (["env.plan.subgoal_lookahead=5"], "env.plan.subgoal_lookahead"),
    (["env.reward.follow_plan_heading_points=-1"], "env.reward.follow_plan_heading_points"),
    (["network.scan_groups=[0,3]", "network.scan_channels=[16,32]"], "network.scan_groups"),
    (["network.scan_channels=[0,32]"], "network.scan_channels"),
    (["ppo.adam_eps=0"], "ppo.adam_eps"),
    (["curriculum.step_back=true", "curriculum.step_back_success=0.9"], "curriculum.step_back_success"),
    (["network.scan_groups=[8,3.5]"], "network.scan_groups: cannot use '[8,3.5]'"),  # a bad element of a list
    (["seed=1", "env.stages.size=[a,b,c,d,e,f,g]"], "env.stages.size: cannot use"),
    (["env.reward.approach_closer=nan"], "env.reward.approach_closer: must be a finite number"),
    (["env.robot.clearance_range=inf"], "env.robot.clearance_range: must be a finite number"),  # was OverflowError
    (["env.stages.cluster_spread=[0,0,0,0,0,0,nan]"], "env.stages.cluster_spread[6]: must be a finite number"),
    (["env.map.max_walls=0"], "env.map.max_walls"),
    (["env.map.num_clusters=0"], "env.map.num_clusters"),
    (["num_envs=["], "num_envs: cannot read '['"),  # YAML's own error, not OmegaConf's
    (["ppo.learning_rate=@x"], "ppo.learning_rate: cannot read '@x'"),
    (["name=a/b"], "name: must be a folder name"),
    (["name=.."], "name: "),
    (["name=."], "name: must be a folder name"),  # not "runs_dir/. exists"
    (["name=" + "a" * 300], "name: File name too long"),
    (["seed=-1"], "seed: must be in 0..4294967295"),
    (["num_seeds=2", "seed=4294967295"], "seed: must be in 0..4294967294"),  # seed + 1 would wrap to seed 0
    (["env.robot.goal_radius=2"], "env.robot.goal_radius"),  # stage 1's starts are 2 m from the goal
    (["env.robot.v_max=4"], "env.robot.v_max: 0.4 m a step"),  # longer than the 0.3 m radius
    (["env.robot.v_min=-3.5"], "env.robot.v_min: 0.35 m a step"),
    (["env.laser.max_range=0.3"], "env.laser.max_range"),
    (["env.laser.max_march_iters=15"], "env.laser.max_march_iters"),
    (["env.episode_steps=30"], "env.episode_steps"),  # 3 m at 1 m/s; stages 3-7 start 4 m from the goal
    (["env.crowd.robot_clearance=0.5"], "env.crowd.robot_clearance"),
    (["env.stages.dynamic_speed_max=[0.6,0.6,0.6,0.6,0.6,0.6,4]"], "env.stages.dynamic_speed_max[7]"),
    (["env.laser.num_beams=7"], "env.laser.num_beams (7)"),
    (["init_stage=3"], "init_stage: only with init_from"),
    (["init_stream=3"], "init_stream: only with init_from"),
])
def test_bad_cli_input_exits_2_naming_the_key(args, key, tmp_path, capsys):
    assert train.main([*args, f"runs_dir={tmp_path}"]) == 2
    err = capsys.readouterr().err
    assert key in err
    assert not any(tmp_path.iterdir())  # nothing was written


def test_a_runs_dir_where_no_folder_can_be_made_exits_2(capsys):
    """/proc takes no new folders, whatever the permissions say (to root they say yes)."""
    assert train.main(["runs_dir=/proc/holonav_runs", "name=x"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: runs_dir: ") and "/proc" in err


def test_a_run_folder_made_meanwhile_is_refused_not_a_traceback(tmp_path):
    """Two runs of one name started together both pass the command line's check; the second to make the
    folder is refused, naming the key, and leaves the first one's folder alone."""
    run_dir = tmp_path / "race"
    assert train._make_run_folder(run_dir) is None and run_dir.is_dir()
    (run_dir / "config.yaml").write_text("the first run's")
    problem = train._make_run_folder(run_dir)
    assert problem.startswith(f"name: run folder {run_dir} was made meanwhile")
    assert (run_dir / "config.yaml").read_text() == "the first run's"
    assert train._make_run_folder(Path("/proc/holonav_race")).startswith("runs_dir: cannot make /proc/holonav_race")


def test_string_settings_keep_the_text_typed():
    """YAML reads no / off as False, 1e3 as 1000.0 and 0x10 as 16: a run named `no` was a folder `False`."""
    cfg = cli.parse(TrainConfig, ["name=no", "runs_dir=1e3", "init_from=0x10", "resume=@x,y", "progress='log'"])
    assert (cfg.name, cfg.runs_dir, cfg.init_from, cfg.resume, cfg.progress) == ("no", "1e3", "0x10", "@x,y", "log")
    assert cli.parse(TrainConfig, ["name=off"], defaults=cfg).name == "off"  # onto a saved run's config
    assert cli.from_yaml(TrainConfig, cli.to_yaml(cfg)).name == "no"  # and back from its config.yaml
    assert cli.parse(TrainConfig, ["num_envs=0x10"]).num_envs == 16  # numbers are still read as YAML


def _float_settings(node, prefix=""):
    """(dotted key, index or None) of every float setting of a config dataclass, tuple entries included."""
    for f in dataclasses.fields(node):
        value = getattr(node, f.name)
        if dataclasses.is_dataclass(value):
            yield from _float_settings(value, f"{prefix}{f.name}.")
        elif isinstance(value, float):
            yield f"{prefix}{f.name}", None
        elif isinstance(value, tuple) and value and isinstance(value[0], float):
            yield f"{prefix}{f.name}", len(value) - 1


def _get_setting(cfg, key: str):
    for name in key.split("."):
        cfg = getattr(cfg, name)
    return cfg


def _replace_setting(cfg, key: str, value):
    head, _, rest = key.partition(".")
    if not rest:
        return dataclasses.replace(cfg, **{head: value})
    return dataclasses.replace(cfg, **{head: _replace_setting(getattr(cfg, head), rest, value)})


def test_every_float_setting_refuses_nan_and_inf_naming_it():
    """A comparison with nan is false, so range checks alone let it through (a nan reward weight trained
    until the loss went non-finite); every float setting, each tuple's last entry too, is checked."""
    base = TrainConfig().with_env_resolved()
    settings = list(_float_settings(base))
    assert len(settings) > 60 and ("env.reward.goal", None) in settings and ("ppo.gamma", None) in settings
    for key, index in settings:
        for bad in (float("nan"), float("inf"), -float("inf")):
            value = bad if index is None else (*_get_setting(base, key)[:index], bad)
            with pytest.raises(ValueError) as err:
                validate(_replace_setting(base, key, value))
            name = key if index is None else f"{key}[{index}]"
            assert str(err.value) == f"{name}: must be a finite number, got {bad}", key


def test_a_runs_dir_that_is_a_file_exits_2_before_anything_is_built(tmp_path, capsys):
    afile = tmp_path / "notes.txt"
    afile.write_text("keep me")
    assert train.main(["agent=1", f"runs_dir={afile}"]) == 2
    assert f"runs_dir: {afile} is a file, not a folder" in capsys.readouterr().err
    assert afile.read_text() == "keep me"


def test_help_lists_every_key_with_its_default(capsys):
    assert train.main(["--help"]) == 0
    out = capsys.readouterr().out
    for key in ("agent", "num_envs", "ppo.clip_epsilon", "curriculum.advance_success", "env.laser.num_beams"):
        assert key in out
    assert "0.22" in out  # the clip default


def test_resume_of_a_folder_that_is_not_a_run(tmp_path, capsys):
    assert train.main([f"resume={tmp_path / 'nothing'}"]) == 2
    assert "not a run folder" in capsys.readouterr().err
    logs_only = tmp_path / "logs"  # a run's logs without its checkpoints (docs/runs/<name>)
    logs_only.mkdir()
    (logs_only / train.CONFIG_FILE).write_text(cli.to_yaml(TrainConfig().with_env_resolved()))
    assert train.main([f"resume={logs_only}"]) == 2
    assert f"resume: no checkpoint in {logs_only / train.CHECKPOINT_DIR}" in capsys.readouterr().err
    assert [p.name for p in logs_only.iterdir()] == [train.CONFIG_FILE]  # not even the lock file was written


# ------------------------------------------------------------------------------------------ CLI end to end
@pytest.fixture(scope="module")
def reference(tiny_program, tmp_path_factory):
    """What an uninterrupted run of TINY writes to metrics.csv (without `steps_per_s`), computed in this
    process: `tiny_program`'s chunk called UPDATES / 2 times from its initial state, each chunk's rows
    written by the trainer's own `CsvLog`."""
    prog, _, chunk, first = tiny_program
    folder = tmp_path_factory.mktemp("reference")
    log = train.CsvLog(folder / train.METRICS_FILE, train.METRIC_COLUMNS, None)
    done, (state, metrics) = 0, first
    while True:
        log.append(train.metric_rows(prog.cfg, jax.device_get(metrics), done, steps_per_s=0.0))
        done += prog.cfg.updates_per_chunk
        if done == UPDATES:
            return _without_timing(read_metrics(folder))
        state, metrics = chunk(state)


def _saved(run: Path) -> list[int]:
    return sorted(int(p.name) for p in (run / "checkpoints").glob("[0-9]*"))


@pytest.fixture(scope="module")
def cli_runs(tmp_path_factory, compile_cache):
    """One CLI run of TINY (2 seeds, UPDATES updates), made as a user who stops a background job twice would
    make it: started and stopped by SIGTERM while it builds its pools, resumed and stopped again after its
    first chunk, resumed to the end. Each step's (exit status, stdout, stderr), and the checkpoints and
    metric rows it left."""
    root = tmp_path_factory.mktemp("runs")
    run = root / "straight"
    steps = {}

    def record(name, status, out, err):
        steps[name] = {"status": status, "out": out, "err": err, "saved": _saved(run),
                       "rows": read_metrics(run) if (run / train.METRICS_FILE).exists() else None}

    record("pools", *_start_and_stop([*TINY, f"runs_dir={root}", "name=straight", "total_steps=100000000",
                                      "checkpoint_every=1"], compile_cache, "building level pools"))
    record("chunk", *_start_and_stop([f"resume={run}"], compile_cache, "steps/s"))
    end = run_cli([f"resume={run}", f"total_steps={UPDATES * 256}"], compile_cache)
    record("end", end.returncode, end.stdout, end.stderr)
    return root, steps


def _start_and_stop(args, cache, wait_for: str):
    """Start the trainer as a background job (SIGINT ignored, as a shell's `&` does), send it SIGTERM
    once a line of its output contains `wait_for`: (exit status, stdout, stderr)."""
    import signal

    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=1",
               JAX_COMPILATION_CACHE_DIR=cache, JAX_PLATFORMS="cpu")
    proc = subprocess.Popen([sys.executable, "-m", "holonav_jax.train", *args], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    seen = []
    try:
        for line in proc.stdout:
            seen.append(line)
            if wait_for in line:
                break
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=300)
    finally:
        proc.kill()
    return proc.returncode, "".join(seen) + out, err


def test_sigterm_saves_a_checkpoint_that_resumes_to_the_uninterrupted_result(cli_runs, reference):
    """`kill` (SIGTERM) stops a run like Ctrl-C: exit 130 after saving the updates done so far, even when
    the run was started as a background job (SIGINT ignored). Stopped while it builds its pools, a run
    saves update 0 without compiling its chunk; resumed from there and stopped again after a chunk, with
    a checkpoint written after every chunk (a signal raising inside orbax's save broke it), it saves the
    updates done; and it resumes from that checkpoint to the end, with the metrics of an uninterrupted run
    bit for bit, the resumed updates included (the run's length and checkpoint interval change no
    number)."""
    root, steps = cli_runs
    run = root / "straight"
    pools, chunk, end = steps["pools"], steps["chunk"], steps["end"]
    assert pools["status"] == 130, pools["err"][-2000:]
    assert "interrupted (SIGTERM)" in pools["err"] and "compiled the training chunk" not in pools["out"]
    assert pools["saved"] == [0] and pools["rows"] == []

    assert chunk["status"] == 130, chunk["err"][-2000:]
    assert f"resumed {run} at update 0" in chunk["out"] and "interrupted (SIGTERM)" in chunk["err"]
    last = chunk["saved"][-1]
    assert last >= 2 and [int(r["update"]) for r in chunk["rows"]][-1] >= last
    # Stopped after the chunk in flight when the first progress line came (update 4, or 6 if the next
    # chunk had begun), so the last resume trains some of the run's updates.
    assert last < UPDATES, f"stopped only at update {last}"

    assert end["status"] == 0, end["err"][-2000:]
    assert f"resumed {run} at update {last}" in end["out"]
    # The new length is the run's own now: a plain resume trains to it.
    assert cli.from_yaml(TrainConfig, (run / "config.yaml").read_text()).total_steps == UPDATES * 256
    assert _without_timing(read_metrics(run)) == reference


def test_cli_writes_config_metrics_checkpoints(cli_runs):
    root, steps = cli_runs
    assert steps["end"]["status"] == 0, steps["end"]["err"][-3000:]
    run = root / "straight"
    assert cli.from_yaml(TrainConfig, (run / "config.yaml").read_text()).num_envs == 16
    rows = read_metrics(run)
    for seed in range(SEEDS):
        assert [int(r["update"]) for r in rows if int(r["seed"]) == seed] == list(range(1, UPDATES + 1))
        assert [int(r["env_steps"]) for r in rows if int(r["seed"]) == seed] == [256 * (u + 1) for u in range(UPDATES)]
    assert len(rows) == UPDATES * SEEDS and set(train.METRIC_COLUMNS) == set(rows[0])
    for r in rows:
        rate = float(r["success_rate"])
        assert 0.0 <= rate <= 1.0 if int(r["episodes"]) else math.isnan(rate)  # no episode ended: no rate
        assert np.isfinite(float(r["loss"])) and float(r["steps_per_s"]) > 0
    assert _saved(run)[-1] == UPDATES
    assert (run / "stage_history.csv").read_text().splitlines() == ["seed,update,env_steps,from_stage,to_stage"]
    assert f"done: {UPDATES} updates" in steps["end"]["out"]


@pytest.fixture(scope="module")
def two_devices(tmp_path_factory, compile_cache):
    """Seed 0 of TINY alone, trained from the start by the CLI on 2 devices: (run folder, process)."""
    root = tmp_path_factory.mktemp("two")
    proc = run_cli([*TINY, f"runs_dir={root}", f"total_steps={UPDATES * 256}", "name=two_devices", "num_seeds=1"],
                   compile_cache, devices=2)
    return root / "two_devices", proc


def _close(a: dict, b: dict, keys, rtol: float) -> bool:
    for key in keys:
        x, y = float(a[key] or "nan"), float(b[key] or "nan")
        if not ((np.isnan(x) and np.isnan(y)) or abs(x - y) <= rtol * max(1.0, abs(x))):
            return False
    return True


def test_two_devices_give_the_one_device_result(two_devices, reference):
    """Seed 0 alone on 2 devices reproduces seed 0 of the 2-seed run on 1 device: the same per-environment
    random streams and (strided) minibatches however the environments are split, and the seed vmap
    changes only the rounding of batched ops. `grad_norm` checks that the gradients are averaged over
    the devices, not summed (Adam alone would hide a constant factor). This run starts fresh, where the
    one-device CLI run above is resumed from update 0."""
    run, proc = two_devices
    assert proc.returncode == 0, proc.stderr[-3000:]
    one = [r for r in reference if int(r["seed"]) == 0]
    two = read_metrics(run)
    for a, b in zip(one, two, strict=True):
        for key in ("update", "episodes", "stage"):
            assert a[key] == b[key]
        assert _close(a, b, ("success_rate", "collision_rate", "mean_return", "loss", "entropy", "reward_approach",
                                "grad_norm"),
                      1e-3), (a, b)


def test_seeds_in_one_program_train_independently(reference):
    """`num_seeds=2` (seeds 0 and 1): seed 1 is a run of its own, with its own rows in metrics.csv (seed 0
    is the one-seed run of the test above; the stop-and-resume test restores both from one checkpoint;
    the stage-switch test checks that one seed's switch leaves the other alone)."""
    by_seed = {s: [r for r in reference if int(r["seed"]) == s] for s in (0, 1)}
    assert [int(r["update"]) for r in by_seed[1]] == list(range(1, UPDATES + 1))
    assert not all(_close(a, b, ("loss", "mean_return"), 1e-4) for a, b in zip(by_seed[0], by_seed[1]))


def test_evaluation_loads_one_seeds_policy_from_the_latest_checkpoint(cli_runs, caplog):
    """`evaluate.load_policy("runs/x@1")`: seed 1's network parameters and numbers (its input scale), as a
    full restore of the run's latest training state has them (a partial restore of the parameters alone,
    the numbers from the run's config), and its label; without
    orbax's warning per array about TensorStore contexts (160 lines for one policy of the defaults)."""
    import logging

    from holonav_jax import checkpoint, evaluate
    root, steps = cli_runs
    assert steps["end"]["status"] == 0, steps["end"]["err"][-3000:]
    run = root / "straight"
    with caplog.at_level(logging.WARNING):
        policy = evaluate.load_policy(f"{run}@1", lambda agent: evaluate.env_for(agent, 64))
    assert not [r for r in caplog.records if "ts_context" in r.getMessage()]
    assert (policy.name, policy.agent) == ("agent 1 (straight, seed 1)", 1)
    cfg = cli.from_yaml(TrainConfig, (run / "config.yaml").read_text())
    prog = trainer.make_program(validate(cfg, jax.device_count()))
    abstract = jax.eval_shape(trainer.make_init(prog), jax.vmap(jax.random.PRNGKey)(np.arange(SEEDS)))
    store = checkpoint.Store(run / "checkpoints", cfg.keep_checkpoints)
    state = store.restore_latest(abstract, trainer.state_shardings(prog, abstract))
    store.close()
    assert int(np.asarray(state.update)[1]) == UPDATES
    weights, numbers = policy.prepare(None, None)  # the network's parameters and numbers (its input scale)
    assert tree_equal(weights, _seed(state.params, 1)) and tree_equal(numbers, _seed(state.hyper.network, 1))
    assert not tree_equal(weights, _seed(state.params, 0))


def test_evaluation_loads_a_named_checkpoint_of_a_run(cli_runs, tmp_path, capsys):
    """`runs/x/checkpoints/<update>@1`: seed 1's parameters of that kept checkpoint (as a full restore of
    it has them; not the latest's), labelled with the update; a checkpoint the run did not keep exits 2
    naming those it kept, before anything runs."""
    from holonav_jax import checkpoint, evaluate
    root, steps = cli_runs
    assert steps["end"]["status"] == 0, steps["end"]["err"][-3000:]
    run = root / "straight"
    kept = train.saved_checkpoints(run)
    older = kept[0]
    assert len(kept) >= 2 and older < kept[-1] == UPDATES
    env_for = lambda agent: evaluate.env_for(agent, 64)  # noqa: E731
    policy = evaluate.load_policy(f"{run}/checkpoints/{older}@1", env_for)
    assert policy.name == f"agent 1 (straight, seed 1, update {older})"
    assert evaluate.check_planner(f"{run}/checkpoints/{older}") == f"agent 1 (straight, seed 0, update {older})"
    cfg = cli.from_yaml(TrainConfig, (run / "config.yaml").read_text())
    prog = trainer.make_program(validate(cfg, jax.device_count()))
    abstract = jax.eval_shape(trainer.make_init(prog), jax.vmap(jax.random.PRNGKey)(np.arange(SEEDS)))
    store = checkpoint.Store(run / "checkpoints", cfg.keep_checkpoints)
    state = store.restore(older, abstract, trainer.state_shardings(prog, abstract))
    store.close()
    assert int(np.asarray(state.update)[1]) == older
    assert tree_equal(policy.prepare(None, None)[0], _seed(state.params, 1))
    latest = evaluate.load_policy(f"{run}@1", env_for)
    assert not tree_equal(policy.prepare(None, None)[0], latest.prepare(None, None)[0])
    missing = f"{run}/checkpoints/{UPDATES + 100}"
    with pytest.raises(cli.UsageError, match=f"no checkpoint {UPDATES + 100} in ") as refused:
        evaluate.check_planner(missing)
    assert f"(kept: {kept})" in str(refused.value)
    assert evaluate.main([f"planners={missing}", f"out={tmp_path / 'x'}"]) == 2
    assert "no checkpoint" in capsys.readouterr().err and not (tmp_path / "x").exists()


def test_an_evaluated_agent_drives_as_its_network_says(cli_runs):
    """`evaluate.run_episodes` with a trained run's policy moves the robot as a hand-written replay does:
    the network's mean action mapped onto the action space [0, 1] m/s x [-2, 2] rad/s, the LSTM carry
    threaded from step to step and zeroed only before the first (the episode start)."""
    from holonav_jax import evaluate, networks, scenarios

    root, steps = cli_runs
    assert steps["end"]["status"] == 0, steps["end"]["err"][-3000:]
    run = root / "straight"
    policy = evaluate.load_policy(f"{run}@1", lambda agent: evaluate.env_for(agent, 64))
    cfg = cli.from_yaml(TrainConfig, (run / "config.yaml").read_text())
    network = trainer.make_program(validate(cfg, jax.device_count())).network
    weights, numbers = policy.prepare(None, None)
    env = evaluate.env_for(1, 64)
    empty = scenarios.Scenario("empty", "empty 10 m map", dynamic=0, known_static=0, unknown_static=0, size=100,
                               goal_distance_min=5.0, goal_distance_max=7.0, num_maps=2, seed=1)
    params = scenarios.build_params(env, empty)
    episodes, horizon = 2, 6
    start, rec = evaluate.run_episodes(env, params, policy, empty, episodes, horizon)
    assert not rec.reached.any()  # 6 steps of <= 0.1 m, 5 m from the goal: no episode ends (a refused move does not)

    keys = scenarios.episode_keys(empty, episodes)
    levels = scenarios.episode_levels(empty, episodes)
    obs, state = jitted.batch_reset_on_level(env)(keys, params, levels)
    step = jax.jit(jax.vmap(env.step_env, in_axes=(0, 0, 0, None)))
    apply = jax.jit(network.apply)
    carry, first = networks.initial_carry(cfg.network, (episodes,)), jnp.ones(episodes, bool)
    low, high = jnp.array([0.0, -2.0]), jnp.array([1.0, 2.0])
    np.testing.assert_allclose(start, state.pose)
    for t in range(horizon):
        carry, mean, _, _ = apply(weights, carry, obs, first, numbers)
        command = low + (mean + 1.0) / 2.0 * (high - low)
        obs, state, *_ = step(jax.vmap(lambda k: jax.random.fold_in(k, t))(keys), state, command, params)
        first = jnp.zeros(episodes, bool)
        np.testing.assert_allclose(rec.position[t], state.pose[:, :2], atol=1e-5, err_msg=f"step {t}")
        np.testing.assert_allclose(rec.speed[t], state.velocity[:, 0], atol=1e-5)  # 0 where the bumper refused
    assert np.ptp(rec.position[:, 0]) > 0.05 or np.ptp(rec.position[:, 1]) > 0.05  # it did drive


def test_a_run_trained_with_another_robot_is_evaluated_with_its_own_settings(cli_runs, tmp_path, capsys):
    """A run whose config says `env.robot.v_max=0.5` (a copy of the straight run: the limit is a number of
    the state, so its checkpoint fits) is refused by an evaluation on the defaults, which names the key,
    both values and what to pass; given `env.robot.v_max=0.5` the evaluation loads it, and on the same
    first observation (the reset's: no velocity in it yet) its robot drives at half the first speed the
    v_max 1 robot drives at (v = v_min + (mean + 1) / 2 x (v_max - v_min), v_min 0)."""
    from holonav_jax import evaluate, scenarios

    root, steps = cli_runs
    assert steps["end"]["status"] == 0, steps["end"]["err"][-3000:]
    slow_run = tmp_path / "slow"
    shutil.copytree(root / "straight", slow_run)
    cfg = cli.from_yaml(TrainConfig, (slow_run / "config.yaml").read_text())
    slow_robot = dataclasses.replace(cfg.env.robot, v_max=0.5)
    (slow_run / "config.yaml").write_text(cli.to_yaml(dataclasses.replace(
        cfg, env=dataclasses.replace(cfg.env, robot=slow_robot))))
    with pytest.raises(cli.UsageError, match=r"env\.robot\.v_max \(0\.5 in the run, 1\.0 here\)\. Pass "
                                             r"env\.robot\.v_max=0\.5 to evaluate"):
        evaluate.load_policy(f"{slow_run}@1", lambda agent: evaluate.env_for(agent, 64))

    slow = evaluate.PolicySettings(robot=slow_robot)
    assert evaluate.run_settings(f"{slow_run}@1") == slow and evaluate.run_settings("dwa") == evaluate.PolicySettings()
    empty = scenarios.Scenario("empty", "empty 10 m map", dynamic=0, known_static=0, unknown_static=0, size=100,
                               goal_distance_min=5.0, goal_distance_max=7.0, num_maps=2, seed=1)
    first_speed = {}
    for name, settings in (("straight", None), ("slow", slow)):
        env = evaluate.env_for(1, 64, settings=settings)
        policy = evaluate.load_policy(f"{root / name if name == 'straight' else slow_run}@1",
                                      lambda agent, s=settings: evaluate.env_for(agent, 64, settings=s))
        _, rec = evaluate.run_episodes(env, scenarios.build_params(env, empty), policy, empty, 2, 1)
        first_speed[name] = rec.speed[0]
    assert first_speed["straight"].min() > 0.05  # it drives (the comparison below is not 0 = 0)
    np.testing.assert_allclose(first_speed["slow"], 0.5 * first_speed["straight"], rtol=1e-5)


def test_existing_run_folder_is_not_overwritten(cli_runs, capsys):
    root, _ = cli_runs
    before = (root / "straight" / "metrics.csv").read_bytes()
    assert train.main([*TINY, f"runs_dir={root}", "name=straight"]) == 2
    assert "exists" in capsys.readouterr().err
    assert (root / "straight" / "metrics.csv").read_bytes() == before


def test_corrupt_checkpoint_is_a_clear_error_and_nothing_is_overwritten(cli_runs, tmp_path, capsys):
    root, _ = cli_runs
    run = tmp_path / "broken"
    shutil.copytree(root / "straight", run)
    for f in (run / "checkpoints" / str(UPDATES)).rglob("*"):
        if f.is_file() and f.name != "_CHECKPOINT_METADATA" and f.name != "commit_success.txt":
            f.write_bytes(b"garbage")
    before = {p: p.read_bytes() for p in run.rglob("*") if p.is_file()}
    assert train.main([f"resume={run}", f"total_steps={2 * UPDATES * 256}"]) == 2
    assert "cannot be restored" in capsys.readouterr().err
    assert {p: p.read_bytes() for p in run.rglob("*") if p.is_file()} == before


def test_resuming_a_finished_run_trains_and_compiles_nothing(cli_runs, tmp_path, capsys):
    root, _ = cli_runs
    run = tmp_path / "finished"
    shutil.copytree(root / "straight", run)
    before = {p: p.read_bytes() for p in run.rglob("*") if p.is_file()}
    assert train.main([f"resume={run}"]) == 0
    out = capsys.readouterr().out
    assert f"resumed {run} at update {UPDATES}" in out and f"done: {UPDATES} updates" in out
    assert "compiled the training chunk" not in out
    assert {p: p.read_bytes() for p in run.rglob("*") if p.is_file()} == before
    # A total below what the run has done (a typo): refused, its config.yaml kept as it was.
    assert UPDATES > TINY_CHUNK
    assert train.main([f"resume={run}", "total_steps=256"]) == 2
    assert f"below the {UPDATES * 256:,} steps" in capsys.readouterr().err
    assert {p: p.read_bytes() for p in run.rglob("*") if p.is_file()} == before


def test_init_from_a_checkpoint_with_the_same_numbers_trains_on_as_the_source_did(cli_runs, reference, tmp_path,
                                                                                 capsys):
    """`init_from=runs/x/checkpoints/<update>` with nothing changed is a resume into a new folder: it begins
    with the source's rows up to the checkpoint and a copy of the checkpoint, its config records the
    checkpoint, and (here started with nothing to train, then resumed as any run) it trains to the metrics
    of the uninterrupted run bit for bit. The source folder is left as it was."""
    root, steps = cli_runs
    assert steps["end"]["status"] == 0, steps["end"]["err"][-3000:]
    source = root / "straight"
    start = _saved(source)[-2]  # a checkpoint before the run's end
    before = {p: p.read_bytes() for p in source.rglob("*") if p.is_file()}
    assert train.main([f"init_from={source / 'checkpoints' / str(start)}", f"runs_dir={tmp_path}", "name=branch",
                       f"total_steps={start * 256}"]) == 0
    out = capsys.readouterr().out
    assert f"started from {source / 'checkpoints' / str(start)} (update {start}," in out
    assert "settings changed: none" in out
    run = tmp_path / "branch"
    assert _without_timing(read_metrics(run)) == [r for r in reference if int(r["update"]) <= start]
    assert _saved(run) == [start]
    assert train.main([f"resume={run}", f"total_steps={UPDATES * 256}"]) == 0
    assert _without_timing(read_metrics(run)) == reference
    assert cli.from_yaml(TrainConfig, (run / "config.yaml").read_text()).init_from == str(
        source / "checkpoints" / str(start))
    assert _saved(run)[-1] == UPDATES
    assert {p: p.read_bytes() for p in source.rglob("*") if p.is_file()} == before


def test_init_from_trains_with_the_new_numbers(cli_runs, tmp_path, capsys):
    """A changed number is the one the new run trains with: with `ppo.learning_rate=1e-30` the parameters
    move by less than 1e-20 in two more updates (Adam's steps are about the learning rate), where the
    source's moved by more than 1e-5."""
    from holonav_jax import checkpoint
    root, _ = cli_runs
    source = root / "straight"
    start = _saved(source)[-2]
    assert train.main([f"init_from={source / 'checkpoints' / str(start)}", f"runs_dir={tmp_path}", "name=frozen",
                       "ppo.learning_rate=1e-30", f"total_steps={(start + 2) * 256}"]) == 0
    assert "settings changed: ppo.learning_rate" in capsys.readouterr().out
    cfg = cli.from_yaml(TrainConfig, (source / "config.yaml").read_text())
    prog = trainer.make_program(validate(cfg, jax.device_count()))
    abstract = jax.eval_shape(trainer.make_init(prog), jax.vmap(jax.random.PRNGKey)(np.arange(SEEDS)))
    shardings = trainer.state_shardings(prog, abstract)
    stores = [checkpoint.Store(folder / "checkpoints", 3) for folder in (source, tmp_path / "frozen")]
    at_start, frozen, trained_on = (stores[0].restore(start, abstract, shardings),
                                    stores[1].restore(start + 2, abstract, shardings),
                                    stores[0].restore(start + 2, abstract, shardings))
    for store in stores:
        store.close()
    def moved(params):
        return max(float(np.max(np.abs(np.asarray(a) - np.asarray(b))))
                   for a, b in zip(jax.tree_util.tree_leaves(params), jax.tree_util.tree_leaves(at_start.params)))

    assert moved(frozen.params) < 1e-20 and moved(trained_on.params) > 1e-5
    assert int(np.asarray(frozen.update).max()) == start + 2


def test_init_stage_starts_the_new_run_in_that_stage(cli_runs, tiny_program, tmp_path, capsys):
    """`init_from=... init_stage=3`: the new run's first checkpoint and every update it trains are in
    stage 3, its stage history records the move of each seed at the checkpoint's update, its config the
    setting; resumed, it trains on from its last checkpoint without moving again; a later init_from from
    it does not move again unless asked, and asked to move within stage 3 on a changed table, gets that
    table's levels at once."""
    from holonav_jax import checkpoint
    root, _ = cli_runs
    source = root / "straight"
    start = _saved(source)[-2]
    hold = "curriculum.min_episodes=1073741824"  # no decision: the curriculum cannot move it on
    assert train.main([f"init_from={source / 'checkpoints' / str(start)}", f"runs_dir={tmp_path}", "name=moved",
                       "init_stage=3", hold, f"total_steps={(start + 2) * 256}"]) == 0
    out = capsys.readouterr().out
    assert "init_stage=3: moved seed 0 from stage 1, seed 1 from stage 1" in out
    run = tmp_path / "moved"
    rows = read_metrics(run)
    assert {r["stage"] for r in rows if int(r["update"]) <= start} == {"1"}
    assert [r["stage"] for r in rows if int(r["update"]) > start] == ["3"] * (2 * SEEDS)
    with (run / train.STAGES_FILE).open() as f:
        history = list(csv.DictReader(f))
    assert [(r["seed"], r["update"], r["env_steps"], r["from_stage"], r["to_stage"]) for r in history] == [
        ("0", str(start), str(start * 256), "1", "3"), ("1", str(start), str(start * 256), "1", "3")]
    cfg = cli.from_yaml(TrainConfig, (run / "config.yaml").read_text())
    assert cfg.init_stage == 3
    prog = trainer.make_program(validate(cfg, jax.device_count()))
    abstract = jax.eval_shape(trainer.make_init(prog), jax.vmap(jax.random.PRNGKey)(np.arange(SEEDS)))
    store = checkpoint.Store(run / "checkpoints", 3)
    first = store.restore(start, abstract, trainer.state_shardings(prog, abstract))
    store.close()
    assert np.all(np.asarray(first.env_params.stage) == 3)
    assert np.all(np.asarray(first.env_params.pool.levels.stage) == 3)
    assert np.any(np.asarray(first.env_params.pool.levels.occupied) != np.asarray(first.env_params.pool.levels.known))
    # Resumed, it trains on from its last checkpoint as the chunk does from it (the in-process oracle): the
    # move is not done again, and the stage history keeps its two rows.
    end = _saved(run)[-1]
    assert end == start + 2
    assert train.main([f"resume={run}", f"total_steps={(end + 2) * 256}"]) == 0
    with (run / train.STAGES_FILE).open() as f:
        assert len(list(csv.DictReader(f))) == SEEDS
    store = checkpoint.Store(run / "checkpoints", 3)
    last = store.restore(end, abstract, trainer.state_shardings(prog, abstract))
    store.close()
    tiny, _, chunk, _ = tiny_program
    _, metrics = chunk(last)
    oracle = tmp_path / "oracle"
    oracle.mkdir()
    train.CsvLog(oracle / train.METRICS_FILE, train.METRIC_COLUMNS, None).append(
        train.metric_rows(tiny.cfg, jax.device_get(metrics), end, steps_per_s=0.0))
    resumed = [r for r in _without_timing(read_metrics(run)) if int(r["update"]) > end]
    assert resumed == _without_timing(read_metrics(oracle)) and len(resumed) == 2 * SEEDS
    assert train.resolve([f"init_from={run}", "name=next", f"runs_dir={tmp_path}"], 1)[0].init_stage == 0
    # Moved again within stage 3, with stage 3's unknown obstacles taken out of the table: the pool is drawn
    # from the new table at once, and the stage history records no switch.
    assert train.main([f"init_from={run / 'checkpoints' / str(start)}", f"runs_dir={tmp_path}", "name=within",
                       "init_stage=3", hold, "env.stages.unknown_static=[0,0,0,6,10,7,16]",
                       f"total_steps={start * 256}"]) == 0
    assert "init_stage=3: moved seed 0 within stage 3, seed 1 within stage 3" in capsys.readouterr().out
    with (tmp_path / "within" / train.STAGES_FILE).open() as f:
        assert [r["update"] for r in csv.DictReader(f)] == [str(start), str(start)]  # the first move's rows only
    store = checkpoint.Store(tmp_path / "within" / "checkpoints", 3)
    again = store.restore(start, abstract, trainer.state_shardings(prog, abstract))
    store.close()
    assert np.all(np.asarray(again.env_params.pool.levels.stage) == 3)
    np.testing.assert_array_equal(np.asarray(again.env_params.pool.levels.occupied),
                                  np.asarray(again.env_params.pool.levels.known))


def test_init_stream_trains_the_same_start_on_with_another_random_stream(cli_runs, reference, tiny_program, tmp_path,
                                                                        capsys):
    """`init_from=... init_stream=5`: the new run starts from the checkpoint's parameters, optimizer and
    environments with each seed's key folded with 5 (jax.random.fold_in, the oracle), keeps the source's
    rows up to the checkpoint, and, resumed, trains on as the chunk does from that folded state (the
    in-process oracle; every row differs from the source's, which `init_stream=0`, the default, repeats
    bit for bit: the test above). With `init_stage` the key is folded before the move, so the moved pool
    differs from the one the checkpoint's own key draws. Its config records the stream, which a later
    init_from from it does not inherit."""
    from holonav_jax import checkpoint
    root, _ = cli_runs
    source = root / "straight"
    start = _saved(source)[-2]
    at = source / "checkpoints" / str(start)
    assert train.main([f"init_from={at}", f"runs_dir={tmp_path}", "name=other", "init_stream=5",
                       f"total_steps={start * 256}"]) == 0
    out = capsys.readouterr().out
    assert "init_stream=5: the checkpoint's random key folded with 5" in out and "settings changed: none" in out
    run = tmp_path / "other"
    assert train.main([f"resume={run}", f"total_steps={(start + 2) * 256}"]) == 0  # the fold is not done again
    rows = _without_timing(read_metrics(run))
    assert rows[:start * SEEDS] == [r for r in reference if int(r["update"]) <= start]
    cfg = cli.from_yaml(TrainConfig, (run / "config.yaml").read_text())
    assert cfg.init_stream == 5
    prog = trainer.make_program(validate(cfg, jax.device_count()))
    abstract = jax.eval_shape(trainer.make_init(prog), jax.vmap(jax.random.PRNGKey)(np.arange(SEEDS)))
    shardings = trainer.state_shardings(prog, abstract)
    stores = [checkpoint.Store(folder / "checkpoints", 3) for folder in (source, run)]
    at_source, at_start = stores[0].restore(start, abstract, shardings), stores[1].restore(start, abstract, shardings)
    for store in stores:
        store.close()
    expected_keys = [np.asarray(jax.random.fold_in(k, 5)) for k in np.asarray(at_source.key)]
    np.testing.assert_array_equal(np.asarray(at_start.key), np.stack(expected_keys))
    assert np.all(np.asarray(at_start.key) != np.asarray(at_source.key))
    same = at_start._replace(key=at_source.key)
    for a, b in zip(jax.tree_util.tree_leaves(same), jax.tree_util.tree_leaves(at_source)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    tiny, _, chunk, _ = tiny_program
    _, metrics = chunk(at_start)
    oracle = tmp_path / "oracle"
    oracle.mkdir()
    train.CsvLog(oracle / train.METRICS_FILE, train.METRIC_COLUMNS, None).append(
        train.metric_rows(tiny.cfg, jax.device_get(metrics), start, steps_per_s=0.0))
    later, reference_later = rows[start * SEEDS:], [r for r in reference if int(r["update"]) > start]
    assert later == _without_timing(read_metrics(oracle)) and len(later) == 2 * SEEDS
    assert all(a != b for a, b in zip(later, reference_later))  # every seed's every update trained otherwise
    assert train.resolve([f"init_from={run}", "name=next", f"runs_dir={tmp_path}"], 1)[0].init_stream == 0
    # With init_stage: the folded key draws the moved pool.
    pools = {}
    for name, stream in (("moved", "0"), ("moved_other", "5")):
        assert train.main([f"init_from={at}", f"runs_dir={tmp_path}", f"name={name}", "init_stage=3",
                           f"init_stream={stream}", f"total_steps={start * 256}"]) == 0
        store = checkpoint.Store(tmp_path / name / "checkpoints", 3)
        pools[name] = np.asarray(store.restore(start, abstract, shardings).env_params.pool.levels.occupied)
        store.close()
    assert pools["moved"].shape == pools["moved_other"].shape and np.any(pools["moved"] != pools["moved_other"])


@pytest.mark.parametrize("args, key", [
    (["name=wider", "num_envs=32"], "num_envs"),  # a shape: the checkpoint does not fit
    (["name=seeded", "seed=3"], "seed"),
    (["name=agent", "agent=2"], "agent"),
    (["total_steps=4096"], "name"),
    (["name=both", "resume=x"], "resume"),
    (["name=later", "curriculum.start_stage=3"], "curriculum.start_stage: cannot change with init_from"),
    (["name=annealed", "ppo.anneal_learning_rate=true"], "ppo.anneal_learning_rate: cannot change with init_from"),
    (["name=beyond", "init_stage=8"], "init_stage: must be in 0..7"),
    (["name=negative", "init_stream=-1"], "init_stream: must be in 0..4294967295"),
    (["name=moved", "curriculum.start_stage=3"], "init_stage= moves it"),
])
def test_init_from_bad_input_exits_2_naming_the_key_and_creates_nothing(cli_runs, tmp_path, capsys, args, key):
    root, _ = cli_runs
    assert train.main([f"init_from={root / 'straight'}", f"runs_dir={tmp_path}", *args]) == 2
    err = capsys.readouterr().err
    assert key in err and err.startswith("error: ")
    assert list(tmp_path.iterdir()) == []


def test_init_from_into_a_runs_dir_that_is_a_file_exits_2_before_restoring(cli_runs, tmp_path, capsys):
    root, _ = cli_runs
    afile = tmp_path / "notes.txt"
    afile.write_text("keep me")
    assert train.main([f"init_from={root / 'straight'}", f"runs_dir={afile}", "name=next"]) == 2
    assert f"runs_dir: {afile} is a file, not a folder" in capsys.readouterr().err
    assert afile.read_text() == "keep me" and list(tmp_path.iterdir()) == [afile]


def test_init_from_a_changed_shape_names_the_arrays_that_differ(cli_runs, tmp_path, capsys):
    root, _ = cli_runs
    assert train.main([f"init_from={root / 'straight'}", f"runs_dir={tmp_path}", "name=wider", "num_envs=32"]) == 2
    err = capsys.readouterr().err
    assert "arrays differ in shape or dtype (rollout." in err and "settings changed from" in err
    assert list(tmp_path.iterdir()) == []


def test_a_run_folder_in_use_is_not_resumed(cli_runs, tmp_path, capsys):
    """While a process holds the folder's lock (a training into it), a resume exits 2 and touches nothing."""
    root, _ = cli_runs
    run = tmp_path / "busy"
    shutil.copytree(root / "straight", run)
    before = {p: p.read_bytes() for p in run.rglob("*") if p.is_file()}
    with train.hold_run_folder(run):
        assert train.main([f"resume={run}", f"total_steps={2 * UPDATES * 256}"]) == 2
    assert f"{run} is in use by another training process" in capsys.readouterr().err
    assert {p: p.read_bytes() for p in run.rglob("*") if p.is_file()} == before
    with train.hold_run_folder(run):  # released when the holder is done
        pass


def test_a_second_signal_while_saving_names_the_latest_complete_checkpoint(cli_runs, tmp_path, capsys, monkeypatch):
    """A signal that cuts the last save short: exit 130, and the message names the checkpoint that is
    complete instead of telling the user to remove a folder that holds checkpoints."""
    from holonav_jax import checkpoint

    root, _ = cli_runs
    run = tmp_path / "cut"
    shutil.copytree(root / "straight", run)

    def interrupted(self, step, state):
        raise KeyboardInterrupt("SIGINT")

    monkeypatch.setattr(checkpoint.Store, "save", interrupted)
    assert train.main([f"resume={run}", f"total_steps={(UPDATES + TINY_CHUNK) * 256}"]) == 130
    err = capsys.readouterr().err
    assert f"that save was cut short; the latest complete one is update {UPDATES}" in err
    assert "remove it" not in err and _saved(run)[-1] == UPDATES
    assert train.saved_checkpoints(run) == _saved(run)


def test_init_from_something_that_is_not_a_checkpoint(cli_runs, tmp_path, capsys):
    root, _ = cli_runs
    assert train.main([f"init_from={tmp_path / 'nothing'}", f"runs_dir={tmp_path}", "name=x"]) == 2
    assert "neither a run folder" in capsys.readouterr().err
    assert train.main([f"init_from={root / 'straight' / 'checkpoints' / '99'}", f"runs_dir={tmp_path}", "name=x",
                       "ppo.learning_rate=1e-3"]) == 2
    err = capsys.readouterr().err
    assert "no checkpoint 99" in err and "changes a shape" not in err  # missing, not a misfit: no hint about shapes
    assert list(tmp_path.iterdir()) == []


@pytest.mark.xdist_group("trainer")  # after the chunk's first compile (the XLA cache), which it reuses
def test_non_finite_training_stops_without_saving(tmp_path, capsys):
    # In this process (no signal or device count involved): the learning rate is an argument of the
    # compiled chunk, so this is TINY's program.
    status = train.main([*TINY, f"runs_dir={tmp_path}", "name=nan", "total_steps=512", "ppo.learning_rate=1e30"])
    err = capsys.readouterr().err
    assert status == 1, err[-2000:]
    assert "non-finite" in err and "no checkpoint was saved before it" in err
    assert not list((tmp_path / "nan" / "checkpoints").glob("[0-9]*"))


def test_plots_draw_the_training_figures(cli_runs, two_devices, tmp_path):
    from holonav_jax import plots
    root, _ = cli_runs
    assert plots.main([str(root / "straight"), str(two_devices[0]), "--out", str(tmp_path)]) == 0
    for name in ("training_success.png", "training_stage.png", "reward_terms.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert plots.main([str(tmp_path / "missing"), "--out", str(tmp_path)]) == 2


def _metrics_folder(folder: Path, rows: int, agent: int = 1, config_extra: str = "") -> Path:
    """A run folder with a hand-written config.yaml and `rows` rows of metrics.csv (update u: stage 1
    before update 3, then 2; 10 episodes, success u / 10), written by the trainer's CsvLog."""
    folder.mkdir(parents=True)
    (folder / train.CONFIG_FILE).write_text(f"agent: {agent}\nseed: 0\n{config_extra}")
    log = train.CsvLog(folder / train.METRICS_FILE, train.METRIC_COLUMNS, None)
    log.append([{c: 0.0 for c in train.METRIC_COLUMNS} | {"seed": 0, "update": u, "env_steps": 100 * u,
                                                        "stage": 1 if u < 3 else 2, "episodes": 10,
                                                        "success_rate": u / 10} for u in range(1, rows + 1)])
    return folder


def test_plots_leave_out_a_row_cut_short_and_refuse_runs_they_cannot_draw(tmp_path, capsys):
    """A run still training (its last row half written) is drawn without that row, with a note; a run
    without rows, a folder listed twice and --smooth 0 exit 2 naming them; folders of one name get
    their paths as labels; --color-by agent reads a config.yaml with keys this trainer does not know."""
    from holonav_jax import plots
    run = _metrics_folder(tmp_path / "a" / "run", 4, config_extra="a_key_of_another_version: 3\n")
    with (run / train.METRICS_FILE).open("a") as f:
        f.write("0,5,500,2,1")
    other = _metrics_folder(tmp_path / "b" / "run", 2, agent=2)
    out = tmp_path / "figures"
    assert plots.main([str(run), str(other), "--out", str(out), "--summary", "--color-by", "agent"]) == 0
    captured = capsys.readouterr()
    assert f"{run / train.METRICS_FILE}: left out 1 row(s) cut short" in captured.err
    assert f"| {run} | 0 | 0 | 200 | 400 | 0.25 |" in captured.out  # window 10: (1+2+3+4) / 40
    assert f"| {other} | 0 | 0 | – | 200 | 0.15 |" in captured.out
    assert (out / "training_success.png").read_bytes()[:4] == b"\x89PNG"
    empty = _metrics_folder(tmp_path / "empty", 0)
    bad_seed = _metrics_folder(tmp_path / "bad_seed", 2)
    rows = (bad_seed / train.METRICS_FILE).read_text().splitlines()
    (bad_seed / train.METRICS_FILE).write_text("\n".join([rows[0], "x" + rows[1][1:], *rows[2:]]) + "\n")
    unreadable_config = _metrics_folder(tmp_path / "bad_config", 2)
    (unreadable_config / "config.yaml").write_text("agent: [1\n")
    afile = tmp_path / "figures.txt"
    afile.write_text("")
    for args, message in [([str(empty)], "metrics.csv has no rows yet"), ([str(run), str(run)], "listed twice"),
                          ([str(run), "--smooth", "0"], "--smooth: must be >= 1"),
                          ([str(bad_seed)], "line 2: seed is 'x"),
                          ([str(unreadable_config), "--color-by", "agent"], "config.yaml: not a run's config"),
                          ([str(run), "--out", str(afile)], f"--out: {afile} is a file, not a folder")]:
        assert plots.main(["--out", str(out), *args]) == 2  # (a later --out wins)
        assert message in capsys.readouterr().err
    assert plots.run_labels(["x/run", "y/other"]) == ["run", "other"]


def test_switch_labels_close_together_go_in_different_rows():
    from holonav_jax import plots
    gap = plots.SWITCH_LABEL_GAP
    # 0.1 and 0.1 + gap / 2 collide; 0.1 + 1.5 gap does not collide with 0.1; the fourth close one takes the
    # top row even though it collides there
    got = plots.label_rows([0.5, 0.1, 0.1 + gap / 2, 0.1 + gap * 1.5, 0.1 + gap * 0.6, 0.1 + gap * 0.7,
                            0.1 + gap * 0.8])
    assert got == [0, 0, 1, 0, 2, 3, 3] and plots.SWITCH_LABEL_ROWS == 4
    assert plots.label_rows([]) == [] and plots.label_rows([0.3, 0.3]) == [0, 1]


def test_smoothed_success_weights_updates_by_their_episodes():
    from holonav_jax import plots
    cols = {"episodes": np.array([10.0, 30.0, 0.0]), "success_rate": np.array([1.0, 0.0, np.nan])}
    np.testing.assert_allclose(plots.smoothed_success(cols, 2), [1.0, 10 / 40, 0.0])


def test_summary_table_reports_when_each_stage_started():
    from holonav_jax import plots
    cols = {"env_steps": np.array([100.0, 200.0, 300.0, 400.0]), "stage": np.array([1.0, 1.0, 2.0, 2.0]),
            "episodes": np.array([10.0, 10.0, 10.0, 10.0]), "success_rate": np.array([0.0, 1.0, 0.5, 0.5])}
    table = plots.summary_table({"run": {0: cols}}, window=2)
    assert "| run | 0 | 0 | 200 | 400 | 0.50 |" in table


def test_stage_curve_starts_each_stage_where_the_summary_table_says():
    from holonav_jax import plots
    cols = {"env_steps": np.array([100.0, 200.0, 300.0, 400.0]), "stage": np.array([1.0, 1.0, 2.0, 2.0])}
    x, y = plots.stage_curve(cols)
    np.testing.assert_array_equal(x, [0, 100, 200, 300, 400])
    np.testing.assert_array_equal(y, [1, 1, 1, 2, 2])
    # steps-pre: y[i] holds on (x[i-1], x[i]]; the first interval in stage 2 starts at 200, as in the table
    assert x[np.nonzero(y == 2)[0][0] - 1] == 200
    assert plots.stage_switches(cols) == [(200.0, 2)]  # where the success figure marks the switch


def test_line_styles_give_one_colour_per_group_and_a_style_per_seed():
    from holonav_jax import plots
    runs = {"a1": {0: {}}, "a1_more": {1: {}, 2: {}}, "a2": {0: {}}}
    styles = plots.line_styles(runs, {"a1": 1, "a1_more": 1, "a2": 2})
    assert styles[("a1", 0)][0] == styles[("a1_more", 1)][0] == styles[("a1_more", 2)][0] != styles[("a2", 0)][0]
    assert [styles[k][1] for k in [("a1", 0), ("a1_more", 1), ("a1_more", 2)]] == plots.SEED_STYLES[:3]
    assert styles[("a2", 0)][1] == plots.SEED_STYLES[0]


def test_progress_eta_counts_the_steps_of_every_seed(capsys):
    import dataclasses
    cfg = dataclasses.replace(TrainConfig(), num_seeds=2, progress="log")
    progress = train.Progress(cfg, done_steps=0, total_steps=1_000_000)
    rows = [{"stage": 2, "episodes": 10, "success_rate": 0.5}, {"stage": 2, "episodes": 10, "success_rate": 0.3}]
    # 400k of 1M steps per seed done, 10k steps/s for both seeds together: 2 x 600k steps left = 2 min.
    progress.update(100_000, 400_000, rows, steps_per_s=10_000.0)
    line = capsys.readouterr().out
    assert "400,000/1,000,000 steps" in line and "success 0.40" in line and "ETA 2.0 min" in line


def test_cpu_device_count_splits_the_default_arenas_evenly():
    counts = {cores: train.cpu_device_count(cores) for cores in (1, 2, 3, 6, 8, 12, 16, 64, 128)}
    assert counts == {1: 1, 2: 2, 3: 2, 6: 4, 8: 8, 12: 8, 16: 16, 64: 32, 128: 32}
    for devices in counts.values():  # the defaults validate on every one of them
        validate(TrainConfig().with_env_resolved(), devices)


def test_a_changed_number_reuses_the_compiled_init():
    """The config's numbers are arguments of the jitted init, not constants: a config that differs from
    TINY in every number of the state (OTHER_NUMBERS) and in its bookkeeping changes the init's arguments,
    not its program (so a run with other numbers finds it in the XLA cache). The pool builder's program
    does not change either."""
    def lowered(args):
        cfg = validate(cli.parse(TrainConfig, [*TINY, *args]).with_env_resolved(), jax.device_count())
        prog = trainer.make_program(cfg)
        jitted, numbers = trainer.init_program(prog)
        keys = jax.vmap(jax.random.PRNGKey)(np.arange(1))
        pools = jax.eval_shape(lambda k: trainer.build_pools(prog, k), keys)
        builder = env_lib.pool_builder(prog.env.config).lower(
            keys[0], env_lib.level_numbers(prog.env.params_without_pool()), jnp.int32(1)).as_text()
        return jitted.lower(keys, pools, numbers).as_text(), builder, numbers

    base, base_builder, numbers = lowered([])
    other, other_builder, other_numbers = lowered([*OTHER_NUMBERS, *RUN_BOOKKEEPING])
    assert _changed_numbers(numbers, other_numbers)  # the full set: test_a_changed_number_reuses_the_compiled_chunk
    assert other == base and other_builder == base_builder
