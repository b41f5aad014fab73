"""experiments/checkpoint_curve.py: checkpoint rows found by their labels, sorted by update, with env
steps from the run's config; its input errors."""

import csv

import pytest

from experiments import checkpoint_curve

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
    # env steps as the run logged them (here 1,000 per update for seed 0, 1,500 for seed 1)
    metrics = ["seed,update,env_steps"] + [f"{seed},{u},{u * (1000 + 500 * seed)}" for u in range(1, 9)
                                           for seed in (0, 1)]
    (runs / "r" / "metrics.csv").write_text("\n".join(metrics) + "\n")
    assert checkpoint_curve.env_steps("agent 1 (r, seed 1)", runs)[4] == 6000
    assert checkpoint_curve.env_steps("agent 1 (r)", runs)[8] == 8000  # the first seed's rows
    assert checkpoint_curve.env_steps("agent 1 (other)", runs) is None
    (runs / "r(2)").mkdir()  # a closing parenthesis in the folder's name
    (runs / "r(2)" / "metrics.csv").write_text("seed,update,env_steps\n0,3,30\n")
    assert checkpoint_curve.env_steps("agent 1 (r(2))", runs) == {3: 30}
    assert checkpoint_curve.series_key("agent 1 (r(2), update 3)") == ("agent 1 (r(2))", 3)
    figure = tmp_path / "fig" / "curve.png"
    assert checkpoint_curve.main([str(folder), str(office), "--runs-dir", str(runs), "--run", "agent 1 (r)",
                                  "--out", str(figure)]) == 0
    out = capsys.readouterr().out
    assert "| update | env steps | obs5 | map_office |" in out and "| 8 | 8,000 | 0.90 | 0.10 |" in out
    assert "| 4 | " in out and "seed 1" not in out  # --run keeps that run only
    assert "over the checkpoints" not in out  # the spread only with --summary
    assert figure.stat().st_size > 0


def test_bad_input_exits_2_naming_it(tmp_path, capsys):
    folder = write_results(tmp_path / "eval", ROWS)
    assert checkpoint_curve.main([str(folder), "--metric", "spl"]) == 2
    assert "--metric: 'spl'" in capsys.readouterr().err
    assert checkpoint_curve.main([str(folder), "--run", "agent 9 (z)"]) == 2
    assert "--run: 'agent 9 (z)'" in capsys.readouterr().err
    assert checkpoint_curve.main([str(tmp_path / "missing")]) == 2
    assert "no such file" in capsys.readouterr().err
    episodes = tmp_path / "episodes.csv"  # another kind of table
    episodes.write_text("planner,scenario,episode,success\nA,obs5,0,1\n")
    assert checkpoint_curve.main([str(episodes)]) == 2
    assert "not an evaluation's table (no metric, mean, ci_low, ci_high, episodes column)" in capsys.readouterr().err
    for out, message in ((tmp_path / "curve.md", "--out: must name a .png file"),
                         (episodes / "curve.png", f"--out: {episodes} is a file, not a folder")):
        assert checkpoint_curve.main([str(folder), "--out", str(out)]) == 2  # before the table is printed
        captured = capsys.readouterr()
        assert message in captured.err and not captured.out
    latest_only = write_results(tmp_path / "latest", [ROWS[4], ROWS[5]])
    assert checkpoint_curve.main([str(latest_only)]) == 2
    assert "no planner labelled with a checkpoint update" in capsys.readouterr().err
    copy = write_results(tmp_path / "copy", ROWS[:1])
    with pytest.raises(checkpoint_curve.InputError, match="update 8 on obs5 is in two files"):
        checkpoint_curve.read_series([folder, copy], "success")
    fewer = write_results(tmp_path / "fewer", [("agent 1 (r, update 12)", "obs5", "success", 0.9, 0.7, 1.0, 30)])
    assert checkpoint_curve.main([str(folder), str(fewer)]) == 2
    assert "agent 1 (r) on obs5: evaluated over different episode counts (150 at update 8, 30 at update 12)" \
        in capsys.readouterr().err


