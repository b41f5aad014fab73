"""The stage-7 map-kind pairs side by side: one row per pair, from the pairs' evaluation folders.

    python experiments/stage7_pairs_table.py \
        --pair docs/eval_12M_stage7_map_kind_agent6_seed1 docs/eval_office_40m_agent6_12M_stage7_map_kind_seed1 \
        --pair docs/eval_12M_stage7_map_kind_agent4_seed0 docs/eval_office_40m_agent4_12M_stage7_map_kind_seed0 \
        --out stage7_pairs.png

A pair (`experiments/stage7_map_kind_pair.sh`, README "The last stage's maps and the office floor") is
one checkpoint trained on twice, with stage 7 on outdoor maps (the paper's table) and on mixed maps,
its start and the two runs' kept checkpoints evaluated on the five scenarios (the first folder) and on
the office floor (the second). In each folder the start is the run whose checkpoint comes first, the
mixed run the other run whose name matches `--mixed` (default: `mix`), the outdoor run the remaining
one (`--outdoor` picks it where there are more). For each pair the table gives, on the office floor and
on the five scenarios (each checkpoint's mean success over the scenarios, each scenario weighing the
same): the start's success, each run's mean over its checkpoints after the start with the lowest and
highest checkpoint, at how many of the updates both runs kept the mixed run is ahead, and the two runs'
final checkpoints paired episode by episode (the episodes only one of them succeeded in, and the exact
McNemar p; on the five scenarios over the episodes of all five together). A last line says in how many
pairs the mixed run is ahead on average. `--out` draws the runs' means and ranges, a row per pair.

The folders' `eval_config.yaml` must agree among the office folders and among the scenario folders
(merge_eval.py's rule): rows that set side by side other maps, goal distances or time limits would
compare nothing. Bad input exits with status 2 and a message naming the folder.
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
    """The two runs' final checkpoints on the same episodes: success rates, the episodes only one of
    them succeeded in, and the exact two-sided McNemar p."""
    update_mixed: int
    update_outdoor: int
    episodes: int
    mixed: float
    outdoor: float
    only_mixed: int
    only_outdoor: int
    p_value: float


class Side(NamedTuple):
    """One evaluation (office floor or five scenarios) of a pair."""
    start: float  # the start checkpoint's success
    mixed: Spread  # over the mixed run's checkpoints after the start
    outdoor: Spread
    ahead: int  # updates kept by both runs where the mixed run's success is higher
    behind: int
    common: int  # updates kept by both runs
    finals: Finals


class Pair(NamedTuple):
    start_run: str  # "agent 6 (a6_s1_8M)"
    start_update: int
    mixed_run: str
    outdoor_run: str
    office: Side
    scenarios: Side


def roles(series: dict[str, dict[str, list[Point]]], mixed: str, outdoor: str | None, folder: Path,
          ) -> tuple[str, str, str]:
    """(start, mixed, outdoor) run labels of a pair's evaluation: the start is the run with the first
    checkpoint (one checkpoint only), mixed the other run matching `mixed`, outdoor the one left (or
    the one matching `outdoor`); InputError naming the folder otherwise."""
    first = {run: min(p.update for points in scenarios.values() for p in points) for run, scenarios in series.items()}
    start = min(first, key=first.get)
    start_updates = {p.update for points in series[start].values() for p in points}
    others = [run for run in series if run != start]
    if len(start_updates) != 1 or any(first[run] <= first[start] for run in others):
        raise InputError(f"{folder}: no run starts before the others with one checkpoint (runs: {', '.join(series)})")
    mixed_runs = [run for run in others if re.search(mixed, run)]
    if len(mixed_runs) != 1:
        raise InputError(f"{folder}: {len(mixed_runs)} runs besides the start match --mixed {mixed!r} "
                         f"(runs: {', '.join(others)})")
    rest = [run for run in others if run not in mixed_runs and (outdoor is None or re.search(outdoor, run))]
    if len(rest) != 1:
        which = "are left besides the mixed run" if outdoor is None else f"match --outdoor {outdoor!r}"
        raise InputError(f"{folder}: {len(rest)} runs {which} (runs: {', '.join(others)}; name the outdoor "
                         "run with --outdoor)")
    return start, mixed_runs[0], rest[0]


def checkpoint_means(scenarios: dict[str, list[Point]], folder: Path, run: str) -> list[Point]:
    """The run's success per checkpoint as the mean over the scenarios (each weighing the same), only at
    updates evaluated on every scenario (InputError if some update is not); intervals left nan."""
    by_update: dict[int, list[float]] = {}
    for points in scenarios.values():
        for p in points:
            by_update.setdefault(p.update, []).append(p.mean)
    partial = [u for u, values in by_update.items() if len(values) != len(scenarios)]
    if partial:
        raise InputError(f"{folder}: {run}, update {min(partial)} is not evaluated on all of "
                         f"{', '.join(sorted(scenarios))}")
    nan = float("nan")
    return [Point(u, sum(v) / len(v), nan, nan) for u, v in sorted(by_update.items())]


def label(run: str, update: int) -> str:
    """The planner label `evaluate` gives a run's checkpoint:
    "agent 6 (a6_s1_8M)", 272 -> "agent 6 (a6_s1_8M, update 272)"."""
    return f"{run[:-1]}, update {update})"


def finals(folder: Path, mixed_run: str, mixed_update: int, outdoor_run: str, outdoor_update: int) -> Finals:
    """The final checkpoints paired on the folder's episodes.csv, over all its scenarios together."""
    table = paired_eval.read_episodes([folder / "episodes.csv"])

    def episodes(run: str, update: int) -> dict:
        planner = label(run, update)
        rows = {(scenario, e): values for (p, scenario), by_episode in table.items() if p == planner
                for e, values in by_episode.items()}
        if not rows:
            raise InputError(f"{folder}/episodes.csv: no episodes of {planner!r}")
        return rows

    try:
        n, a, b, _, _, _, p, only_a, only_b = paired_eval.compare(
            episodes(mixed_run, mixed_update), episodes(outdoor_run, outdoor_update), "success", both_succeeded=False)
    except paired_eval.InputError as err:
        raise InputError(f"{folder}: the final checkpoints: {err}") from None
    return Finals(mixed_update, outdoor_update, n, a, b, only_a, only_b, p)


