"""experiments/stage7_pairs_table.py: a pair's roles found from the run names, its figures against hand
computation from small results.csv / episodes.csv files, what it draws, and its input errors."""

import csv

import pytest

from experiments import checkpoint_curve
from experiments import stage7_pairs_table as table

RESULT_COLUMNS = ["planner", "scenario", "metric", "mean", "ci_low", "ci_high", "episodes"]
EPISODE_COLUMNS = ["planner", "scenario", "episode", "map", "success", "collisions", "timeout"]


def write_eval(folder, successes, max_steps=None):
    """An evaluation folder from {(planner, scenario): [0/1 per episode]}: episodes.csv and results.csv
    (the success rate, its interval left wide), and eval_config.yaml where `max_steps` is given."""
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
    if max_steps is not None:
        (folder / "eval_config.yaml").write_text(f"max_steps: {max_steps}\n")
    return folder


START, MIXED, OUTDOOR = "agent 1 (r, update 4)", "agent 1 (r_s7mixed, update {})", "agent 1 (r_12M, update {})"


def office_successes():
    return {(START, "map_office"): [0, 0, 0, 0],  # 0.0: no other run has it
            (MIXED.format(8), "map_office"): [1, 0, 0, 0],  # 0.25: level with the outdoor run at update 8
            (MIXED.format(12), "map_office"): [1, 1, 1, 0],  # 0.75, the final
            (OUTDOOR.format(8), "map_office"): [1, 0, 0, 0],  # 0.25
            (OUTDOOR.format(12), "map_office"): [0, 1, 0, 0]}  # 0.25


def scenario_successes():
    # obs5 has 2 episodes, obs20 4: each checkpoint's figure is the mean of the two scenarios' rates
    # (the start: (0 + 0.75) / 2 = 0.375, no other run's, where pooling the 6 episodes would give 3 / 6)
    return {(START, "obs5"): [0, 0], (START, "obs20"): [1, 1, 1, 0],  # 0.375
            (MIXED.format(8), "obs5"): [1, 1], (MIXED.format(8), "obs20"): [1, 1, 0, 0],  # 0.75
            (MIXED.format(12), "obs5"): [1, 0], (MIXED.format(12), "obs20"): [0, 0, 0, 0],  # 0.25
            (OUTDOOR.format(8), "obs5"): [1, 1], (OUTDOOR.format(8), "obs20"): [0, 0, 0, 0],  # 0.5
            (OUTDOOR.format(12), "obs5"): [1, 1], (OUTDOOR.format(12), "obs20"): [1, 1, 1, 1]}  # 1.0


