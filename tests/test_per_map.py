"""experiments/per_map.py: per-map tallies against hand-counted episodes, and its input errors."""

import csv

import pytest

from experiments import per_map
from holonav_jax.metrics import wilson_interval

COLUMNS = ["planner", "scenario", "episode", "map", "success", "collisions", "timeout", "path_length"]
# planner A on 2 maps, 6 episodes: map 0 (episodes 0, 2, 4) succeeds twice and times out once;
# map 1 (episodes 1, 3, 5) collides twice (one of them still arriving) and times out once
EPISODES = [("A", "office", 0, 0, 1, 0, 0, 20.0), ("A", "office", 1, 1, 0, 2, 0, 5.0),
            ("A", "office", 2, 0, 1, 0, 0, 22.0), ("A", "office", 3, 1, 1, 1, 0, 9.0),
            ("A", "office", 4, 0, 0, 0, 1, 50.0), ("A", "office", 5, 1, 0, 0, 1, 60.0),
            ("B", "obs5", 0, 0, 1, 0, 0, 16.0)]


def _write(path, rows, columns=COLUMNS):
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, columns, extrasaction="ignore")
        w.writeheader()
        w.writerows(dict(zip(COLUMNS, r)) for r in rows)
    return path


def test_each_map_is_tallied_on_its_own_episodes(tmp_path):
    rows = per_map.per_map(per_map.read_rows([_write(tmp_path / "episodes.csv", EPISODES)], None))
    got = {(r.planner, r.scenario, r.map): r for r in rows}
    assert [k for k in got] == [("A", "office", "0"), ("A", "office", "1"), ("A", "office", "all"),
                                ("B", "obs5", "0"), ("B", "obs5", "all")]
    m0, m1, both = got["A", "office", "0"], got["A", "office", "1"], got["A", "office", "all"]
    assert (m0.episodes, m0.success, m0.timeouts, m0.collided, m0.mean_path_m) == (3, 2 / 3, 1, 0, 92.0 / 3)
    assert (m1.episodes, m1.success, m1.timeouts, m1.collided, m1.mean_path_m) == (3, 1 / 3, 1, 2, 74.0 / 3)
    assert (both.episodes, both.success, both.timeouts, both.collided) == (6, 0.5, 2, 2)
    assert (m0.low, m0.high) == wilson_interval(2, 3) and (both.low, both.high) == wilson_interval(3, 6)
    table = per_map.markdown(rows)
    assert "### office" in table and "| A | 1 | 3 | 0.33 [" in table and "| B | all | 1 | 1.00 [" in table


def test_files_without_a_map_column_need_the_map_count(tmp_path, capsys):
    old = _write(tmp_path / "old.csv", EPISODES[:6], [c for c in COLUMNS if c != "map"])
    with pytest.raises(per_map.InputError, match="--maps"):
        per_map.read_rows([old], None)
    # episode % 2 is the map of every episode above: the same tallies as from the column
    assert per_map.per_map(per_map.read_rows([old], 2)) == per_map.per_map(
        per_map.read_rows([_write(tmp_path / "new.csv", EPISODES[:6])], None))
    assert per_map.main([str(old)]) == 2 and "--maps" in capsys.readouterr().err
    # a built-in scenario keeps its own single map whatever --maps says
    builtin = _write(tmp_path / "builtin.csv", [("B", "obs5", e, 0, 1, 0, 0, 16.0) for e in range(3)],
                     [c for c in COLUMNS if c != "map"])
    assert [r.map for r in per_map.per_map(per_map.read_rows([builtin], 4))] == ["0", "all"]
    assert [r.map for r in per_map.per_map(per_map.read_rows([builtin], None))] == ["0", "all"]
    assert per_map.main([str(old), "--maps", "0"]) == 2 and "--maps must be at least 1" in capsys.readouterr().err


def test_an_unknown_scenario_or_file_is_named(tmp_path, capsys):
    path = _write(tmp_path / "episodes.csv", EPISODES)
    assert per_map.main([str(tmp_path), "--scenario", "running"]) == 2
    assert "--scenario running: not in the episodes (they hold obs5, office)" in capsys.readouterr().err
    assert per_map.main([str(tmp_path / "nothing")]) == 2 and "no such file" in capsys.readouterr().err
    assert per_map.main([str(_write(tmp_path / "header.csv", []))]) == 2
    assert "no episodes in" in capsys.readouterr().err
    assert per_map.main([str(path), "--scenario", "obs5"]) == 0
    out = capsys.readouterr().out
    assert "### obs5" in out and "office" not in out


def test_an_evaluation_passed_twice_is_refused(tmp_path, capsys):
    """Its episodes would be counted twice (300 of 150, and a narrower interval)."""
    path = _write(tmp_path / "episodes.csv", EPISODES)
    with pytest.raises(per_map.InputError, match=r"episode 0 of 'A' on office is in .*episodes.csv and in"):
        per_map.read_rows([path, tmp_path], None)
    assert per_map.main([str(path), str(path)]) == 2 and "pass each evaluation once" in capsys.readouterr().err
    results = tmp_path / "results.csv"
    results.write_text("planner,scenario,metric,mean\nA,office,success,0.5\n")  # the other table
    assert per_map.main([str(results)]) == 2
    assert "not an evaluation's table (no episode column)" in capsys.readouterr().err


def test_evaluations_of_other_settings_or_maps_are_refused(tmp_path, capsys):
    """Two folders of one ROS map scenario whose map files differ (their sha256): the same map numbers are
    other start-goal pairs, so they are not tallied together (exit 2); with the same settings they are."""
    from holonav_jax import evaluate

    settings = {"max_steps": 600, "episodes": 3, evaluate.MAP_HASHES: {"office": "aa"}}
    first, second = tmp_path / "first", tmp_path / "second"
    for folder, planner in ((first, "A"), (second, "B")):
        folder.mkdir()
        _write(folder / "episodes.csv", [(planner, *r[1:]) for r in EPISODES if r[1] == "office"])
    evaluate.write_settings(first, settings)
    evaluate.write_settings(second, {**settings, evaluate.MAP_HASHES: {"office": "bb"}})
    assert per_map.main([str(first), str(second)]) == 2
    assert "scenario office ran on different map files" in capsys.readouterr().err
    evaluate.write_settings(second, {**settings, "max_steps": 200})
    assert per_map.main([str(first / "episodes.csv"), str(second)]) == 2
    assert "max_steps differs" in capsys.readouterr().err
    evaluate.write_settings(second, settings)
    assert per_map.main([str(first), str(second)]) == 0
    assert "| A | all | 6 |" in capsys.readouterr().out
