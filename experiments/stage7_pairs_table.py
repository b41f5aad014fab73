"""The stage-7 map-kind pairs side by side: one row per pair, from the pairs' evaluation folders.

    python experiments/stage7_pairs_table.py \
        --pair docs/eval_12M_stage7_map_kind_agent6_seed1 docs/eval_office_40m_agent6_12M_stage7_map_kind_seed1 \
        --pair docs/eval_12M_stage7_map_kind_agent4_seed0 docs/eval_office_40m_agent4_12M_stage7_map_kind_seed0 \
        --out stage7_pairs.png

A pair (`experiments/stage7_map_kind_pair.sh`; docs/results_training.md, the sections on the last
stage's maps) is one checkpoint trained on twice, with stage 7 on outdoor maps (the paper's table) and
on mixed maps, its start and the two runs' kept checkpoints evaluated on the five scenarios (the first
folder) and on the office floor (the second). In each folder the start is the run whose one checkpoint
comes before all others, the mixed run the other run whose name matches `--mixed` (default: `mix`),
the outdoor run the remaining one (`--outdoor` picks it where there are more); the two must have kept
the same checkpoints. For each pair the table gives, on the office floor and on the scenarios (each
checkpoint's mean success over the scenarios, each scenario weighing the same): the start's success,
each run's mean over its checkpoints after the start with the lowest and highest checkpoint, at how
many checkpoints the mixed run is ahead, and the two runs' final checkpoints paired episode by episode
(the episodes only one of them succeeded in, and the exact McNemar p; on the scenarios over the
episodes of all of them together). The last lines say in how many pairs the mixed run is ahead on
average. `--out` draws the runs' means and ranges, a row per pair.

The office folders' `eval_config.yaml` must agree, and the scenario folders' (merge_eval.py's rule),
and every pair's folders must hold the same scenarios: rows that set side by side other maps, goal
distances or time limits would compare nothing. A folder without `eval_config.yaml` is read with a
note. Bad input exits with status 2 and a message naming the folder.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path
from typing import NamedTuple

try:
    from experiments import checkpoint_curve, paired_eval
except ImportError:  # run as a script (python experiments/stage7_pairs_table.py): its folder is on the path
    import checkpoint_curve
    import paired_eval

InputError, Point, Spread = checkpoint_curve.InputError, checkpoint_curve.Point, checkpoint_curve.Spread


class Finals(NamedTuple):
    """The two runs' final checkpoints (the last update both kept) on the same episodes: success rates,
    the episodes only one of them succeeded in, and the exact two-sided McNemar p."""
    update: int
    episodes: int
    mixed: float
    outdoor: float
    only_mixed: int
    only_outdoor: int
    p_value: float


class Side(NamedTuple):
    """One evaluation (office floor or five scenarios) of a pair."""
    scenarios: tuple[str, ...]  # the folder's scenarios, sorted
    start: float  # the start checkpoint's success
    mixed: Spread  # over the mixed run's checkpoints after the start
    outdoor: Spread  # over the outdoor run's (the same updates)
    ahead: int  # checkpoints where the mixed run's success is higher
    behind: int  # ... lower (the rest: level)
    finals: Finals


class Roles(NamedTuple):
    """Which run of a pair's evaluation is which (labels as `evaluate` writes them without the update)."""
    start_run: str  # "agent 6 (a6_s1_8M)"
    start_update: int
    mixed_run: str
    outdoor_run: str


class Pair(NamedTuple):
    roles: Roles
    office: Side
    scenarios: Side


def run_name(run: str) -> str:
    """The run's folder name in its label: "agent 6 (a6_s1_8M)" -> "a6_s1_8M"."""
    match = checkpoint_curve.RUN_LABEL.match(run)
    return match["run"] if match else run


