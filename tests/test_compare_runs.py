"""experiments/compare_runs.py: where two runs' metrics part, and episode-weighted stage rates, against
hand-written metrics files."""

import csv

import pytest

from experiments import compare_runs

COLUMNS = ["seed", "update", "env_steps", "stage", "episodes", "success_rate", "collision_rate",
           "timeout_rate", "loss", "steps_per_s"]
# updates 1-3 in stage 6, then stage 7; run B equals A (but for the timing) through update 3
RUN_A = [(0, 1, 100, 6, 10, 0.5, 0.5, 0.0, 0.25, 900.0), (0, 2, 200, 6, 10, 0.6, 0.4, 0.0, 0.125, 950.0),
         (0, 3, 300, 6, 20, 0.8, 0.2, 0.0, 0.0625, 990.0), (0, 4, 400, 7, 10, 0.9, 0.1, 0.0, 0.03125, 1000.0),
         (0, 5, 500, 7, 30, 0.5, 0.25, 0.25, 0.015625, 1010.0)]
RUN_B = [r[:-1] + (r[-1] + 7.0,) for r in RUN_A[:3]] + [
         (0, 4, 400, 7, 10, 0.9, 0.1, 0.0, 0.5, 1000.0), (0, 5, 500, 7, 40, 0.25, 0.25, 0.5, 0.5, 1000.0)]


def _write(path, rows, columns=COLUMNS):
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(columns)
        w.writerows([r[:len(columns)] for r in rows])
    return path


def _read(path):
    return compare_runs.read_metrics(path)


def test_the_runs_agree_up_to_the_update_before_their_first_differing_column(tmp_path):
    a, b = _write(tmp_path / "a.csv", RUN_A), _write(tmp_path / "b.csv", RUN_B)
    (got,) = compare_runs.agreement(*_read(a), *_read(b))
    # update 4 differs in `loss` only; the timing column differs from update 1 and is ignored
    assert (got.last_equal_update, got.first_differing_update, got.first_differing_env_steps) == (3, 4, 400)
    assert got.differing_columns == ("loss",)
    assert "up to update 3; first difference at update 4 (400 env-steps) in loss" in \
        compare_runs.describe_agreement(got)
    (same,) = compare_runs.agreement(*_read(a), *_read(a))
    assert same.first_differing_update is None and same.last_equal_update == 5
    (prefix,) = compare_runs.agreement(*_read(_write(tmp_path / "p.csv", RUN_A[:2])), *_read(a))
    assert prefix.first_differing_update is None and prefix.rows == (2, 5)
    assert "first 2 (of 5)" in compare_runs.describe_agreement(prefix)


def test_stage_rates_weight_each_update_by_its_episodes(tmp_path):
    _, rows = _read(_write(tmp_path / "a.csv", RUN_A))
    (s7,) = compare_runs.stage_rates("A", rows, "7", last=1)
    # stage 7: updates 4 (10 episodes, success 0.9) and 5 (30 episodes, success 0.5)
    assert (s7.updates, s7.first_update) == (2, 4)
    assert s7.success == pytest.approx((9 + 15) / 40) and s7.timeout == pytest.approx(7.5 / 40)
    assert s7.collision == pytest.approx((1 + 7.5) / 40)
    assert (s7.last_updates, s7.last_success, s7.last_timeout) == (1, 0.5, 0.25)
    (s6,) = compare_runs.stage_rates("A", rows, "6", last=20)
    assert s6.updates == 3 and s6.last_updates == 3 and s6.success == pytest.approx((5 + 6 + 16) / 40)
    assert compare_runs.stage_rates("A", rows, "2", last=20) == []
    # an update that finished no episode logs NaN rates; it adds nothing (docs/runs/a3_s2_v19, update 82)
    empty = (0, 6, 600, 7, 0, float("nan"), float("nan"), float("nan"), 0.0, 1000.0)
    _, with_empty = _read(_write(tmp_path / "e.csv", [*RUN_A, empty]))
    (e7,) = compare_runs.stage_rates("A", with_empty, "7", last=2)
    assert (e7.updates, e7.success, e7.collision) == (3, s7.success, s7.collision)
    assert (e7.last_updates, e7.last_success) == (2, 0.5)


def test_bad_input_exits_2_and_names_the_problem(tmp_path, capsys):
    a = _write(tmp_path / "a.csv", RUN_A)
    assert compare_runs.main([str(a), str(tmp_path / "missing")]) == 2
    assert "missing" in capsys.readouterr().err
    other = _write(tmp_path / "o.csv", RUN_A, COLUMNS[:-2] + ["steps_per_s"])
    assert compare_runs.main([str(a), str(other)]) == 2
    assert "different columns (loss)" in capsys.readouterr().err
    assert compare_runs.main([str(a), "--stage", "3"]) == 2
    assert "--stage 3: no run reached it" in capsys.readouterr().err
    assert compare_runs.main([str(a)]) == 2
    assert compare_runs.main([str(_write(tmp_path / "h.csv", [])), str(a)]) == 2
    assert "h.csv has no rows yet" in capsys.readouterr().err
    cut = tmp_path / "cut.csv"  # a kill in the middle of update 5's row: left out, with a note
    cut.write_text(a.read_text()[:-9])
    assert compare_runs.main([str(cut), str(a)]) == 0
    captured = capsys.readouterr()
    assert "cut.csv: left out 1 row(s) cut short" in captured.err
    assert "the shorter run's 4 rows agree with the longer's first 4 (of 5)" in captured.out
    assert compare_runs.main([str(a), "--stage", "7", "--last", "0"]) == 2
    assert compare_runs.main([str(a), str(a), "--stage", "7"]) == 0
    out = capsys.readouterr().out
    assert "all 5 rows agree" in out and "| " + str(a) + " | 0 | 7 | 2 | 4 | 0.600 |" in out
