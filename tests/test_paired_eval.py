"""experiments/paired_eval.py: paired statistics against hand-computed cases, and its input errors."""

import csv
import math

import numpy as np
import pytest

from experiments import paired_eval

COLUMNS = ["planner", "scenario", "episode", "success", "path_length"]


def write_episodes(path, rows):
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, COLUMNS)
        w.writeheader()
        w.writerows(dict(zip(COLUMNS, r)) for r in rows)
    return path


def test_mcnemar_exact_p_values_by_hand():
    # 5 discordant episodes all one way: P(X = 0) = 1/32 on each side
    assert paired_eval.mcnemar_p(0, 5) == pytest.approx(2 / 32)
    assert paired_eval.mcnemar_p(4, 1) == pytest.approx(2 * (1 + 5) / 32)
    assert paired_eval.mcnemar_p(3, 3) == 1.0  # the doubled tail passes 1 and is capped
    assert paired_eval.mcnemar_p(0, 0) == 1.0  # no discordant episode: no evidence
    # 1,030 discordant episodes (2^1030 overflows a float): near the normal approximation with continuity
    # correction, z = (30 - 1) / sqrt(1030) = 0.904, p = 0.366
    assert paired_eval.mcnemar_p(500, 530) == pytest.approx(0.366, abs=0.002)


def test_path_difference_counts_only_episodes_both_succeeded(tmp_path):
    # episode 2: A collided after 3 m, a shorter "path" that must not count
    rows = [("A", "s", 0, 1, 10.0), ("A", "s", 1, 1, 12.0), ("A", "s", 2, 0, 3.0), ("A", "s", 3, 1, 11.0),
            ("B", "s", 0, 1, 11.0), ("B", "s", 1, 1, 12.5), ("B", "s", 2, 1, 14.0), ("B", "s", 3, 1, 13.0)]
    table = paired_eval.read_episodes([write_episodes(tmp_path / "e.csv", rows)])
    (row,) = paired_eval.comparisons(table, "path_length", None, None, both_succeeded=True)
    d = np.array([-1.0, -0.5, -2.0])
    half = 4.302653 * d.std(ddof=1) / math.sqrt(3)  # t_{0.975, 2} (tables)
    assert (row.first, row.second, row.pairs) == ("A", "B", 3)
    assert (row.mean_first, row.mean_second) == pytest.approx((11.0, 12.166666666666666))
    assert row.difference == pytest.approx(d.mean())
    assert (row.low, row.high) == pytest.approx((d.mean() - half, d.mean() + half))
    t = abs(d.mean()) / (d.std(ddof=1) / math.sqrt(3))
    assert row.p_value == pytest.approx(1 - t / math.sqrt(2 + t * t))  # the paired t test: 2 dof in closed form

    (every,) = paired_eval.comparisons(table, "path_length", None, None, both_succeeded=False)
    assert every.pairs == 4 and every.difference == pytest.approx(np.mean([-1.0, -0.5, -11.0, -2.0]))


def test_equal_differences_are_certain_and_fewer_than_two_pairs_have_no_test():
    """Every paired difference the same: no spread, so p is 0 for a non-zero difference and 1 for none
    (the t statistic would divide by 0); one pair alone gives no figures."""
    def episodes(values):
        return {e: {"path_length": v, "success": 1} for e, v in enumerate(values)}

    a = episodes([10.0, 12.0, 11.0])
    n, mean_a, mean_b, diff, low, high, p = paired_eval.compare(a, episodes([9.5, 11.5, 10.5]), "path_length", True)
    assert (n, mean_a, mean_b, p) == (3, 11.0, 10.5, 0.0) and diff == low == high == 0.5
    assert paired_eval.compare(a, a, "path_length", True)[3:] == (0.0, 0.0, 0.0, 1.0)
    alone = paired_eval.compare({0: {"path_length": 3.0, "success": 1}}, {0: {"path_length": 2.0, "success": 1}},
                                "path_length", True)
    assert alone[0] == 1 and all(math.isnan(x) for x in alone[1:])


def test_success_difference_uses_the_discordant_episodes(tmp_path):
    a = [1, 1, 1, 1, 1, 0, 1]
    b = [1, 0, 0, 0, 1, 0, 0]  # A alone succeeds in 4 episodes, B alone in none
    rows = [("A", "s", i, v, 10.0) for i, v in enumerate(a)] + [("B", "s", i, v, 10.0) for i, v in enumerate(b)]
    table = paired_eval.read_episodes([write_episodes(tmp_path / "e.csv", rows)])
    (row,) = paired_eval.comparisons(table, "success", ["s"], "B", both_succeeded=True)
    assert row.pairs == 7 and row.difference == pytest.approx(6 / 7 - 2 / 7)
    assert row.p_value == pytest.approx(2 / 16)
    assert (row.only_first, row.only_second) == (4, 0)
    assert "| s | A | B | 7 | 0.857 | 0.286 | +0.571 | 4 | 0 | 0.125 |" in paired_eval.markdown([row], "success")