def roles(series: dict[str, dict[str, list[Point]]], mixed: str, outdoor: str | None, folder: Path) -> Roles:
    """The pair's roles in one evaluation: the start is the run with the first checkpoint (its only one,
    before every checkpoint of the others), mixed the other run whose name matches `mixed`, outdoor the
    one left (or the one whose name matches `outdoor`); InputError naming the folder otherwise."""
    first = {run: min(p.update for points in scenarios.values() for p in points) for run, scenarios in series.items()}
    start = min(first, key=first.get)
    start_updates = {p.update for points in series[start].values() for p in points}
    others = [run for run in series if run != start]
    if len(start_updates) != 1 or any(first[run] <= first[start] for run in others):
        raise InputError(f"{folder}: no run starts before the others with one checkpoint (runs: {', '.join(series)})")
    mixed_runs = [run for run in others if re.search(mixed, run_name(run))]
    if len(mixed_runs) != 1:
        raise InputError(f"{folder}: {len(mixed_runs)} run names besides the start's match --mixed {mixed!r} "
                         f"(runs: {', '.join(others)})")
    rest = [run for run in others if run not in mixed_runs and (outdoor is None or re.search(outdoor, run_name(run)))]
    if len(rest) != 1:
        which = "are left besides the mixed run" if outdoor is None else f"have a name matching --outdoor {outdoor!r}"
        raise InputError(f"{folder}: {len(rest)} runs {which} (runs: {', '.join(others)}; name the outdoor "
                         "run with --outdoor)")
    return Roles(start, first[start], mixed_runs[0], rest[0])


def checkpoint_means(scenarios: dict[str, list[Point]], names: list[str], folder: Path, run: str) -> list[Point]:
    """The run's success per checkpoint, the mean over the scenarios `names` (each weighing the same,
    summed in the order of `names`); InputError if the run lacks one of them at some update. Intervals
    are left nan."""
    missing = [s for s in names if s not in scenarios]
    if missing:
        raise InputError(f"{folder}: {run} is not evaluated on {', '.join(missing)} "
                         f"(the folder holds {', '.join(names)})")
    updates = sorted({p.update for points in scenarios.values() for p in points})
    value = {(s, p.update): p.mean for s, points in scenarios.items() for p in points}
    for u in updates:
        lacking = [s for s in names if (s, u) not in value]
        if lacking:
            raise InputError(f"{folder}: {run}, update {u} is not evaluated on {', '.join(lacking)}")
    nan = float("nan")
    return [Point(u, sum(value[s, u] for s in names) / len(names), nan, nan) for u in updates]


def label(run: str, update: int) -> str:
    """The planner label `evaluate` gives a run's checkpoint:
    "agent 6 (a6_s1_8M)", 272 -> "agent 6 (a6_s1_8M, update 272)"."""
    return f"{run[:-1]}, update {update})"


def finals(folder: Path, mixed_run: str, outdoor_run: str, update: int) -> Finals:
    """The two runs' checkpoints at `update` paired on the folder's episodes.csv, over all its scenarios
    together; InputError if either has no episodes there or they ran other episodes."""
    table = paired_eval.read_episodes([folder / "episodes.csv"])

    def episodes(run: str) -> dict:
        planner = label(run, update)
        rows = {(scenario, e): values for (p, scenario), by_episode in table.items() if p == planner
                for e, values in by_episode.items()}
        if not rows:
            raise InputError(f"{folder}/episodes.csv: no episodes of {planner!r}")
        return rows

    mixed, outdoor = episodes(mixed_run), episodes(outdoor_run)
    if mixed.keys() != outdoor.keys():
        raise InputError(f"{folder}/episodes.csv: {label(mixed_run, update)} and {label(outdoor_run, update)} ran "
                         f"other episodes ({len(mixed)} and {len(outdoor)}; evaluate both in one run)")
    n, a, b, _, _, _, p, only_a, only_b = paired_eval.compare(mixed, outdoor, "success", both_succeeded=False)
    return Finals(update, n, a, b, only_a, only_b, p)


def side(folder: Path, mixed: str, outdoor: str | None) -> tuple[Roles, Side]:
    """The roles and the `Side` of one evaluation folder of a pair. InputError if the two runs kept other
    checkpoints after the start (the table compares them checkpoint by checkpoint)."""
    try:
        series = checkpoint_curve.read_series([folder], "success")
    except InputError as err:
        raise InputError(str(err) if str(folder) in str(err) else f"{folder}: {err}") from None
    who = roles(series, mixed, outdoor, folder)
    names = sorted({s for scenarios in series.values() for s in scenarios})
    means = {run: checkpoint_means(series[run], names, folder, run)
             for run in (who.start_run, who.mixed_run, who.outdoor_run)}
    start_point, = means[who.start_run]
    mixed_points, outdoor_points = means[who.mixed_run], means[who.outdoor_run]
    updates = [p.update for p in mixed_points]
    if [p.update for p in outdoor_points] != updates:
        raise InputError(f"{folder}: the two runs kept other checkpoints after the start (mixed "
                         f"{', '.join(map(str, updates))}; outdoor {', '.join(str(p.update) for p in outdoor_points)})")
    ahead = sum(m.mean > o.mean for m, o in zip(mixed_points, outdoor_points))
    behind = sum(m.mean < o.mean for m, o in zip(mixed_points, outdoor_points))
    final = finals(folder, who.mixed_run, who.outdoor_run, updates[-1])
    return who, Side(tuple(names), start_point.mean, checkpoint_curve.spread(mixed_points),
                     checkpoint_curve.spread(outdoor_points), ahead, behind, final)


