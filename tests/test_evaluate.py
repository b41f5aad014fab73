"""Evaluation: the classic planners on simple maps, the evaluator's determinism, the CLI."""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import json
import re
import shutil
from pathlib import Path

import jax
import numpy as np
import pytest
import yaml

from experiments import merge_eval
from holonav_jax import cli, evaluate, metrics, robot, scenarios
from holonav_jax.train_config import TrainConfig
from tests import jitted, oracles

STEPS = 200
EMPTY = scenarios.Scenario("empty", "empty 10 m map", dynamic=0, known_static=0, unknown_static=0, size=100,
                           goal_distance_min=5.0, goal_distance_max=7.0, num_maps=4, seed=1)
# 12 m map, 3 known obstacles (in the map and the plan) and 3 unknown ones (only in the scan).
STATIC = scenarios.Scenario("static", "simple static map", dynamic=0, known_static=3, unknown_static=3, size=120,
                            goal_distance_min=7.0, goal_distance_max=9.0, num_maps=4, seed=4)
CROWD = scenarios.Scenario("crowd", "static map with 10 pedestrians", dynamic=10, known_static=3, unknown_static=0,
                           size=120, goal_distance_min=7.0, goal_distance_max=9.0, num_maps=4, seed=5)


def _clearance_oracle(params, levels, rec):
    """(static, crowd) f64[T, E]: m from every recorded position to the nearest static obstacle (numpy
    oracle, capped at CLEARANCE_REACH) and to the nearest active crowd member's edge (inf if none)."""
    occupied = np.asarray(params.pool.levels.occupied)
    static = np.array([[min(oracles.point_clearance(occupied[lid], 0.1, *rec.position[t, e]), evaluate.CLEARANCE_REACH)
                        for e, lid in enumerate(levels)] for t in range(rec.position.shape[0])])
    gap = np.linalg.norm(rec.position[:, :, None] - rec.crowd, axis=-1) - rec.crowd_radius[None]
    crowd = np.where(rec.crowd_active[None], gap, np.inf).min(axis=-1, initial=np.inf)
    return static, crowd


def _run(policy, scenario, episodes):
    """(per-episode metrics, straight-line start-goal distance in m, Record, oracle clearances) of
    `episodes` episodes; checks the recorded clearance against the numpy oracle at every step without a
    collision (a colliding move is refused, so the recorded position is not the one the step measured)."""
    env = evaluate.env_for(policy.agent, STEPS)
    params = scenarios.build_params(env, scenario)
    start, rec = evaluate.run_episodes(env, params, policy, scenario, episodes, STEPS)
    levels = np.asarray(scenarios.episode_levels(scenario, episodes))
    static, crowd = _clearance_oracle(params, levels, rec)
    checked = rec.valid & ~rec.collided
    np.testing.assert_allclose(rec.clearance[checked], np.minimum(static, crowd)[checked], atol=1e-5)
    goal = np.asarray(params.pool.levels.goal)[levels]
    table = evaluate.episode_table(start, rec, np.full(episodes, 5.0), env.config.robot.dt, 0)
    return table, np.linalg.norm(goal - start[:, :2], axis=1), rec, (static, crowd)


# Measured path / straight-line distance on these maps: at most 1.12 (TEB), 1.08 (MPPI), 1.05 (DWA).
MAX_DETOUR = 1.25
# Episodes per planner and scenario, here and in the CLI run: the same shapes, so the CLI reuses the
# rollouts these tests compiled (from the XLA cache; both are in the "evaluation" group, conftest).
EPISODES = 4


@pytest.mark.xdist_group("evaluation")
@pytest.mark.parametrize("name", ["dwa", "mppi", "teb"])
def test_classic_planner_reaches_the_goal_on_empty_and_static_maps(name):
    """Within the episode's 20 s (STEPS), without touching anything, on a nearly straight path."""
    policy = evaluate.load_policy(name, lambda agent: evaluate.env_for(agent, STEPS))
    empty, distance, rec, _ = _run(policy, EMPTY, EPISODES)
    assert rec.clearance[rec.valid].max() > 1.0  # beyond the step's own 0.4 m cap: re-measured farther
    np.testing.assert_array_equal(empty["success"], np.ones(EPISODES))
    np.testing.assert_array_equal(empty["collisions"], np.zeros(EPISODES))
    assert np.all(empty["path_length"] < MAX_DETOUR * distance)
    static, distance, _, _ = _run(policy, STATIC, EPISODES)  # the same compiled rollout: only the pool differs
    np.testing.assert_array_equal(static["success"], np.ones(EPISODES))
    np.testing.assert_array_equal(static["collisions"], np.zeros(EPISODES))
    assert np.all(static["path_length"] < MAX_DETOUR * distance)  # round 3 known and 3 unknown obstacles
    assert np.all(static["min_clearance"] > 0.3)  # never touched anything (robot radius 0.3 m)


def _constant(name: str, command) -> evaluate.Policy:
    """A planner that sends the same (v, omega) every step, whatever it sees."""
    import jax.numpy as jnp

    return evaluate.Policy(name, 2, lambda env, params: None, lambda batch: jnp.zeros(batch),
                           lambda ctx, state, obs, env_state, params: (jnp.asarray(command, jnp.float32), state))