def test_evaluations_of_other_settings_are_not_joined(tmp_path, capsys):
    """The same scenario name with other goal distances (an office floor evaluated at 4-8 m and at
    8-20 m) would join one line: refused as merge_eval refuses it."""
    from holonav_jax import evaluate

    near = write_results(tmp_path / "near", ROWS[:1])
    far = write_results(tmp_path / "far", ROWS[1:2])
    settings = {"max_steps": 600, "map_goal_distance_min": 8.0, "map_goal_distance_max": 20.0,
                "scenarios": "map:maps/office.yaml"}
    evaluate.write_settings(far, settings)
    evaluate.write_settings(near, {**settings, "map_goal_distance_min": 4.0, "map_goal_distance_max": 8.0})
    assert checkpoint_curve.main([str(near), str(far)]) == 2
    assert "map_goal_distance" in capsys.readouterr().err
    evaluate.write_settings(near, settings)
    assert checkpoint_curve.main([str(near), str(far)]) == 0


def test_spread_over_checkpoints_by_hand(tmp_path, capsys):
    """Mean, sample sd and range over a run's checkpoints, each checkpoint once: 0.75, 0.05, 0.95 have
    mean 0.5833, sd sqrt(((0.1667)^2 + (0.5333)^2 + (0.3667)^2) / 2) = 0.4726."""
    P = checkpoint_curve.Point
    s = checkpoint_curve.spread([P(1, 0.75, 0, 1), P(2, 0.05, 0, 1), P(3, 0.95, 0, 1)])
    assert s.checkpoints == 3 and s.low == 0.05 and s.high == 0.95
    assert s.mean == pytest.approx(0.58333, abs=1e-5) and s.sd == pytest.approx(0.47258, abs=1e-5)
    one = checkpoint_curve.spread([P(1, 0.4, 0, 1)])
    assert one.mean == 0.4 and one.sd != one.sd  # nan: no spread from one checkpoint

    rows = [("agent 1 (a, update 4)", "office", "success", 0.9, 0.8, 1.0, 150),  # the shared start
            ("agent 1 (a, update 8)", "office", "success", 0.2, 0.1, 0.3, 150),
            ("agent 1 (a, update 12)", "office", "success", 0.4, 0.3, 0.5, 150),
            ("agent 1 (b, update 4)", "office", "success", 0.9, 0.8, 1.0, 150),
            ("agent 1 (b, update 8)", "office", "success", 0.8, 0.7, 0.9, 150)]
    folder = write_results(tmp_path / "eval", rows)
    series = checkpoint_curve.after_update(checkpoint_curve.read_series([folder], "success"), 4)
    assert [p.update for p in series["agent 1 (a)"]["office"]] == [8, 12]
    grouped = checkpoint_curve.panels(series, "scenario")
    assert list(grouped) == ["office"] and list(grouped["office"]) == ["agent 1 (a)", "agent 1 (b)"]
    assert grouped["office"]["agent 1 (b)"][1] == [P(8, 0.8, 0.7, 0.9)]
    assert list(checkpoint_curve.panels(series, "run")) == ["agent 1 (a)", "agent 1 (b)"]
    drawn = checkpoint_curve.plot(series, "success", {"agent 1 (a)": None, "agent 1 (b)": None},
                                  tmp_path / "p.png", by="scenario")
    assert drawn == [("office", ["agent 1 (a)", "agent 1 (b)"])]
    drawn = checkpoint_curve.plot(series, "success", {"agent 1 (a)": None, "agent 1 (b)": None},
                                  tmp_path / "p.png", by="run")
    assert drawn == [("agent 1 (a)", ["office"]), ("agent 1 (b)", ["office"])]
    # a scenario evaluated only at the start leaves that run's panel, not the run
    start_only = checkpoint_curve.after_update(
        {"agent 1 (a)": {"office": [P(4, 0.9, 0.8, 1.0)], "obs5": [P(4, 0.5, 0, 1), P(8, 0.6, 0, 1)]}}, 4)
    assert start_only == {"agent 1 (a)": {"obs5": [P(8, 0.6, 0, 1)]}}

    figure = tmp_path / "by_scenario.png"
    assert checkpoint_curve.main([str(folder), "--summary", "--after", "4", "--by", "scenario",
                                  "--runs-dir", str(tmp_path / "none"), "--out", str(figure)]) == 0
    out = capsys.readouterr().out
    assert "| agent 1 (a) | office | 2 | 8-12 | 0.30 | 0.14 | 0.20 | 0.40 |" in out
    assert "| agent 1 (b) | office | 1 | 8-8 | 0.80 |  | 0.80 | 0.80 |" in out
    assert "| 4 | " not in out  # --after leaves the start out of the per-update table too
    assert figure.stat().st_size > 0
    assert checkpoint_curve.main([str(folder), "--after", "8"]) == 2
    assert "--after: agent 1 (b) has no checkpoint after update 8" in capsys.readouterr().err