def test_a_pair_by_hand(tmp_path, capsys):
    scenarios = write_eval(tmp_path / "five", scenario_successes())
    office = write_eval(tmp_path / "office", office_successes())
    pair = table.read_pair(scenarios, office)
    assert pair.roles == table.Roles("agent 1 (r)", 4, "agent 1 (r_s7mixed)", "agent 1 (r_12M)")

    o = pair.office
    assert o.scenarios == ("map_office",) and o.start == 0.0
    assert (o.mixed.checkpoints, o.mixed.mean, o.mixed.low, o.mixed.high) == (2, 0.5, 0.25, 0.75)
    assert (o.outdoor.checkpoints, o.outdoor.mean, o.outdoor.low, o.outdoor.high) == (2, 0.25, 0.25, 0.25)
    assert (o.ahead, o.behind) == (1, 0)  # level at update 8, ahead at 12
    # finals (update 12): mixed 1,1,1,0 against outdoor 0,1,0,0: only the mixed run succeeds in
    # episodes 0 and 2, none the other way; McNemar p = 2 x P(Binomial(2, 1/2) <= 0) = 0.5
    assert o.finals == table.Finals(12, 4, 0.75, 0.25, 2, 0, 0.5)

    s = pair.scenarios
    assert s.scenarios == ("obs20", "obs5") and s.start == 0.375
    assert (s.mixed.mean, s.mixed.low, s.mixed.high) == (0.5, 0.25, 0.75)
    assert (s.outdoor.mean, s.outdoor.low, s.outdoor.high) == (0.75, 0.5, 1.0)
    assert (s.ahead, s.behind) == (1, 1)
    # finals pooled over both scenarios' 6 episodes: mixed 1,0 | 0,0,0,0 against outdoor 1,1 | 1,1,1,1:
    # the outdoor run alone in 5 episodes, p = 2 x 1/32
    assert s.finals == table.Finals(12, 6, 1 / 6, 1.0, 0, 5, 0.0625)

    figure = tmp_path / "fig" / "pairs.png"
    assert table.main(["--pair", str(scenarios), str(office), "--out", str(figure)]) == 0
    captured = capsys.readouterr()
    assert ("| agent 1 (r) @ 4 → 12, 2 checkpoints: mixed _s7mixed, outdoor _12M | 0.00 | 0.50 (0.25–0.75) | "
            "0.25 (0.25–0.25) | 1 of 2 (1 level) | 0.750 / 0.250 (2 / 0, p 0.5) | 0.38 | 0.50 (0.25–0.75) | "
            "0.75 (0.50–1.00) | 1 of 2 | 0.167 / 1.000 (0 / 5, p 0.062) |") in captured.out
    assert "office floor: mixed minus outdoor, mean over the checkpoints: +0.250; the mixed run ahead on average " \
        "in 1 of 1 pairs, mean gap +0.250" in captured.out
    assert "2 scenarios: mixed minus outdoor, mean over the checkpoints: -0.250; the mixed run ahead on average " \
        "in 0 of 1 pairs" in captured.out
    assert f"note: {scenarios} has no eval_config.yaml" in captured.err  # nothing checked there: said so
    assert figure.stat().st_size > 0

    # a second pair, level on the office floor (outdoor final 0.75): the mean gap over the two pairs
    level = office_successes() | {(OUTDOOR.format(12), "map_office"): [1, 1, 1, 0]}
    second = table.read_pair(scenarios, write_eval(tmp_path / "office2", level))
    assert second.office.outdoor.mean == 0.5
    assert ("office floor: mixed minus outdoor, mean over the checkpoints: +0.250, +0.000; the mixed run ahead "
            "on average in 1 of 2 pairs, mean gap +0.125") in table.markdown([pair, second])

    drawn = table.plot([pair, second], tmp_path / "two.png")
    assert list(drawn) == ["office floor", "2 scenarios (mean over the scenarios)"]
    office_panel, scenario_panel = drawn.values()
    # row 0 the first pair (mixed above, outdoor below the row's line), row 1 the second
    assert office_panel["mixed 0"] == ([0.5], [0.15]) and office_panel["mixed range 0"] == ([0.25, 0.75], [0.15, 0.15])
    assert office_panel["outdoor 0"] == ([0.25], [-0.15]) and office_panel["start 0"] == ([0.0], [0])
    assert office_panel["outdoor range 1"] == ([0.25, 0.75], [0.85, 0.85])
    assert scenario_panel["mixed 0"] == ([0.5], [0.15]) and scenario_panel["outdoor 0"] == ([0.75], [-0.15])
    assert scenario_panel["start 1"] == ([0.375], [1])


def test_roles_from_the_run_names():
    """The start is the run with the one first checkpoint, even where its name matches --mixed; the
    patterns are searched in the run's name, not its label."""
    P = checkpoint_curve.Point
    series = {"agent 1 (mixbase)": {"o": [P(4, 0.5, 0, 1)]},
              "agent 1 (mixbase_s7mixed)": {"o": [P(8, 0.5, 0, 1)]},
              "agent 1 (mixbase_12M)": {"o": [P(8, 0.5, 0, 1)]}}
    with pytest.raises(table.InputError, match="2 run names besides the start's match --mixed 'mix'"):
        table.roles(series, "mix", None, "f")
    assert table.roles(series, "s7mixed$", None, "f") == table.Roles(
        "agent 1 (mixbase)", 4, "agent 1 (mixbase_s7mixed)", "agent 1 (mixbase_12M)")
    assert table.roles(series, "^mixbase_s7", None, "f").mixed_run == "agent 1 (mixbase_s7mixed)"
    # a continuation with a checkpoint at the start's update: no start before the others
    late = series | {"agent 1 (mixbase_12M)": {"o": [P(4, 0.5, 0, 1), P(8, 0.5, 0, 1)]}}
    with pytest.raises(table.InputError, match="no run starts before the others"):
        table.roles(late, "s7mixed$", None, "f")