@pytest.mark.xdist_group("evaluation")
def test_a_robot_that_never_reaches_the_goal_times_out_and_one_that_drives_into_walls_collides():
    """The evaluator's outcome counting against planners whose outcome is known: standing still, every
    episode runs its STEPS and times out (no success, no collision, SPL 0, no time to goal); driving
    straight ahead at 1 m/s, every episode that does not reach the goal hits the border wall within the 10 m
    map (the bumper refuses the move: the robot stays where it touched), counting as a failure. SPL's
    reference is the straight start-goal line less the goal radius on these empty maps (8 episodes on 4
    maps: each map's goal, not the episode's index)."""
    episodes = 8
    env = evaluate.env_for(2, STEPS)
    params = scenarios.build_params(env, EMPTY)
    goal_radius = float(params.robot.goal_radius)
    for policy in (_constant("still", (0.0, 0.0)), _constant("ahead", (1.0, 0.0))):
        start, rec = evaluate.run_episodes(env, params, policy, EMPTY, episodes, STEPS)
        levels = np.asarray(scenarios.episode_levels(EMPTY, episodes))
        goal = np.asarray(params.pool.levels.goal)[levels]
        shortest = evaluate.shortest_paths(env, params, EMPTY, start)
        np.testing.assert_allclose(shortest, np.linalg.norm(goal - start[:, :2], axis=1) - goal_radius, atol=1e-5)
        table = evaluate.episode_table(start, rec, shortest, env.config.robot.dt, 0)
        reached = rec.reached.any(axis=0)
        if policy.name == "still":
            np.testing.assert_array_equal(rec.position, np.broadcast_to(start[:, :2], rec.position.shape))
            assert rec.valid.all() and not reached.any() and not rec.collided.any()
            np.testing.assert_array_equal(table["success"], 0.0)
            np.testing.assert_array_equal(table["timeout"], 1.0)
            np.testing.assert_array_equal(table["collisions"], 0.0)
            np.testing.assert_array_equal(table["spl"], 0.0)
            assert np.isnan(table["time_to_goal"]).all()
            continue
        assert (reached | rec.collided.any(axis=0)).all()
        for e in np.flatnonzero(~reached):
            first = int(np.argmax(rec.collided[:, e]))
            np.testing.assert_allclose(rec.position[first:, e], np.broadcast_to(rec.position[first, e],
                                                                                 rec.position[first:, e].shape))
            wall = min(rec.position[first, e].min(), 10.0 - rec.position[first, e].max())  # 10 m square
            # clear of the 0.1 m border cells by the 0.3 m radius, and within a step (0.1 m) of touching them
            assert 0.4 - 1e-4 <= wall < 0.5 + 1e-4, (e, rec.position[first, e])
        assert (table["success"] == (reached & ~rec.collided.any(axis=0))).all()
        assert (table["timeout"] == ~reached).all()
        assert (table["collisions"][~reached] >= 1).all()


@pytest.mark.xdist_group("evaluation")
@pytest.mark.parametrize("name", ["dwa", "mppi", "teb"])
def test_a_classic_planner_sees_the_known_map_and_the_scan_but_not_the_world(name):
    """A classic planner's action is a function of what a robot has (the scan, its pose, the known map
    and the global plan), not of the world: in the traced program of its `prepare` and one `act`, no
    level field built from the true grid (the grid, its distance field and ray table, the geodesic to
    the goal, the start scan, the spawn points) nor any of the crowd's state feeds an operation, while
    the scan and the known grid do. And the known grid decides (an operation it feeds may still be
    dead code, or multiplied by 0): a known obstacle added 0.7 m ahead of the robot, where neither map
    has one, changes the action (the scan unchanged)."""
    import jax.numpy as jnp

    policy = evaluate.load_policy(name, lambda agent: evaluate.env_for(agent, STEPS))
    env = evaluate.env_for(policy.agent, STEPS)
    params = scenarios.build_params(env, CROWD)
    obs, state = jitted.reset_on_level(env)(jax.random.PRNGKey(0), params, jnp.int32(1))
    planner_state = jax.tree_util.tree_map(lambda x: x[0], policy.init(1))
    world_fields = ("occupied", "distance", "ray_table", "goal_geodesic", "start_scan", "spawn_points")
    levels = params.pool.levels

    def act(world, crowd, scan, known):
        seen_params = params._replace(pool=params.pool._replace(levels=levels._replace(known=known, **world)))
        action, _ = policy.act(policy.prepare(env, seen_params), planner_state, obs.at[:scan.shape[0]].set(scan),
                               state._replace(crowd=crowd), seen_params)
        return action

    world = {f: getattr(levels, f) for f in world_fields}
    jaxpr = jax.make_jaxpr(act)(world, state.crowd, obs[:360], levels.known).jaxpr
    used = {id(v) for eqn in jaxpr.eqns for v in eqn.invars} | {id(v) for v in jaxpr.outvars}
    leaves = [id(v) in used for v in jaxpr.invars]
    n_world, n_crowd = len(world_fields), len(jax.tree_util.tree_leaves(state.crowd))
    assert len(leaves) == n_world + n_crowd + 2
    # (dict leaves come in sorted key order)
    assert not any(leaves[:n_world]), [f for f, u in zip(sorted(world_fields), leaves) if u]
    assert not any(leaves[n_world:n_world + n_crowd])
    assert leaves[-2] and leaves[-1]  # the scan and the known grid

    lid, res = int(state.level_id), env.config.map.resolution
    rows, cols = np.mgrid[0:levels.known.shape[1], 0:levels.known.shape[2]]
    ahead = np.asarray(state.pose[:2]) + 0.7 * np.array([np.cos(state.pose[2]), np.sin(state.pose[2])])
    block = np.hypot((cols + 0.5) * res - ahead[0], (rows + 0.5) * res - ahead[1]) < 0.25  # 19 cells
    assert block.sum() > 10 and not (block & np.asarray(levels.occupied[lid] | levels.known[lid])).any()
    step = jax.jit(lambda ctx, seen: policy.act(ctx, planner_state, obs, state, seen)[0])  # prepare outside
    actions = []
    for known in (levels.known, levels.known.at[lid].set(levels.known[lid] | block)):
        seen = params._replace(pool=params.pool._replace(levels=levels._replace(known=known)))
        actions.append(np.asarray(step(policy.prepare(env, seen), seen)))
    assert np.abs(actions[0] - actions[1]).max() > 1e-3, actions