def side(folder: Path, mixed: str, outdoor: str | None, one_scenario: bool) -> tuple[str, int, str, str, Side]:
    """(start run, start update, mixed run, outdoor run, Side) of one evaluation folder of a pair.
    `one_scenario`: the folder must hold a single scenario (the office floor)."""
    try:
        series = checkpoint_curve.read_series([folder], "success")
    except checkpoint_curve.InputError as err:
        raise InputError(f"{folder}: {err}") from None
    start, mixed_run, outdoor_run = roles(series, mixed, outdoor, folder)
    names = sorted({s for scenarios in series.values() for s in scenarios})
    if one_scenario and len(names) != 1:
        raise InputError(f"{folder}: the office floor's folder holds {len(names)} scenarios ({', '.join(names)})")
    means = {run: checkpoint_means(series[run], folder, run) for run in (start, mixed_run, outdoor_run)}
    start_point, = means[start]
    after = {run: [p for p in means[run] if p.update > start_point.update] for run in (mixed_run, outdoor_run)}
    by_update = {run: {p.update: p.mean for p in points} for run, points in after.items()}
    common = sorted(by_update[mixed_run].keys() & by_update[outdoor_run].keys())
    ahead = sum(by_update[mixed_run][u] > by_update[outdoor_run][u] for u in common)
    behind = sum(by_update[mixed_run][u] < by_update[outdoor_run][u] for u in common)
    final = finals(folder, mixed_run, after[mixed_run][-1].update, outdoor_run, after[outdoor_run][-1].update)
    result = Side(start_point.mean, checkpoint_curve.spread(after[mixed_run]),
                  checkpoint_curve.spread(after[outdoor_run]), ahead, behind, len(common), final)
    return start, start_point.update, mixed_run, outdoor_run, result


def read_pair(scenarios_folder: Path, office_folder: Path, mixed: str = "mix", outdoor: str | None = None) -> Pair:
    """A pair from its five-scenario and office-floor folders; InputError if the two name other runs."""
    office = side(office_folder, mixed, outdoor, one_scenario=True)
    scenarios = side(scenarios_folder, mixed, outdoor, one_scenario=False)
    if office[:4] != scenarios[:4]:
        raise InputError(f"{scenarios_folder} and {office_folder} hold other runs: start {scenarios[0]} update "
                         f"{scenarios[1]}, mixed {scenarios[2]}, outdoor {scenarios[3]} against start {office[0]} "
                         f"update {office[1]}, mixed {office[2]}, outdoor {office[3]}")
    return Pair(*office[:4], office[4], scenarios[4])


def _runs_cell(pair: Pair) -> str:
    start = checkpoint_curve.RUN_LABEL.match(pair.start_run)
    name = start["run"] if start else pair.start_run

    def suffix(run: str) -> str:
        match = checkpoint_curve.RUN_LABEL.match(run)
        run_name = match["run"] if match else run
        return run_name[len(name):] if run_name.startswith(name) else run_name

    return f"{pair.start_run} @ {pair.start_update}: mixed {suffix(pair.mixed_run)}, outdoor {suffix(pair.outdoor_run)}"