def test_the_outdoor_run_named_where_a_folder_holds_more(tmp_path):
    """A third continuation (e.g. one kept in stage 6) is refused until --outdoor names the outdoor run."""
    stage6 = "agent 1 (r_s6, update {})"
    office = write_eval(tmp_path / "office", office_successes() | {(stage6.format(8), "map_office"): [0, 0, 0, 0],
                                                                   (stage6.format(12), "map_office"): [0, 0, 0, 1]})
    scenarios = write_eval(tmp_path / "five", scenario_successes() | {
        (stage6.format(u), s): [0] * n for u in (8, 12) for s, n in (("obs5", 2), ("obs20", 4))})
    with pytest.raises(table.InputError, match="2 runs are left besides the mixed run"):
        table.read_pair(scenarios, office)
    pair = table.read_pair(scenarios, office, outdoor="_12M")
    assert pair.roles.outdoor_run == "agent 1 (r_12M)" and pair.office.outdoor.mean == 0.25
    pair = table.read_pair(scenarios, office, outdoor="_s6")
    assert pair.roles.outdoor_run == "agent 1 (r_s6)" and pair.office.outdoor.mean == 0.125


def test_bad_input_exits_2_naming_the_folder(tmp_path, capsys):
    scenarios = write_eval(tmp_path / "five", scenario_successes())
    office = write_eval(tmp_path / "office", office_successes())

    def fails(args, message):
        assert table.main(args) == 2
        err = capsys.readouterr().err
        assert message in err, err

    def variant(name, successes, **kwargs):
        return str(write_eval(tmp_path / name, successes, **kwargs))

    pair = ["--pair", str(scenarios), str(office)]
    fails(pair + ["--mixed", "nothing"], f"{office}: 0 run names besides the start's match --mixed 'nothing'")
    fails(pair + ["--mixed", "r_"], f"{office}: 2 run names besides the start's match")
    fails(pair + ["--mixed", "("], "--mixed: '(' is not a regular expression")
    fails(pair + ["--outdoor", "["], "--outdoor: '[' is not a regular expression")
    fails(pair + pair, f"--pair {scenarios} {office} is given twice")
    fails(["--pair", str(office), str(scenarios)], f"{scenarios}: the office floor's folder holds 2 scenarios")
    fails(["--pair", str(office), str(office)], f"{office}: the scenarios' folder holds only map_office")
    fails(["--pair", str(scenarios), str(tmp_path / "none")], "no such file")

    other = {(planner.replace("r_12M", "q_12M"), s): v for (planner, s), v in office_successes().items()}
    fails(["--pair", str(scenarios), variant("other", other)], "hold other runs")

    partial = scenario_successes()
    del partial[(MIXED.format(8), "obs20")]
    fails(["--pair", variant("partial", partial), str(office)],
          "agent 1 (r_s7mixed), update 8 is not evaluated on obs20")
    no_start = scenario_successes()
    del no_start[(START, "obs20")]  # the start's figure would be obs5's alone
    fails(["--pair", variant("no_start", no_start), str(office)],
          "agent 1 (r) is not evaluated on obs20 (the folder holds obs20, obs5)")

    fewer = office_successes()
    del fewer[(OUTDOOR.format(8), "map_office")]  # finals and spreads over other checkpoints
    fails(["--pair", str(scenarios), variant("fewer", fewer)],
          "the two runs kept other checkpoints after the start (mixed 8, 12; outdoor 12)")
    short = office_successes() | {(OUTDOOR.format(8), "map_office"): [1, 0, 0],  # the outdoor run: 3 episodes
                                  (OUTDOOR.format(12), "map_office"): [0, 1, 0]}
    fails(["--pair", str(scenarios), variant("short", short)],
          "agent 1 (r_s7mixed, update 12) and agent 1 (r_12M, update 12) ran other episodes (4 and 3")

    # every pair's folders on the same scenarios and settings
    renamed = {(planner, "obs15" if s == "obs20" else s): v for (planner, s), v in scenario_successes().items()}
    fails(pair + ["--pair", variant("renamed", renamed), variant("office_b", office_successes())],
          "the pairs' scenarios folders hold other scenarios: obs15, obs5; obs20, obs5")
    fails(["--pair", str(scenarios), variant("office_600", office_successes(), max_steps=600),
           "--pair", str(scenarios), variant("office_900", office_successes(), max_steps=900)], "max_steps differs")
