"""Evaluation: the classic planners on simple maps, the evaluator's determinism, the CLI."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from holonav_jax import evaluate, scenarios

STEPS = 150
EMPTY = scenarios.Scenario("empty", "empty 10 m map", dynamic=0, known_static=0, unknown_static=0, size=100,
                           goal_distance_min=5.0, goal_distance_max=7.0, num_maps=2, seed=1)


@pytest.mark.parametrize("name", ["dwa", "mppi"])
def test_classic_planner_reaches_the_goal_on_an_empty_map(name):
    env_for = lambda agent: evaluate.env_for(agent, STEPS)  # noqa: E731
    policy = evaluate.load_policy(name, env_for)
    env = env_for(policy.agent)
    params = scenarios.build_params(env, EMPTY)
    start, rec = evaluate.run_episodes(env, params, policy, EMPTY, 2, STEPS)
    table = evaluate.episode_table(start, rec, np.full(2, 5.0), env.config.robot.dt, 0)
    np.testing.assert_array_equal(table["success"], [1.0, 1.0])
    np.testing.assert_array_equal(table["collisions"], [0.0, 0.0])
    assert np.all(table["time_to_goal"] < 12.0)  # 5-7 m at <= 1 m/s, with turning


@pytest.fixture(scope="module")
def cli_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("eval")
    args = ["planners=dwa,mppi", "scenarios=obs5,running", "episodes=2", f"max_steps={STEPS}", f"out={out}",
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


def test_same_seeds_give_identical_numbers(cli_out, tmp_path):
    out, args = cli_out
    again = [a if not a.startswith("out=") else f"out={tmp_path}" for a in args]
    assert evaluate.main(again) == 0
    assert _rows(tmp_path / "results.csv") == _rows(out / "results.csv")


@pytest.mark.parametrize("args, name", [
    (["planners=dwa,astar"], "astar"),
    (["planners=runs/does_not_exist"], "runs/does_not_exist"),
    (["scenarios=obs5,moon"], "moon"),
    (["episodes=0"], "episodes"),
    (["colour=red"], "colour"),
])
def test_bad_input_exits_2_naming_it(args, name, capsys, tmp_path):
    assert evaluate.main([*args, f"out={tmp_path / 'x'}"]) == 2
    assert name in capsys.readouterr().err
    assert not (tmp_path / "x").exists()  # nothing heavy ran, nothing was written