@pytest.mark.xdist_group("evaluation")
def test_recorded_clearance_is_exact_among_pedestrians():
    """With a crowd, at every step without a collision: the nearest of the static obstacles and the
    pedestrians, also beyond the environment's 0.4 m (DWA's rollout of the test above)."""
    policy = evaluate.load_policy("dwa", lambda agent: evaluate.env_for(agent, STEPS))
    _, _, rec, (static, crowd) = _run(policy, CROWD, EPISODES)
    checked = rec.valid & ~rec.collided
    assert np.any(checked & (crowd < static) & (crowd > 0.4))  # the pedestrians' part of the re-measure


@pytest.fixture(scope="module")
def cli_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("eval")
    args = ["planners=dwa,mppi", "scenarios=obs5,running", f"episodes={EPISODES}", f"max_steps={STEPS}", f"out={out}",
            "progress=log"]
    assert evaluate.main(args) == 0
    return out, args


def _rows(path):
    with path.open() as f:
        return list(csv.DictReader(f))


def test_cli_writes_results_table_and_figures(cli_out):
    out, _ = cli_out
    rows = _rows(out / "results.csv")
    assert {r["planner"] for r in rows} == {"DWA", "MPPI (MPC)"}
    assert {r["scenario"] for r in rows} == {"obs5", "running"}
    assert {r["metric"] for r in rows} == set(evaluate.METRICS)
    for r in rows:
        if r["metric"] in ("success", "timeout"):
            assert 0.0 <= float(r["mean"]) <= 1.0
    md = (out / "results.md").read_text()
    assert "### obs5" in md and "| DWA |" in md and "| MPPI (MPC) |" in md
    for name in ["bars_success.png", "bars_path_length.png", "trajectories_obs5.png", "trajectories_running.png"]:
        assert (out / name).read_bytes()[:4] == b"\x89PNG"


def test_episode_table_reproduces_the_summary_and_intervals_stay_in_range(cli_out):
    out, _ = cli_out
    episodes = _rows(out / "episodes.csv")
    assert len(episodes) == 2 * 2 * EPISODES  # planners x scenarios x episodes
    for r in _rows(out / "results.csv"):
        values = np.array([float(e[r["metric"]]) for e in episodes
                           if e["planner"] == r["planner"] and e["scenario"] == r["scenario"]])
        s = metrics.summarize(values, rate=r["metric"] in evaluate.RATES, bounds=evaluate.RANGES[r["metric"]])
        assert int(r["episodes"]) == s.count
        np.testing.assert_allclose([float(r[k]) for k in ("mean", "ci_low", "ci_high")], [s.mean, s.low, s.high],
                                   rtol=1e-12, equal_nan=True)
        lo, hi = evaluate.RANGES[r["metric"]]
        if np.isfinite(float(r["ci_low"])):
            assert lo <= float(r["ci_low"]) <= float(r["ci_high"]) <= hi


def test_an_earlier_evaluation_is_not_overwritten(cli_out, capsys):
    """The same `out` again: exit 2 before anything runs, naming `out`; its files untouched. overwrite=true
    lets it through."""
    out, args = cli_out
    before = {name: (out / name).read_bytes() for name in evaluate.RESULT_FILES}
    assert evaluate.main(args) == 2
    assert f"out: {out} holds an earlier evaluation (results.csv" in capsys.readouterr().err
    assert {name: (out / name).read_bytes() for name in evaluate.RESULT_FILES} == before
    assert evaluate.parse([*args, "overwrite=true"]).overwrite


def test_the_settings_record_each_classic_planners_config_and_the_code(cli_out):
    """eval_config.yaml names what ran: each classic planner's config under its label (a label alone does
    not say which version of a planner it was) and the checkout's commit."""
    from holonav_jax.baselines import dwa, mppi

    out, _ = cli_out
    recorded = yaml.safe_load((out / evaluate.SETTINGS_FILE).read_text())
    def as_lists(cfg):  # YAML has no tuples
        return json.loads(json.dumps(dataclasses.asdict(cfg)))

    assert recorded["classic_planners"] == {"DWA": as_lists(dwa.PRESETS["arena"]),
                                            "MPPI (MPC)": as_lists(mppi.MPPIConfig())}
    commit = recorded["code_commit"]
    assert commit is None or re.fullmatch(r"[0-9a-f]{40}(\+changes)?", commit)
    assert evaluate.classic_settings("teb,teb_1trial,runs/x")["TEB-like, 1 LM trial"]["max_trials"] == 1


def test_merge_joins_summaries_and_episode_tables(cli_out, tmp_path, capsys):
    out, _ = cli_out
    other = tmp_path / "other"  # the same evaluation under another planner name stands in for a second run
    other.mkdir()
    for name in ("results.csv", "episodes.csv", evaluate.SETTINGS_FILE):
        text = (out / name).read_text().replace("MPPI (MPC)", "MPPI copy").replace("DWA", "DWA copy")
        (other / name).write_text(text)
    merged = tmp_path / "merged"
    assert merge_eval.main([str(out), str(other), "--out", str(merged)]) == 0
    assert len(_rows(merged / "results.csv")) == 2 * len(_rows(out / "results.csv"))
    assert len(_rows(merged / "episodes.csv")) == 2 * len(_rows(out / "episodes.csv"))
    md = (merged / "results.md").read_text()
    assert "| DWA copy |" in md and "| MPPI (MPC) |" in md
    assert evaluate.read_settings(merged)["clearance_reach"] == evaluate.CLEARANCE_REACH
    before = (merged / "results.csv").read_bytes()  # a second merge into the same folder: refused
    assert merge_eval.main([str(out), str(other), "--out", str(merged)]) == 2
    assert (merged / "results.csv").read_bytes() == before
    afile = tmp_path / "notes.txt"  # an --out that is a file, or where no folder can be made: before any work
    afile.write_text("keep me")
    for bad, message in ((afile, f"--out: {afile} is a file, not a folder"),
                         (Path("/proc/merged"), "--out: no folder")):
        assert merge_eval.main([str(out), str(other), "--out", str(bad)]) == 2
        assert message in capsys.readouterr().err
    assert afile.read_text() == "keep me"