def read_pair(scenarios_folder: Path, office_folder: Path, mixed: str = "mix", outdoor: str | None = None) -> Pair:
    """A pair from its five-scenario and office-floor folders; InputError if the office folder holds more
    than one scenario, the scenario folder fewer than two, or the two name other runs."""
    office_roles, office = side(office_folder, mixed, outdoor)
    if len(office.scenarios) != 1:
        raise InputError(f"{office_folder}: the office floor's folder holds {len(office.scenarios)} scenarios "
                         f"({', '.join(office.scenarios)})")
    scenario_roles, scenarios = side(scenarios_folder, mixed, outdoor)
    if len(scenarios.scenarios) < 2:
        raise InputError(f"{scenarios_folder}: the scenarios' folder holds only {', '.join(scenarios.scenarios)} "
                         "(give the five scenarios' evaluation first, the office floor's second)")
    if office_roles != scenario_roles:
        raise InputError(f"{scenarios_folder} and {office_folder} hold other runs: {scenario_roles} against "
                         f"{office_roles}")
    return Pair(office_roles, office, scenarios)


def read_pairs(folders: list[tuple[Path, Path]], mixed: str = "mix", outdoor: str | None = None,
               ) -> tuple[list[Pair], list[Path]]:
    """The pairs, and the folders without eval_config.yaml (their settings not checked). InputError if a
    pair is given twice, the office folders' or the scenario folders' settings disagree
    (merge_eval.py's rule), or their scenarios differ."""
    seen = set()
    for pair in folders:
        key = tuple(p.resolve() for p in pair)
        if key in seen:
            raise InputError(f"--pair {pair[0]} {pair[1]} is given twice")
        seen.add(key)
    from holonav_jax import evaluate

    unchecked = [f for pair in folders for f in pair if evaluate.read_settings(f) is None]
    checkpoint_curve.check_settings([office for _, office in folders])
    checkpoint_curve.check_settings([scenarios for scenarios, _ in folders])
    pairs = [read_pair(scenarios, office, mixed, outdoor) for scenarios, office in folders]
    for name, pick in (("office floor", lambda p: p.office), ("scenarios", lambda p: p.scenarios)):
        held = {pick(p).scenarios for p in pairs}
        if len(held) > 1:
            raise InputError(f"the pairs' {name} folders hold other scenarios: "
                             + "; ".join(", ".join(s) for s in sorted(held)))
    return pairs, unchecked


def _runs_cell(pair: Pair) -> str:
    """"agent 6 (a6_s1_8M) @ 248 → 368, 5 checkpoints: mixed _s7mixed, outdoor _12M"."""
    r = pair.roles
    name = run_name(r.start_run)

    def suffix(run: str) -> str:
        return run_name(run)[len(name):] if run_name(run).startswith(name) else run_name(run)

    return (f"{r.start_run} @ {r.start_update} → {pair.office.finals.update}, {pair.office.mixed.checkpoints} "
            f"checkpoints: mixed {suffix(r.mixed_run)}, outdoor {suffix(r.outdoor_run)}")


def _side_cells(s: Side) -> list[str]:
    f = s.finals
    level = s.mixed.checkpoints - s.ahead - s.behind
    return [f"{s.start:.2f}",
            f"{s.mixed.mean:.2f} ({s.mixed.low:.2f}–{s.mixed.high:.2f})",
            f"{s.outdoor.mean:.2f} ({s.outdoor.low:.2f}–{s.outdoor.high:.2f})",
            f"{s.ahead} of {s.mixed.checkpoints}" + (f" ({level} level)" if level else ""),
            f"{f.mixed:.3f} / {f.outdoor:.3f} ({f.only_mixed} / {f.only_outdoor}, p {f.p_value:.2g})"]


SIDES = (("office floor", lambda p: p.office), ("scenarios", lambda p: p.scenarios))