def _side_cells(s: Side) -> list[str]:
    f = s.finals
    level = s.common - s.ahead - s.behind
    return [f"{s.start:.2f}",
            f"{s.mixed.mean:.2f} ({s.mixed.low:.2f}–{s.mixed.high:.2f})",
            f"{s.outdoor.mean:.2f} ({s.outdoor.low:.2f}–{s.outdoor.high:.2f})",
            f"{s.ahead} of {s.common}" + (f" ({level} level)" if level else ""),
            f"{f.mixed:.3f} / {f.outdoor:.3f} ({f.only_mixed} / {f.only_outdoor}, p {f.p_value:.2g})"]


def markdown(pairs: list[Pair]) -> str:
    """The table (a row per pair) and the line that counts the pairs where the mixed run leads."""
    head = ("| pair: start @ update | office start | office mixed: mean (range) | office outdoor | mixed ahead | "
            "office finals mixed / outdoor (only one succeeded, p) | five scenarios start | five mixed | "
            "five outdoor | mixed ahead | five finals mixed / outdoor (only one succeeded, p) |")
    out = [head, "|---" * 11 + "|"]
    for pair in pairs:
        cells = [_runs_cell(pair)] + _side_cells(pair.office) + _side_cells(pair.scenarios)
        out.append("| " + " | ".join(cells) + " |")
    out.append("")
    for name, pick in (("office floor", lambda p: p.office), ("five scenarios", lambda p: p.scenarios)):
        gaps = [pick(p).mixed.mean - pick(p).outdoor.mean for p in pairs]
        out.append(f"{name}: mixed minus outdoor, mean over the checkpoints: "
                   + ", ".join(f"{g:+.3f}" for g in gaps)
                   + f"; the mixed run ahead on average in {sum(g > 0 for g in gaps)} of {len(pairs)} pairs, "
                   f"mean gap {sum(gaps) / len(gaps):+.3f}")
    return "\n".join(out) + "\n"


def plot(pairs: list[Pair], out: Path) -> list[str]:
    """Two panels (office floor, five scenarios): per pair, each run's mean over its checkpoints (dot)
    and lowest to highest checkpoint (bar), and the start (cross). Returns the panels' titles."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 1.0 + 0.6 * len(pairs)), sharey=True, squeeze=False)
    titles = []
    for ax, (title, pick) in zip(axes[0], (("office floor", lambda p: p.office),
                                           ("five scenarios (mean over the scenarios)", lambda p: p.scenarios))):
        for row, pair in enumerate(pairs):
            s = pick(pair)
            for offset, spread, colour, name in ((0.15, s.mixed, "tab:green", "stage 7 mixed"),
                                                 (-0.15, s.outdoor, "tab:blue", "stage 7 outdoor")):
                y = row + offset
                ax.plot([spread.low, spread.high], [y, y], color=colour, lw=2, alpha=0.5)
                ax.plot([spread.mean], [y], "o", color=colour, label=name if row == 0 else None)
            ax.plot([s.start], [row], "x", color="black", label="start" if row == 0 else None)
        ax.set_title(title)
        ax.set_xlabel("success (mean over the checkpoints; bar: lowest to highest)")
        ax.set_xlim(0, 1.02)
        ax.grid(alpha=0.3, axis="x")
        titles.append(title)
    axes[0, 0].set_yticks(range(len(pairs)), [f"{p.start_run} @ {p.start_update}" for p in pairs], fontsize=8)
    axes[0, 0].invert_yaxis()
    axes[0, 1].legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return titles


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--pair", nargs=2, action="append", type=Path, required=True,
                    metavar=("SCENARIOS_FOLDER", "OFFICE_FOLDER"),
                    help="a pair's five-scenario and office-floor evaluation folders (repeatable, a row each)")
    ap.add_argument("--mixed", default="mix", help="regular expression naming the mixed run (default: mix)")
    ap.add_argument("--outdoor", help="regular expression naming the outdoor run, where a folder holds more runs")
    ap.add_argument("--out", type=Path, help="write the figure here (PNG); without it, only the table")
    args = ap.parse_args(argv)
    try:
        for mixed_or_outdoor in filter(None, (args.mixed, args.outdoor)):
            try:
                re.compile(mixed_or_outdoor)
            except re.error as err:
                raise InputError(f"--mixed / --outdoor: {mixed_or_outdoor!r} is not a regular expression ({err})")
        checkpoint_curve.check_settings([office for _, office in args.pair])
        checkpoint_curve.check_settings([scenarios for scenarios, _ in args.pair])
        pairs = [read_pair(scenarios, office, args.mixed, args.outdoor) for scenarios, office in args.pair]
    except (InputError, paired_eval.InputError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(markdown(pairs))
    if args.out is not None:
        plot(pairs, args.out)
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