def test_merge_refuses_results_of_other_settings(cli_out, tmp_path, capsys):
    """A folder evaluated with another clearance_reach is refused (exit 2, nothing written); one without
    eval_config.yaml (an older evaluation) is merged with a note."""
    out, _ = cli_out
    other = tmp_path / "other"
    other.mkdir()
    for name in ("results.csv", "episodes.csv"):
        text = (out / name).read_text()
        (other / name).write_text(text.replace("DWA", "DWA copy").replace("MPPI (MPC)", "MPPI copy"))
    evaluate.write_settings(other, {**evaluate.read_settings(out), "clearance_reach": 2.0})
    assert merge_eval.main([str(out), str(other), "--out", str(tmp_path / "merged")]) == 2
    assert "clearance_reach differs" in capsys.readouterr().err and not (tmp_path / "merged").exists()
    # the step's straight-line threshold is recorded, and another one (the old step) is refused
    assert yaml.safe_load((out / evaluate.SETTINGS_FILE).read_text())["straight_turn_rad"] == robot.STRAIGHT_TURN_RAD
    evaluate.write_settings(other, {**evaluate.read_settings(out), "straight_turn_rad": 1e-7})
    assert merge_eval.main([str(out), str(other), "--out", str(tmp_path / "merged")]) == 2
    assert "straight_turn_rad differs" in capsys.readouterr().err and not (tmp_path / "merged").exists()
    # the robot, laser and plan settings are compared key by key, those of a folder from before they were
    # recorded (2026-12-21) are the defaults
    recorded = yaml.safe_load((out / evaluate.SETTINGS_FILE).read_text())
    assert recorded["env"]["robot"]["radius"] == 0.3 and evaluate.read_settings(out)["env.robot.radius"] == 0.3
    evaluate.write_settings(other, {**recorded, "env": {**recorded["env"], "robot": {
        **recorded["env"]["robot"], "radius": 0.25}}})
    assert evaluate.read_settings(other)["env.robot.radius"] == 0.25
    assert merge_eval.main([str(out), str(other), "--out", str(tmp_path / "merged")]) == 2
    assert "env.robot.radius differs" in capsys.readouterr().err and not (tmp_path / "merged").exists()
    evaluate.write_settings(other, {k: v for k, v in recorded.items() if k != "env"})
    assert merge_eval.main([str(out), str(other), "--out", str(tmp_path / "merged")]) == 0
    shutil.rmtree(tmp_path / "merged")
    third = tmp_path / "third"  # both at 0.25: merged, and the merged folder reads 0.25 back
    shutil.copytree(other, third)
    for folder in (other, third):
        evaluate.write_settings(folder, {**recorded, "env": {**recorded["env"], "robot": {
            **recorded["env"]["robot"], "radius": 0.25}}})
    (third / "results.csv").write_text((other / "results.csv").read_text().replace(" copy", " third"))
    (third / "episodes.csv").write_text((other / "episodes.csv").read_text().replace(" copy", " third"))
    assert merge_eval.main([str(other), str(third), "--out", str(tmp_path / "merged")]) == 0
    assert evaluate.read_settings(tmp_path / "merged")["env.robot.radius"] == 0.25
    evaluate.write_settings(other, {k: v for k, v in recorded.items() if k != "env"})
    capsys.readouterr()
    shutil.rmtree(tmp_path / "merged")
    # a folder from before it was recorded ran on today's step: comparable
    unrecorded = {k: v for k, v in evaluate.read_settings(out).items() if k != "straight_turn_rad"}
    evaluate.write_settings(other, unrecorded)
    assert evaluate.read_settings(other)["straight_turn_rad"] == evaluate.STRAIGHT_TURN_RAD_UNRECORDED
    assert merge_eval.main([str(out), str(other), "--out", str(tmp_path / "merged")]) == 0
    capsys.readouterr()
    shutil.rmtree(tmp_path / "merged")
    (other / evaluate.SETTINGS_FILE).unlink()
    merged = tmp_path / "merged"
    assert merge_eval.main([str(out), str(other), "--out", str(merged)]) == 0
    assert f"{other} have no eval_config.yaml" in capsys.readouterr().err
    # the merged folder keeps the settings of the folder that had them, and names the one that had none ...
    recorded_merge = yaml.safe_load((merged / evaluate.SETTINGS_FILE).read_text())
    assert recorded_merge["clearance_reach"] == evaluate.CLEARANCE_REACH
    assert recorded_merge["unchecked_from"] == [str(other)]
    # ... so merged again with results of another clearance_reach it is refused, and with comparable ones
    # the note carries on
    fourth = tmp_path / "fourth"
    shutil.copytree(out, fourth, ignore=shutil.ignore_patterns("*.png"))
    for name in ("results.csv", "episodes.csv"):
        (fourth / name).write_text((out / name).read_text().replace("DWA", "DWA 4").replace("MPPI (MPC)", "MPPI 4"))
    evaluate.write_settings(fourth, {**evaluate.read_settings(out), "clearance_reach": 2.0})
    assert merge_eval.main([str(merged), str(fourth), "--out", str(tmp_path / "again")]) == 2
    assert "clearance_reach differs" in capsys.readouterr().err and not (tmp_path / "again").exists()
    evaluate.write_settings(fourth, evaluate.read_settings(out))
    assert merge_eval.main([str(merged), str(fourth), "--out", str(tmp_path / "again")]) == 0
    assert f"the inputs hold results of {other}, merged without" in capsys.readouterr().err
    assert yaml.safe_load((tmp_path / "again" / evaluate.SETTINGS_FILE).read_text())["unchecked_from"] == [str(other)]
    # a folder without one of the metrics' rows is refused, and nothing is left behind
    rows = (fourth / "results.csv").read_text().splitlines()
    (fourth / "results.csv").write_text("\n".join(r for r in rows if ",collisions," not in r) + "\n")
    assert merge_eval.main([str(out), str(fourth), "--out", str(tmp_path / "partial")]) == 2
    assert "metric rows missing" in capsys.readouterr().err and not (tmp_path / "partial").exists()