def markdown(pairs: list[Pair]) -> str:
    """The table (a row per pair) and the lines that count the pairs where the mixed run leads."""
    n = len(pairs[0].scenarios.scenarios)
    cols = []
    for name in ("office", f"{n} scenarios"):
        cols += [f"{name}: start", f"{name}: mixed, mean (range)", f"{name}: outdoor, mean (range)",
                 f"{name}: mixed ahead", f"{name}: finals mixed / outdoor (only one succeeded, p)"]
    out = ["| pair: start @ update → final update | " + " | ".join(cols) + " |", "|---" * (len(cols) + 1) + "|"]
    for pair in pairs:
        cells = [_runs_cell(pair)] + _side_cells(pair.office) + _side_cells(pair.scenarios)
        out.append("| " + " | ".join(cells) + " |")
    out.append("")
    for name, pick in SIDES:
        label_ = name if name == "office floor" else f"{n} scenarios"
        gaps = [pick(p).mixed.mean - pick(p).outdoor.mean for p in pairs]
        out.append(f"{label_}: mixed minus outdoor, mean over the checkpoints: "
                   + ", ".join(f"{g:+.3f}" for g in gaps)
                   + f"; the mixed run ahead on average in {sum(g > 0 for g in gaps)} of {len(pairs)} pairs, "
                   f"mean gap {sum(gaps) / len(gaps):+.3f}")
    return "\n".join(out) + "\n"


def plot(pairs: list[Pair], out: Path) -> dict[str, dict[str, tuple[list[float], list[float]]]]:
    """Two panels (office floor, the scenarios), a row per pair: each run's mean over its checkpoints
    (dot) and lowest to highest checkpoint (bar), and the start (cross); each panel its own x range.
    Returns what was drawn: {panel title: {"mixed 0" (dot), "mixed range 0" (bar), "start 0", ...:
    (x, y)}}, the number the pair's row."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(pairs[0].scenarios.scenarios)
    fig, axes = plt.subplots(1, 2, figsize=(12, 1.0 + 0.6 * len(pairs)), sharey=True, squeeze=False)
    drawn = {}
    for ax, (name, pick) in zip(axes[0], SIDES):
        title = name if name == "office floor" else f"{n} scenarios (mean over the scenarios)"
        for row, pair in enumerate(pairs):
            s = pick(pair)
            for offset, spread, colour, kind, legend in ((0.15, s.mixed, "tab:green", "mixed", "stage 7 mixed"),
                                                         (-0.15, s.outdoor, "tab:blue", "outdoor", "stage 7 outdoor")):
                y = row + offset
                ax.plot([spread.low, spread.high], [y, y], color=colour, lw=2, alpha=0.5, gid=f"{kind} range {row}")
                ax.plot([spread.mean], [y], "o", color=colour, label=legend if row == 0 else None, gid=f"{kind} {row}")
            ax.plot([s.start], [row], "x", color="black", label="start" if row == 0 else None, gid=f"start {row}")
        ax.set_title(title)
        ax.set_xlabel("success (mean over the checkpoints; bar: lowest to highest)")
        ax.grid(alpha=0.3, axis="x")
        drawn[title] = {line.get_gid(): (list(line.get_xdata()), list(line.get_ydata())) for line in ax.lines}
    axes[0, 0].set_xlim(0, 1.02)
    axes[0, 0].set_yticks(range(len(pairs)), [f"{p.roles.start_run} @ {p.roles.start_update}" for p in pairs],
                          fontsize=8)
    axes[0, 0].invert_yaxis()
    axes[0, 1].legend(fontsize=8, loc="best")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return drawn


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--pair", nargs=2, action="append", type=Path, required=True,
                    metavar=("SCENARIOS_FOLDER", "OFFICE_FOLDER"),
                    help="a pair's five-scenario and office-floor evaluation folders (repeatable, a row each)")
    ap.add_argument("--mixed", default="mix", help="regular expression found in the mixed run's name (default: mix)")
    ap.add_argument("--outdoor",
                    help="regular expression found in the outdoor run's name, where a folder holds more runs")
    ap.add_argument("--out", type=Path, help="write the figure here (PNG); without it, only the table")
    args = ap.parse_args(argv)
    try:
        for option, pattern in (("--mixed", args.mixed), ("--outdoor", args.outdoor)):
            try:
                re.compile(pattern or "")
            except re.error as err:
                raise InputError(f"{option}: {pattern!r} is not a regular expression ({err})") from None
        pairs, unchecked = read_pairs(args.pair, args.mixed, args.outdoor)
    except (InputError, paired_eval.InputError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    for folder in unchecked:
        print(f"note: {folder} has no eval_config.yaml (written before 2026-12-17): its settings are not checked",
              file=sys.stderr)
    print(markdown(pairs))
    if args.out is not None:
        plot(pairs, args.out)
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
