"""experiments/stage7_pairs_table.py: a pair's roles found from the labels, its figures against hand
computation from small results.csv / episodes.csv files, and its input errors."""

import csv

import pytest

from experiments import stage7_pairs_table as table

RESULT_COLUMNS = ["planner", "scenario", "metric", "mean", "ci_low", "ci_high", "episodes"]
EPISODE_COLUMNS = ["planner", "scenario", "episode", "map", "success", "collisions", "timeout"]


def write_eval(folder, successes):
    """An evaluation folder from {(planner, scenario): [0/1 per episode]}: episodes.csv and results.csv
    (the success rate, its interval left wide)."""
    folder.mkdir(parents=True)
    with (folder / "episodes.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(EPISODE_COLUMNS)
        for (planner, scenario), values in successes.items():
            for e, s in enumerate(values):
                w.writerow([planner, scenario, e, 0, float(s), 0.0, float(1 - s)])
    with (folder / "results.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(RESULT_COLUMNS)
        for (planner, scenario), values in successes.items():
            w.writerow([planner, scenario, "success", sum(values) / len(values), 0.0, 1.0, len(values)])
    return folder


START, MIXED, OUTDOOR = "agent 1 (r, update 4)", "agent 1 (r_s7mixed, update {})", "agent 1 (r_12M, update {})"


def office_successes():
    return {(START, "map_office"): [1, 0, 0, 0],
            (MIXED.format(8), "map_office"): [1, 1, 0, 0],  # 0.50
            (MIXED.format(12), "map_office"): [1, 1, 1, 0],  # 0.75, the final
            (OUTDOOR.format(8), "map_office"): [1, 1, 0, 0],  # 0.50: level with the mixed run at update 8
            (OUTDOOR.format(12), "map_office"): [0, 1, 0, 0]}  # 0.25


def scenario_successes():
    # each checkpoint's five-scenario figure is the mean of its scenarios' rates, each weighing the same
    return {(START, "obs5"): [1, 1], (START, "obs20"): [0, 0],  # 0.5
            (MIXED.format(8), "obs5"): [1, 1], (MIXED.format(8), "obs20"): [1, 0],  # 0.75
            (MIXED.format(12), "obs5"): [1, 0], (MIXED.format(12), "obs20"): [0, 0],  # 0.25
            (OUTDOOR.format(8), "obs5"): [1, 1], (OUTDOOR.format(8), "obs20"): [0, 0],  # 0.5
            (OUTDOOR.format(12), "obs5"): [1, 1], (OUTDOOR.format(12), "obs20"): [1, 1]}  # 1.0


def test_a_pair_by_hand(tmp_path, capsys):
    scenarios = write_eval(tmp_path / "five", scenario_successes())
    office = write_eval(tmp_path / "office", office_successes())
    pair = table.read_pair(scenarios, office)
    assert (pair.start_run, pair.start_update) == ("agent 1 (r)", 4)
    assert (pair.mixed_run, pair.outdoor_run) == ("agent 1 (r_s7mixed)", "agent 1 (r_12M)")

    o = pair.office
    assert o.start == 0.25
    assert (o.mixed.mean, o.mixed.low, o.mixed.high) == (0.625, 0.5, 0.75)
    assert (o.outdoor.mean, o.outdoor.low, o.outdoor.high) == (0.375, 0.25, 0.5)
    assert (o.ahead, o.behind, o.common) == (1, 0, 2)  # level at update 8, ahead at 12
    # finals (update 12): mixed 1,1,1,0 against outdoor 0,1,0,0: only the mixed run succeeds in
    # episodes 0 and 2, none the other way; McNemar p = 2 x P(Binomial(2, 1/2) <= 0) = 0.5
    assert o.finals == table.Finals(12, 12, 4, 0.75, 0.25, 2, 0, 0.5)

    s = pair.scenarios
    assert s.start == 0.5
    assert (s.mixed.mean, s.mixed.low, s.mixed.high) == (0.5, 0.25, 0.75)
    assert (s.outdoor.mean, s.outdoor.low, s.outdoor.high) == (0.75, 0.5, 1.0)
    assert (s.ahead, s.behind, s.common) == (1, 1, 2)
    # finals pooled over both scenarios' episodes: mixed 1,0 | 0,0 against outdoor 1,1 | 1,1: the
    # outdoor run alone in 3 episodes, p = 2 x 1/8 = 0.25
    assert s.finals == table.Finals(12, 12, 4, 0.25, 1.0, 0, 3, 0.25)

    figure = tmp_path / "fig" / "pairs.png"
    assert table.main(["--pair", str(scenarios), str(office), "--out", str(figure)]) == 0
    out = capsys.readouterr().out
    assert ("| agent 1 (r) @ 4: mixed _s7mixed, outdoor _12M | 0.25 | 0.62 (0.50–0.75) | 0.38 (0.25–0.50) | "
            "1 of 2 (1 level) | 0.750 / 0.250 (2 / 0, p 0.5) | 0.50 | 0.50 (0.25–0.75) | 0.75 (0.50–1.00) | "
            "1 of 2 | 0.250 / 1.000 (0 / 3, p 0.25) |") in out
    assert "office floor: mixed minus outdoor, mean over the checkpoints: +0.250; the mixed run ahead on average " \
        "in 1 of 1" in out
    assert "five scenarios: mixed minus outdoor, mean over the checkpoints: -0.250; the mixed run ahead on average " \
        "in 0 of 1" in out
    assert figure.stat().st_size > 0

    # a second pair, level on the office floor (outdoor final 0.75): the mean gap over the two pairs
    level = office_successes() | {(OUTDOOR.format(12), "map_office"): [1, 1, 1, 0]}
    second = table.read_pair(scenarios, write_eval(tmp_path / "office2", level))
    assert second.office.outdoor.mean == 0.625
    assert ("office floor: mixed minus outdoor, mean over the checkpoints: +0.250, +0.000; the mixed run ahead "
            "on average in 1 of 2 pairs, mean gap +0.125") in table.markdown([pair, second])


def test_the_outdoor_run_named_where_a_folder_holds_more(tmp_path):
    """A third continuation (e.g. one kept in stage 6) is refused until --outdoor names the outdoor run."""
    extra = {("agent 1 (r_s6, update 8)", "map_office"): [0, 0, 0, 0],
             ("agent 1 (r_s6, update 12)", "map_office"): [0, 0, 0, 1]}
    office = write_eval(tmp_path / "office", office_successes() | extra)
    stage6 = "agent 1 (r_s6, update 12)"
    scenarios = write_eval(tmp_path / "five",
                           scenario_successes() | {(stage6, "obs5"): [0, 0], (stage6, "obs20"): [0, 0]})
    with pytest.raises(table.InputError, match="2 runs are left besides the mixed run"):
        table.read_pair(scenarios, office)
    pair = table.read_pair(scenarios, office, outdoor="_12M")
    assert pair.outdoor_run == "agent 1 (r_12M)" and pair.office.outdoor.mean == 0.375
    pair = table.read_pair(scenarios, office, outdoor="_s6")
    assert pair.outdoor_run == "agent 1 (r_s6)" and pair.office.outdoor.mean == 0.125


def test_bad_input_exits_2_naming_the_folder(tmp_path, capsys):
    scenarios = write_eval(tmp_path / "five", scenario_successes())
    office = write_eval(tmp_path / "office", office_successes())

    def fails(args, message):
        assert table.main(args) == 2
        err = capsys.readouterr().err
        assert message in err, err

    fails(["--pair", str(scenarios), str(office), "--mixed", "nothing"],
          f"{office}: 0 runs besides the start match --mixed 'nothing'")
    fails(["--pair", str(scenarios), str(office), "--mixed", "r_"], f"{office}: 2 runs besides the start match")
    fails(["--pair", str(scenarios), str(office), "--mixed", "("], "is not a regular expression")
    fails(["--pair", str(office), str(scenarios)], "the office floor's folder holds 2 scenarios")
    fails(["--pair", str(scenarios), str(tmp_path / "none")], "no such file")

    other = write_eval(tmp_path / "other", {(planner.replace("r_12M", "q_12M"), scenario): v
                                            for (planner, scenario), v in office_successes().items()})
    fails(["--pair", str(scenarios), str(other)], "hold other runs")

    partial = scenario_successes()
    del partial[(MIXED.format(8), "obs20")]
    partial_folder = write_eval(tmp_path / "partial", partial)
    fails(["--pair", str(partial_folder), str(office)],
          "agent 1 (r_s7mixed), update 8 is not evaluated on all of obs20, obs5")

    late_start = office_successes()
    late_start[("agent 1 (r, update 8)", "map_office")] = [1, 1, 1, 1]  # the start is not before the runs
    fails(["--pair", str(scenarios), str(write_eval(tmp_path / "late", late_start))],
          "no run starts before the others with one checkpoint")