def _files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() if p.is_file() else b"<folder>" for p in folder.iterdir()}


def test_same_seeds_give_identical_numbers_and_overwrite_replaces_every_file(cli_out, tmp_path, monkeypatch):
    """One planner on one scenario again, alone, over a copy of the full run with overwrite=true: the same
    numbers as in the full run (each planner and scenario is evaluated on its own, from the scenario's
    seeds), and `out` holds this evaluation only (the other scenario's figure is gone, no staging folder
    is left). An evaluation that fails at its last write leaves `out` as it was."""
    out, args = cli_out
    again = [a for a in args if not a.startswith(("out=", "planners=", "scenarios="))]
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    assert evaluate.main([*again, "planners=dwa", "scenarios=obs5", f"out={copy}", "overwrite=true"]) == 0

    def subset(rows):
        return [r for r in rows if r["planner"] == "DWA" and r["scenario"] == "obs5"]

    for name in ("results.csv", "episodes.csv"):
        want = subset(_rows(out / name))
        assert want and _rows(copy / name) == want, name
    assert (copy / "trajectories_obs5.png").exists() and (out / "trajectories_running.png").exists()
    assert sorted(_files(copy)) == sorted(set(_files(out)) - {"trajectories_running.png"})

    def full_disk(*_args, **_kwargs):
        raise OSError("No space left on device")

    before = _files(copy)
    monkeypatch.setattr(evaluate, "bar_charts", full_disk)
    with pytest.raises(OSError, match="No space left"):
        evaluate.evaluate(evaluate.parse([*again, "planners=mppi", "scenarios=running", f"out={copy}",
                                          "overwrite=true"]), log=lambda _msg: None)
    assert _files(copy) == before


def _room(folder: Path, resolution: float = 0.1, left: float = 0.0) -> Path:
    """A 10 x 8 m room with a wall across it (a 2 m gap at its right end), `left` m of occupied cells to
    its left, written as a ROS map."""
    from holonav_jax import ros_map

    cells = round(0.1 / resolution)
    room = np.zeros((80 * cells, 100 * cells), bool)
    room[0, :] = room[-1, :] = room[:, 0] = room[:, -1] = True
    room[40 * cells, :80 * cells] = True
    room = np.hstack([np.ones((80 * cells, round(left / resolution)), bool), room])
    ros_map.save(folder / "room.yaml", room, resolution)
    return folder / "room.yaml"