def test_bad_input_is_named(tmp_path, capsys):
    first = write_episodes(tmp_path / "one.csv", [("A", "s", 0, 1, 1.0), ("B", "s", 0, 1, 2.0)])
    clash = write_episodes(tmp_path / "two.csv", [("A", "s", 0, 1, 1.0)])
    other = write_episodes(tmp_path / "three.csv", [("C", "s", 5, 1, 1.0)])
    with pytest.raises(paired_eval.InputError, match="'A' on s is in both"):
        paired_eval.read_episodes([first, clash])
    with pytest.raises(paired_eval.InputError, match="different episodes"):
        paired_eval.comparisons(paired_eval.read_episodes([first, other]), "success", None, None, True)
    assert paired_eval.main([str(first), "--metric", "pathlen"]) == 2
    assert "--metric: 'pathlen'" in capsys.readouterr().err
    assert paired_eval.main([str(first), "--reference", "Z"]) == 2
    assert "--reference: 'Z'" in capsys.readouterr().err
    assert paired_eval.main([str(first), "--scenario", "x"]) == 2
    assert "--scenario: 'x'" in capsys.readouterr().err
    assert paired_eval.main([str(tmp_path / "missing.csv")]) == 2
    notes = tmp_path / "notes.csv"
    notes.write_text("title,text\nx,y\n")
    assert paired_eval.main([str(notes)]) == 2  # not a traceback
    assert f"{notes}: not an evaluation's table (no planner, scenario, episode column)" in capsys.readouterr().err


def test_evaluations_of_other_settings_or_maps_are_not_paired(tmp_path, capsys):
    """The files' eval_config.yaml must agree (what merge_eval requires): another max_collisions changes
    what success means, another map file under the same scenario name other episodes."""
    from holonav_jax import evaluate

    folders = [tmp_path / "a", tmp_path / "b"]
    files = []
    for folder, planner in zip(folders, ("A", "B")):
        folder.mkdir()
        files.append(write_episodes(folder / "episodes.csv", [(planner, "map_office", 0, 1, 1.0)]))
    settings = {"max_steps": 600, "max_collisions": 0, evaluate.MAP_HASHES: {"map_office": "1f"}}
    evaluate.write_settings(folders[0], settings)
    evaluate.write_settings(folders[1], settings)
    assert paired_eval.main(list(map(str, files))) == 0
    assert "| map_office | A | B | 1 |" in capsys.readouterr().out
    evaluate.write_settings(folders[1], {**settings, "max_collisions": 1})
    assert paired_eval.main(list(map(str, files))) == 2
    assert "max_collisions differs" in capsys.readouterr().err
    evaluate.write_settings(folders[1], {**settings, evaluate.MAP_HASHES: {"map_office": "2e"}})
    assert paired_eval.main(list(map(str, files))) == 2
    assert "map_office ran on different map files" in capsys.readouterr().err
    (folders[1] / evaluate.SETTINGS_FILE).unlink()  # an evaluation from before the settings were kept
    assert paired_eval.main(list(map(str, files))) == 0
    assert "no eval_config.yaml beside it" in capsys.readouterr().err


def test_a_file_without_episodes_is_named(tmp_path, capsys):
    empty = write_episodes(tmp_path / "empty.csv", [])
    assert paired_eval.main([str(empty)]) == 2 and "no episodes in" in capsys.readouterr().err


def test_shared_episodes_pair_an_evaluation_with_the_first_episodes_of_a_longer_one(tmp_path, capsys):
    # B ran episodes 0-4, A the first 3 of them: only those 3 pair (A alone succeeds in 0 and 2)
    rows = [("A", "s", e, v, 10.0) for e, v in enumerate([1, 1, 1])]
    rows += [("B", "s", e, v, 10.0) for e, v in enumerate([0, 1, 0, 1, 1])]
    path = write_episodes(tmp_path / "e.csv", rows)
    table = paired_eval.read_episodes([path])
    with pytest.raises(paired_eval.InputError, match="--shared-episodes"):
        paired_eval.comparisons(table, "success", None, None, True)
    (row,) = paired_eval.comparisons(table, "success", None, None, True, shared_episodes=True)
    assert (row.pairs, row.mean_first, row.mean_second) == (3, 1.0, pytest.approx(1 / 3))
    assert row.p_value == pytest.approx(2 / 4)  # 2 discordant, both one way: 2 x (1/2)^2
    assert paired_eval.main([str(path), "--shared-episodes"]) == 0
    assert "| s | A | B | 3 | 1.000 | 0.333 | +0.667 | 2 | 0 | 0.5 |" in capsys.readouterr().out
    disjoint = write_episodes(tmp_path / "d.csv", [("A", "s", 0, 1, 1.0), ("B", "s", 1, 1, 1.0)])
    with pytest.raises(paired_eval.InputError, match="A against B on s: the two planners share no episode"):
        paired_eval.comparisons(paired_eval.read_episodes([disjoint]), "success", None, None, True, True)


