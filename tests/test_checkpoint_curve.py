"""experiments/checkpoint_curve.py: checkpoint rows found by their labels, sorted by update, with env
steps from the run's config; its input errors."""

import csv

import pytest

from experiments import checkpoint_curve
from holonav_jax import cli
from holonav_jax.train_config import TrainConfig

COLUMNS = ["planner", "scenario", "metric", "mean", "ci_low", "ci_high", "episodes"]


def write_results(folder, rows):
    folder.mkdir(parents=True, exist_ok=True)
    with (folder / "results.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(COLUMNS)
        w.writerows(rows)
    return folder


ROWS = [("agent 1 (r, update 8)", "obs5", "success", 0.9, 0.8, 0.95, 150),
        ("agent 1 (r, update 4)", "obs5", "success", 0.5, 0.4, 0.6, 150),
        ("agent 1 (r, update 4)", "obs5", "path_length", 14.0, 13.0, 15.0, 150),
        ("agent 1 (r, seed 1, update 4)", "obs5", "success", 0.7, 0.6, 0.8, 150),
        ("agent 1 (r)", "obs5", "success", 0.99, 0.9, 1.0, 150),  # the latest checkpoint: no update
        ("DWA", "obs5", "success", 0.8, 0.7, 0.9, 30)]


def test_labels_of_checkpoints_are_parsed_and_others_left_out():
    assert checkpoint_curve.series_key("agent 3 (a3_s0_v19, update 280)") == ("agent 3 (a3_s0_v19)", 280)
    assert checkpoint_curve.series_key("agent 3 (x, seed 2, update 7)") == ("agent 3 (x, seed 2)", 7)
    assert checkpoint_curve.series_key("agent 3 (x, seed 2)") is None
    assert checkpoint_curve.series_key("TEB-like (JAX)") is None


def test_series_sorted_by_update_with_env_steps_from_the_runs_config(tmp_path, capsys):
    folder = write_results(tmp_path / "eval", ROWS)
    office = write_results(tmp_path / "office",
                           [("agent 1 (r, update 8)", "map_office", "success", 0.1, 0.05, 0.2, 150)])
    series = checkpoint_curve.read_series([folder, office], "success")
    assert list(series) == ["agent 1 (r)", "agent 1 (r, seed 1)"]
    assert series["agent 1 (r)"]["obs5"] == [checkpoint_curve.Point(4, 0.5, 0.4, 0.6),
                                             checkpoint_curve.Point(8, 0.9, 0.8, 0.95)]
    assert series["agent 1 (r)"]["map_office"] == [checkpoint_curve.Point(8, 0.1, 0.05, 0.2)]
    runs = tmp_path / "runs"
    (runs / "r").mkdir(parents=True)
    (runs / "r" / "config.yaml").write_text(cli.to_yaml(TrainConfig(num_envs=64)))
    assert checkpoint_curve.steps_per_update("agent 1 (r, seed 1)", runs) == 64 * TrainConfig().ppo.rollout_steps
    assert checkpoint_curve.steps_per_update("agent 1 (other)", runs) is None
    figure = tmp_path / "fig" / "curve.png"
    assert checkpoint_curve.main([str(folder), str(office), "--runs-dir", str(runs), "--run", "agent 1 (r)",
                                  "--out", str(figure)]) == 0
    out = capsys.readouterr().out
    steps = 8 * 64 * TrainConfig().ppo.rollout_steps
    assert "| update | env steps | obs5 | map_office |" in out and f"| 8 | {steps:,} | 0.90 | 0.10 |" in out
    assert "| 4 | " in out and "seed 1" not in out  # --run keeps that run only
    assert figure.stat().st_size > 0


def test_bad_input_exits_2_naming_it(tmp_path, capsys):
    folder = write_results(tmp_path / "eval", ROWS)
    assert checkpoint_curve.main([str(folder), "--metric", "spl"]) == 2
    assert "--metric: 'spl'" in capsys.readouterr().err
    assert checkpoint_curve.main([str(folder), "--run", "agent 9 (z)"]) == 2
    assert "--run: 'agent 9 (z)'" in capsys.readouterr().err
    assert checkpoint_curve.main([str(tmp_path / "missing")]) == 2
    assert "no such file" in capsys.readouterr().err
    latest_only = write_results(tmp_path / "latest", [ROWS[4], ROWS[5]])
    assert checkpoint_curve.main([str(latest_only)]) == 2
    assert "no planner labelled with a checkpoint update" in capsys.readouterr().err
    copy = write_results(tmp_path / "copy", ROWS[:1])
    with pytest.raises(checkpoint_curve.InputError, match="update 8 on obs5 is in two files"):
        checkpoint_curve.read_series([folder, copy], "success")