@pytest.mark.xdist_group("evaluation")
def test_a_ros_map_scenario_runs_its_levels_on_that_map(tmp_path):
    """`scenarios=map:room.yaml`: every level of the scenario lies on the map (`NavEnv.params_on_map`), with
    free starts and goals at the asked distances and plans round the wall, and the CLI evaluates a planner
    on it (the DWA rollout of the other tests). The map is 24.5 m wide, its room at x = 14.5..24.5 m, so
    it runs in a 30 m square: the CLI run has both shapes."""
    from holonav_jax import ros_map

    path = _room(tmp_path, 0.05, left=14.5)  # 5 cm cells: the evaluation's 10 cm cells are resampled from them
    (tmp_path / "ref").mkdir()
    settings = scenarios.MapScenarioSettings(dynamic=3, goal_distance_min=4.0, goal_distance_max=7.0)
    scenario = scenarios.on_map(str(path), settings)
    assert scenarios.map_cells(scenario) == 300 and scenarios.map_cells(scenarios.SCENARIOS["obs5"]) == 200
    env = evaluate.env_for(2, STEPS, 300)
    with pytest.raises(ValueError, match="runs in a square of 300 cells, not map.size = 200"):
        scenarios.build_params(evaluate.env_for(2, STEPS), scenario)
    params = scenarios.build_params(env, scenario)
    grid = ros_map.fit(ros_map.load(_room(tmp_path / "ref", left=14.5)), 300, env.config.map.resolution)
    assert grid.shape == (300, 300) and grid[:, :146].all() and not grid[1:40, 146:244].any()  # the room's left half
    levels = jax.device_get(params.pool.levels)
    assert np.all(levels.occupied == grid) and np.all(levels.known == grid) and np.all(levels.valid)
    assert np.any(np.concatenate([levels.start[:, 0], levels.goal[:, 0]]) > 20.0)  # beyond the shared 20 m square
    jitter = env.config.map.start_jitter * 0.1 * np.sqrt(2.0)
    for start, goal in zip(levels.start, levels.goal):
        assert not grid[int(start[1] / 0.1), int(start[0] / 0.1)]
        assert not grid[int(goal[1] / 0.1), int(goal[0] / 0.1)]
        assert 4.0 - jitter <= np.linalg.norm(goal - start[:2]) <= 7.0 + jitter
    for plan, length in zip(levels.plan, levels.plan_length):  # cell centres, m: round the wall, to the goal
        assert length > 1 and not grid[(plan[:length, 1] / 0.1).astype(int), (plan[:length, 0] / 0.1).astype(int)].any()
    assert np.all(np.linalg.norm(levels.plan[np.arange(4), levels.plan_length - 1] - levels.goal, axis=1) < 0.2)
    assert np.asarray(params.eval_mode) and int(np.asarray(params.stages.dynamic)[0]) == 3
    out = tmp_path / "eval"
    assert evaluate.main(["planners=dwa", f"scenarios=obs5,map:{path}", f"episodes={EPISODES}",
                          f"max_steps={STEPS}", "map_dynamic=3", "map_goal_distance_min=4", "map_goal_distance_max=7",
                          f"out={out}", "progress=log"]) == 0
    rows = [r for r in _rows(out / "results.csv") if r["scenario"] == "map_room"]
    assert {r["metric"] for r in rows} == set(evaluate.METRICS)
    assert all(int(r["episodes"]) == EPISODES for r in rows if r["metric"] in evaluate.RATES)
    # the map files' hash is recorded: merge_eval and paired_eval refuse another map under the same name
    digest = hashlib.sha256(path.read_bytes() + path.with_suffix(".pgm").read_bytes()).hexdigest()
    assert evaluate.read_settings(out)[evaluate.MAP_HASHES] == {"map_room": digest}
    episodes = _rows(out / "episodes.csv")  # each episode's map: the scenario's rule, episodes cycle through them
    assert [int(r["map"]) for r in episodes if r["scenario"] == "map_room"] == [
        e % scenario.num_maps for e in range(EPISODES)] and scenario.num_maps == scenarios.MAX_MAPS
    assert {r["map"] for r in episodes if r["scenario"] == "obs5"} == {"0"}
    assert f"### map_room: ROS map {path}, 3 moving obstacles" in (out / "results.md").read_text()
    assert (out / "trajectories_map_room.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.xdist_group("evaluation")
def test_a_ros_map_without_room_for_the_goal_distances_exits_2_before_any_rollout(tmp_path, capsys):
    """The 10 x 8 m room holds no start 15-20 m from a goal: `params_on_map` finds none, and the CLI says
    so (exit 2) before any planner runs; nothing is written. (The room test's map and steps: its
    compiled level generation is reused.)"""
    path = _room(tmp_path, left=14.5)
    out = tmp_path / "eval"
    assert evaluate.main(["planners=dwa", f"scenarios=obs5,map:{path}", "episodes=1", f"max_steps={STEPS}",
                          "map_goal_distance_min=15", "map_goal_distance_max=20", f"out={out}"]) == 2
    err = capsys.readouterr().err
    assert "scenarios: map_room: params_on_map: for 4 of 4 levels no free start" in err
    assert "map_goal_distance_min/max beyond the map?" in err and not out.exists()


def test_a_bad_ros_map_scenario_exits_2_naming_it(tmp_path, capsys):
    from holonav_jax import ros_map

    fine = _room(tmp_path)
    ros_map.save(tmp_path / "hall.yaml", np.zeros((50, 2020), bool), 0.05)  # 101 m long: beyond the 100 m square
    for args, name in ((["scenarios=map:nowhere.yaml"], "nowhere.yaml"),
                       ([f"scenarios=map:{tmp_path / 'hall.yaml'}"],
                        "101 x 2.5 m (2020 x 50 cells of 0.05 m), larger than the largest evaluation square, 100 m"),
                       ([f"scenarios=map:{fine}", "map_dynamic=50"], "map_dynamic"),
                       ([f"scenarios=map:{fine}", "map_goal_distance_min=12"], "map_goal_distance_min"),
                       ([f"scenarios=map:{fine}", "map_goal_distance_min=0.3"],  # starts inside the goal disc
                        "map_goal_distance_min: must be above env.robot.goal_radius (0.3 m), got 0.3")):
        # (one cheap planner and episode, in case one of them did run)
        assert evaluate.main([*args, "planners=dwa", "episodes=1", "max_steps=2", f"out={tmp_path / 'x'}"]) == 2
        assert name in capsys.readouterr().err
        assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("args, name", [
    (["planners=dwa,astar"], "astar"),
    (["planners=runs/does_not_exist"], "runs/does_not_exist"),
    (["scenarios=obs5,moon"], "moon"),
    (["episodes=0"], "episodes"),
    (["colour=red"], "colour"),
    *((["planners=dwa", "scenarios=obs5", "episodes=1", "max_steps=2", f"clearance_reach={reach}"], "clearance_reach")
      for reach in ("0", "0.2", "-1", "nan", "inf", "1e308", "10")),  # (cheap settings, in case one of them did run)
])
def test_bad_input_exits_2_naming_it(args, name, capsys, tmp_path):
    assert evaluate.main([*args, f"out={tmp_path / 'x'}"]) == 2
    assert name in capsys.readouterr().err
    assert not (tmp_path / "x").exists()  # nothing heavy ran, nothing was written


@pytest.mark.parametrize("suffix, message", [("@7", "seeds 3..4"), ("@two", "seed number")])
def test_a_seed_the_run_did_not_train_exits_2(suffix, message, capsys, tmp_path):
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    (run / "config.yaml").write_text(cli.to_yaml(TrainConfig(seed=3, num_seeds=2)))
    assert evaluate.split_run_seed(f"{run}@4") == (run, 4)
    at_in_path = tmp_path / "user@host" / "run"
    at_in_path.mkdir(parents=True)
    assert evaluate.split_run_seed(str(at_in_path)) == (at_in_path, None)  # an existing folder is a folder
    assert evaluate.split_run_seed(f"{at_in_path}@1") == (at_in_path, 1)
    evaluate.check_planner(f"{run}@4")  # a seed it trained passes
    assert evaluate.main([f"planners={run}{suffix}", f"out={tmp_path / 'x'}"]) == 2
    err = capsys.readouterr().err
    assert "planners" in err and message in err
    assert not (tmp_path / "x").exists()


def test_a_run_the_evaluation_cannot_read_or_replay_exits_2_naming_why(capsys, tmp_path):
    """A config.yaml with a key this code does not know (another version's run), a malformed one, a
    run trained with another plan setting than the evaluation's (unless it is given) and one trained on
    another cell size: exit 2, naming the file or the setting with both values (the last ones before any
    checkpoint is read: the folder has none)."""
    def run_folder(name, text):
        run = tmp_path / name
        (run / "checkpoints").mkdir(parents=True)
        (run / "config.yaml").write_text(text)
        return run

    ok = cli.to_yaml(TrainConfig().with_env_resolved())
    for run, message in ((run_folder("newer", ok + "a_key_of_another_version: 3\n"), "a_key_of_another_version"),
                         (run_folder("broken", "agent: [1\n"), "cannot read")):
        assert evaluate.main([f"planners={run}", f"out={tmp_path / 'x'}"]) == 2
        err = capsys.readouterr().err
        assert f"planners: {run}: cannot read {run / 'config.yaml'}" in err and message in err
    cfg = TrainConfig().with_env_resolved()
    other = cli.to_yaml(cfg.__class__(**{**cfg.__dict__, "env": cfg.env.replace(**{"plan.replan_distance": 1.2})}))
    run = run_folder("replan", other)
    assert evaluate.main([f"planners={run}", "scenarios=obs5", "episodes=1", "max_steps=2",
                          f"out={tmp_path / 'x'}"]) == 2
    err = capsys.readouterr().err
    assert "env.plan.replan_distance (1.2 in the run, 1.0 here)" in err and "Pass env.plan.replan_distance=1.2" in err
    # with the run's setting the evaluation gets as far as the checkpoints (this folder has none)
    assert evaluate.main([f"planners={run}", "scenarios=obs5", "episodes=1", "max_steps=2",
                          "env.plan.replan_distance=1.2", f"out={tmp_path / 'x'}"]) == 2
    assert f"planners: {run}: no checkpoint in" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
    # a run trained on another cell size cannot be evaluated on the scenarios (built of 0.1 m cells)
    finer = run_folder("finer", cli.to_yaml(cfg.__class__(**{**cfg.__dict__, "env": cfg.env.replace(**{
        "map.resolution": 0.05})})))
    assert evaluate.main([f"planners={finer}", "scenarios=obs5", "episodes=1", "max_steps=2",
                          f"out={tmp_path / 'x'}"]) == 2
    assert "trained on maps of 0.05 m cells; the scenarios are built of 0.1 m cells" in capsys.readouterr().err


class _Stop(Exception):
    """Raised by a stand-in for the first rollout."""


def test_every_planner_runs_with_the_evaluations_robot_laser_and_plan(monkeypatch, tmp_path):
    """`env.robot.v_max=0.5 env.laser.max_range=3.0 env.plan.subgoal_lookahead=1.5`: the environment of
    the first rollout and the one its classic planner was made for have those settings (the run stops
    there, before anything compiles; nothing is written, not even the folders `out` would have needed)."""
    seen = {}

    def first_rollout(env, params, policy, *args, **kwargs):
        seen["rollout"] = env.config
        raise _Stop

    def make_dwa(env):
        seen["planner"] = env.config
        return (lambda env, params: None), (lambda batch: None), (lambda *args: None)

    monkeypatch.setattr(evaluate, "run_episodes", first_rollout)
    monkeypatch.setattr(scenarios, "build_params", lambda env, scenario: None)
    monkeypatch.setitem(evaluate.CLASSIC_PLANNERS, "dwa", ("DWA", make_dwa))
    cfg = evaluate.parse(["planners=dwa", "scenarios=obs5", "episodes=1", "env.robot.v_max=0.5",
                          "env.laser.max_range=3.0", "env.plan.subgoal_lookahead=1.5", f"out={tmp_path / 'x' / 'y'}"])
    with pytest.raises(_Stop):
        evaluate.evaluate(cfg)
    for config in (seen["rollout"], seen["planner"]):
        assert (config.robot.v_max, config.laser.max_range, config.plan.subgoal_lookahead) == (0.5, 3.0, 1.5)
        assert config.robot.radius == 0.3 and config.map.size == 200  # the rest as before
    assert not (tmp_path / "x").exists()


def test_output_paths_and_bad_values_exit_2(capsys, tmp_path):
    afile = tmp_path / "notes.txt"
    afile.write_text("keep me")
    image = tmp_path / "office.pgm"
    image.write_bytes(b"P5 2 2 255 \xfe\xff\x00\x01")
    for args, message in ((["planners=dwa", f"out={afile}"], f"out: {afile} is a file, not a folder"),
                          (["planners=dwa", f"out={afile / 'eval'}"], f"out: {afile} is a file, not a folder"),
                          (["scenarios=,"], "scenarios: empty list"),
                          (["progress=off"], "progress: must be auto, bar or log, got 'off'"),  # not False
                          (["env.robot.v_max=-1"], "env.robot.v_max: must be > 0, got -1.0"),
                          (["env.robot.radius=0.5"], "env.robot.radius: 0.5 m exceeds env.robot.clearance_range"),
                          (["env.robot.radius=0.4"],  # 2 x 0.4 m + two 0.1 m cells: the 1 m doors (not a key here)
                           "evaluation keeps at its default (the maps', crowd's and rewards' are not keys here): "
                           "map.door_width: must exceed"),
                          (["env.robot.clearance_range=0.3"], "rewards' are not keys here): reward.safe_distance"),
                          (["env.map.size=100"], "env.map: Key 'map' not in 'PolicySettings'"),
                          ([f"scenarios=map:{image}"], "give the map's .yaml, not its image"),
                          (["env.robot.goal_radius=12"],  # obs5's starts are 12-16 m from the goal
                           "env.robot.goal_radius: must be below scenario obs5's start-goal distances (from 12 m)"),
                          (["out=/proc/eval"], "out: no folder can be made in /proc"),
                          (["env.robot.v_max=3.5"], "env.robot.v_max: 0.35 m a step"),
                          (["env.laser.max_range=0.2"], "env.laser.max_range: must exceed env.robot.radius")):
        # (an evaluation of one short episode, should a case not be refused)
        assert evaluate.main([f"out={tmp_path / 'x'}", "scenarios=obs5", "episodes=1", "max_steps=1", *args]) == 2
        assert message in capsys.readouterr().err
    assert afile.read_text() == "keep me" and not (tmp_path / "x").exists()


def test_episode_table_scores_outcomes_by_the_collision_allowance():
    """Three hand-made episodes (0.1 m per step along x, dt 0.1 s): one reaches the goal at its third
    step after touching something at its second, one reaches it cleanly at its fourth, one never does."""
    steps, episodes = 5, 3
    moved = np.minimum(np.arange(1, steps + 1)[:, None], np.array([3, 4, 5])[None, :]) * 0.1  # frozen once done
    position = np.stack([moved, np.zeros_like(moved)], axis=-1)
    valid = np.arange(steps)[:, None] < np.array([3, 4, 5])[None, :]
    reached, collided = np.zeros((steps, episodes), bool), np.zeros((steps, episodes), bool)
    reached[2, 0], reached[3, 1], collided[1, 0] = True, True, True
    rec = evaluate.Record(position=position, speed=np.full((steps, episodes), 1.0), collided=collided,
                          clearance=np.ones((steps, episodes)), valid=valid, reached=reached,
                          crowd=np.zeros((steps, episodes, 1, 2)), crowd_active=None, crowd_radius=None)
    start, shortest = np.zeros((episodes, 3)), np.array([0.3, 0.4, 1.0])
    strict = evaluate.episode_table(start, rec, shortest, 0.1, 0)
    np.testing.assert_array_equal(strict["collisions"], [1, 0, 0])
    np.testing.assert_array_equal(strict["success"], [0, 1, 0])
    np.testing.assert_array_equal(strict["timeout"], [0, 0, 1])  # reached after a collision: neither
    np.testing.assert_allclose(strict["time_to_goal"], [np.nan, 0.4, np.nan])
    np.testing.assert_allclose(strict["spl"], [0.0, 1.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(strict["path_length"], [0.3, 0.4, 0.5], atol=1e-6)
    lenient = evaluate.episode_table(start, rec, shortest, 0.1, 1)
    np.testing.assert_array_equal(lenient["success"], [1, 1, 0])
    np.testing.assert_allclose(lenient["time_to_goal"], [0.3, 0.4, np.nan])
    np.testing.assert_allclose(lenient["spl"], [1.0, 1.0, 0.0], atol=1e-6)


def test_episode_table_counts_the_jerk_of_starting_from_rest():
    """Every episode starts at rest: the episode table puts speed 0 before the first step's. Three episodes
    of 5 steps (dt 0.1 s): at 1 m/s from the first step (speeds 0, 1, 1, 1, 1, 1: second differences -1, 0,
    0, 0 m/s), reaching 1 m/s in two steps (0, 0.5, 1, 1, 1, 1: 0, -0.5, 0, 0), stopping from 1 m/s in two
    (0, 1, 0.5, 0, 0, 0: -1.5, 0, 0.5, 0). Mean |jerk| = |second difference| / dt^2 over the 4 triples:
    25, 12.5 and 50 m/s^3 (from the first command instead of rest: 0, 25 and 25)."""
    steps, episodes = 5, 3
    speed = np.array([[1.0, 1.0, 1.0, 1.0, 1.0], [0.5, 1.0, 1.0, 1.0, 1.0], [1.0, 0.5, 0.0, 0.0, 0.0]]).T
    position = np.stack([np.cumsum(speed * 0.1, axis=0), np.zeros_like(speed)], axis=-1)
    none = np.zeros((steps, episodes), bool)
    rec = evaluate.Record(position=position, speed=speed, collided=none, clearance=np.ones((steps, episodes)),
                          valid=np.ones((steps, episodes), bool), reached=none,
                          crowd=np.zeros((steps, episodes, 1, 2)), crowd_active=None, crowd_radius=None)
    table = evaluate.episode_table(np.zeros((episodes, 3)), rec, np.ones(episodes), 0.1, 0)
    np.testing.assert_allclose(table["mean_abs_jerk"], [25.0, 12.5, 50.0], rtol=1e-5)


def test_planners_that_would_share_a_label_exit_2(capsys, tmp_path):
    """Runs are labelled by their folder name, so two runs named alike (or a planner listed twice) would
    mix their rows in the tables: refused before anything runs."""
    runs = []
    for parent in ("paper", "quick"):
        run = tmp_path / parent / "agent1_seed0"
        (run / "checkpoints").mkdir(parents=True)
        (run / "config.yaml").write_text(cli.to_yaml(TrainConfig()))
        runs.append(str(run))
    assert evaluate.check_planner(runs[0]) == "agent 1 (agent1_seed0)"
    for planners in (",".join(runs), "dwa,mppi,dwa"):
        assert evaluate.main([f"planners={planners}", f"out={tmp_path / 'x'}"]) == 2
        assert "share the label" in capsys.readouterr().err
        assert not (tmp_path / "x").exists()


def test_merge_refuses_a_planner_in_two_folders(cli_out, tmp_path, capsys):
    out, _ = cli_out
    assert merge_eval.main([str(out), str(out), "--out", str(tmp_path / "merged")]) == 2
    assert "DWA" in capsys.readouterr().err and not (tmp_path / "merged").exists()


def test_bar_charts_accept_intervals_that_round_past_the_mean(tmp_path):
    rows = [{"planner": "p", "scenario": "obs5", "metric": m, "mean": 1.0, "ci_low": 0.7, "ci_high": 1.0 - 1e-7,
             "episodes": 10} for m in evaluate.METRICS]
    evaluate.bar_charts(tmp_path, rows, ["p"], ["obs5"])
    assert (tmp_path / "bars_success.png").read_bytes()[:4] == b"\x89PNG"