def test_pooled_row_tests_the_episodes_of_every_scenario_together(tmp_path):
    # s1: A alone succeeds in 3 episodes; s2: A alone in 2, B alone in 1. Pooled: 5 against 1 of the 12
    # episodes (with episode 9 of each, where both succeed)
    a = {"s1": [1, 1, 1, 0], "s2": [1, 1, 0, 1, 1, 0]}
    b = {"s1": [0, 0, 0, 0], "s2": [0, 0, 1, 1, 1, 0]}
    rows = [(p, s, e, v, 10.0 + e) for p, runs in (("A", a), ("B", b)) for s, vs in runs.items()
            for e, v in enumerate(vs)]
    rows += [("A", "s1", 9, 1, 5.0), ("B", "s1", 9, 1, 7.0)]  # both succeed: a path length to pool
    rows += [("A", "s2", 9, 1, 6.0), ("B", "s2", 9, 1, 6.5)]
    table = paired_eval.read_episodes([write_episodes(tmp_path / "e.csv", rows)])
    *per_scenario, pooled = paired_eval.comparisons(table, "success", None, "B", True, pooled=True)
    assert [r.scenario for r in per_scenario] == ["s1", "s2"] and pooled.scenario == "pooled over 2 scenarios"
    assert pooled.pairs == 12 and pooled.mean_first == pytest.approx(9 / 12)
    assert pooled.mean_second == pytest.approx(5 / 12)
    assert pooled.p_value == pytest.approx(2 * (1 + 6) / 64)  # Binomial(6, 1/2): P(X <= 1), doubled
    (*_, path) = paired_eval.comparisons(table, "path_length", None, "B", True, pooled=True)
    # both succeeded: s1 episode 9 (-2.0), s2 episodes 3, 4 (0, 0) and 9 (-0.5)
    d = np.array([-2.0, 0.0, 0.0, -0.5])
    assert path.pairs == 4 and path.difference == pytest.approx(d.mean())
    half = 3.182446 * d.std(ddof=1) / 2  # t_{0.975, 3} (tables)
    assert (path.low, path.high) == pytest.approx((d.mean() - half, d.mean() + half))


def test_only_reads_the_named_planners_of_a_file(tmp_path, capsys):
    """Two files hold planner T (an older and a newer evaluation): --only picks one of them."""
    old = write_episodes(tmp_path / "old.csv", [("T", "s", 0, 0, 1.0), ("A", "s", 0, 1, 1.0)])
    new = write_episodes(tmp_path / "new.csv", [("T", "s", 0, 1, 1.0)])
    assert paired_eval.main([str(old), str(new)]) == 2
    assert "'T' on s is in both" in capsys.readouterr().err
    assert paired_eval.main([str(old), str(new), "--only", str(old), "A"]) == 0
    assert "| s | A | T | 1 | 1.000 | 1.000 | +0.000 | 0 | 0 | 1 |" in capsys.readouterr().out  # the new T: 1
    table = paired_eval.read_episodes([old, new], {old: {"A"}})
    assert sorted(table) == [("A", "s"), ("T", "s")] and table["T", "s"][0]["success"] == 1.0
    assert paired_eval.main([str(old), "--only", str(old), "X"]) == 2
    assert "--only: " in (err := capsys.readouterr().err) and "holds no planner 'X' (it holds A, T)" in err
    assert paired_eval.main([str(old), "--only", str(tmp_path / "other.csv"), "A"]) == 2
    assert "is not among the files" in capsys.readouterr().err


def test_holm_adjusts_by_hand_and_keeps_the_order(tmp_path, capsys):
    # sorted 0.01, 0.02, 0.04 (m = 3): 0.03, max(0.03, 0.04) = 0.04, max(0.04, 0.04) = 0.04; a NaN is no test
    assert paired_eval.holm([0.04, 0.01, math.nan, 0.02]) == pytest.approx([0.04, 0.03, math.nan, 0.04],
                                                                         nan_ok=True)
    assert paired_eval.holm([0.5, 0.6]) == pytest.approx([1.0, 1.0])  # capped at 1
    assert paired_eval.holm([0.3, 0.01]) == pytest.approx([0.3, 0.02])  # the step-down: 0.3 x 1
    assert paired_eval.holm([0.011, 0.01]) == pytest.approx([0.02, 0.02])  # never below a smaller p's
    # two scenarios, A alone succeeds in 5 of s1 (p 1/16) and in 1 of s2 (p 1): Holm 2/16 and 1
    rows = [("A", s, e, 1, 1.0) for s in ("s1", "s2") for e in range(5)]
    rows += [("B", "s1", e, 0, 1.0) for e in range(5)] + [("B", "s2", e, int(e > 0), 1.0) for e in range(5)]
    path = write_episodes(tmp_path / "e.csv", rows)
    assert paired_eval.main([str(path), "--holm"]) == 0
    out = capsys.readouterr().out
    assert "| Holm p |" in out.splitlines()[0] and out.splitlines()[1].count("---") == 11
    assert "| s1 | A | B | 5 | 1.000 | 0.000 | +1.000 | 5 | 0 | 0.0625 | 0.125 |" in out
    assert "| s2 | A | B | 5 | 1.000 | 0.800 | +0.200 | 1 | 0 | 1 | 1 |" in out


def test_pooled_with_shared_episodes_and_holm_by_kind_of_row(tmp_path, capsys):
    """--pooled --shared-episodes pools the shared episodes only; a pair sharing one scenario gets no
    pooled row; --holm adjusts the per-scenario rows and the pooled rows as two families."""
    # A ran episodes 0-5 of s1 and s2, B only 0-3: pooled over the 8 shared (A alone succeeds in 4)
    rows = [("A", s, e, 1, 1.0) for s in ("s1", "s2") for e in range(6)]
    rows += [("B", s, e, int(e >= 2), 1.0) for s in ("s1", "s2") for e in range(4)]
    rows += [("C", "s1", e, 0, 1.0) for e in range(6)]  # C ran s1 only
    path = write_episodes(tmp_path / "e.csv", rows)
    table = paired_eval.read_episodes([path])
    got = paired_eval.comparisons(table, "success", None, "A", True, shared_episodes=True, pooled=True)
    pooled = [r for r in got if r.scenario.startswith("pooled")]
    assert [(r.first, r.pairs, r.only_first, r.only_second) for r in pooled] == [("B", 8, 0, 4)]
    assert pooled[0].p_value == pytest.approx(2 / 16)
    adjusted = paired_eval.holm_by_kind(got)
    per_scenario = [r.p_value for r in got if not r.scenario.startswith("pooled")]
    assert adjusted[-1] == pytest.approx(2 / 16)  # alone in its family: unchanged
    assert adjusted[:-1] == pytest.approx(paired_eval.holm(per_scenario))
    assert paired_eval.main([str(path), "--reference", "A", "--shared-episodes", "--pooled", "--holm"]) == 0
    assert "| pooled over 2 scenarios | B | A | 8 |" in capsys.readouterr().out


def test_only_merges_two_spellings_of_one_file(tmp_path):
    path = write_episodes(tmp_path / "e.csv", [("A", "s", 0, 1, 1.0), ("B", "s", 0, 1, 2.0), ("C", "s", 0, 0, 1.0)])
    other_spelling = tmp_path / "sub" / ".." / "e.csv"
    (tmp_path / "sub").mkdir()
    table = paired_eval.read_episodes([path], {path: {"A"}, other_spelling: {"B"}})
    assert sorted(p for p, _ in table) == ["A", "B"]


def test_map_settings_matter_only_between_evaluations_that_ran_a_map(tmp_path, capsys):
    """The goal distances and pedestrians of a ROS map scenario do not shape the built-in scenarios'
    episodes: a built-in evaluation pairs with a map one whatever they were; two map evaluations must agree."""
    from holonav_jax import evaluate

    base = {"max_steps": 600, "max_collisions": 0, "map_goal_distance_min": 3.0, "scenarios": "all"}
    office = {**base, "map_goal_distance_min": 8.0, "scenarios": "map:maps/office.yaml",
              evaluate.MAP_HASHES: {"map_office": "1f"}}
    files = []
    for name, settings, scenario in (("builtin", base, "obs5"), ("office", office, "map_office"),
                                     ("office_near", {**office, "map_goal_distance_min": 4.0}, "map_office")):
        (tmp_path / name).mkdir()
        files.append(write_episodes(tmp_path / name / "episodes.csv", [(name, scenario, 0, 1, 1.0)]))
        evaluate.write_settings(tmp_path / name, settings)
    assert paired_eval.check_settings(files[:2]) == []
    with pytest.raises(paired_eval.InputError, match="map_goal_distance_min differs"):
        paired_eval.check_settings(files)
    old_office = {k: v for k, v in office.items() if k != evaluate.MAP_HASHES}  # before the hashes were kept
    evaluate.write_settings(tmp_path / "office", old_office)
    with pytest.raises(paired_eval.InputError, match="map_goal_distance_min differs"):
        paired_eval.check_settings(files[1:])
