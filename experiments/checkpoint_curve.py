"""A run's evaluation over its training: one metric per checkpoint, from evaluations' `results.csv`.

    python -m holonav_jax.evaluate planners=runs/a1/checkpoints/280,runs/a1/checkpoints/312,... \
        scenarios=all episodes=150 out=eval_a1_checkpoints
    python experiments/checkpoint_curve.py eval_a1_checkpoints [more folders] --out a1_checkpoints.png

`evaluate` labels a planner given as `runs/<name>/checkpoints/<update>` "agent K (<name>, update U)"
(with ", seed S" for a seed of a `num_seeds` run). This script collects those rows: for every run and
scenario the metric's mean and 95 % interval at each update, printed as a markdown table of the means
(one row per update, one column per scenario) and drawn as one line per scenario with its interval
shaded, one panel per run (`--by scenario`: one panel per scenario, a line per run, to set runs side
by side). `--summary` adds, per run and scenario, the mean, standard deviation and range of the metric
over the checkpoints (`--after U`: those after update U only, e.g. leaving out a checkpoint that
several runs started from): how far one checkpoint's figure is from the run's level. The x axis is env
steps per seed when the run's folder is found under `--runs-dir` (the `env_steps` its `metrics.csv`
logged at each update, for that seed), the update number otherwise. Rows of planners without an update
in their label (a run's latest checkpoint, a classic planner) are left out. The folders'
`eval_config.yaml` must agree as `merge_eval.py` requires (the same scenario name on other maps or goal
distances would join one line). Bad input exits with status 2 and a message.
"""

from __future__ import annotations

import argparse
import math
import re
import sys
from pathlib import Path
from typing import NamedTuple

# "agent 1 (a1_s0, update 280)", "agent 1 (a1_s0, seed 1, update 280)": the run (and seed) and update
LABEL = re.compile(r"^agent (?P<agent>\d+) \((?P<run>.+?)(?:, seed (?P<seed>\d+))?, update (?P<update>\d+)\)$")
# ... and a series' label without the update: "agent 1 (a1_s0)", "agent 1 (a1_s0, seed 1)"
RUN_LABEL = re.compile(r"^agent \d+ \((?P<run>.+?)(?:, seed (?P<seed>\d+))?\)$")


class Point(NamedTuple):
    update: int
    mean: float
    low: float
    high: float


class InputError(ValueError):
    """Results that cannot be drawn: raised with a message that names the file or option."""


def series_key(label: str) -> tuple[str, int] | None:
    """(run label without the update, update) of a planner label naming a checkpoint, else None."""
    match = LABEL.match(label)
    if match is None:
        return None
    run = match["run"] if match["seed"] is None else f"{match['run']}, seed {match['seed']}"
    return f"agent {match['agent']} ({run})", int(match["update"])


def check_settings(paths: list[Path]) -> None:
    """InputError if the evaluations' settings make their results incomparable (what merge_eval and
    paired_eval refuse: another map under the same scenario name, other goal distances, max_steps, ...)."""
    from holonav_jax import evaluate

    folders = [path if path.is_dir() else path.parent for path in paths]
    conflict = evaluate.settings_conflict({folder: evaluate.read_settings(folder) for folder in dict.fromkeys(folders)})
    if conflict:
        raise InputError(conflict)


def read_series(paths: list[Path], metric: str) -> dict[str, dict[str, list[Point]]]:
    """{run: {scenario: [Point, ...] by update}} of `metric` over the folders' (or files') results.csv;
    InputError if a file is missing, holds no checkpoint rows of the metric, two files hold the same run,
    scenario and update, or a run's points on a scenario were evaluated over different episode counts (a
    curve of 30-episode and 150-episode figures would mix two samples)."""
    from holonav_jax import evaluate

    series: dict[str, dict[str, dict[int, Point]]] = {}
    episodes: dict[tuple[str, str], dict[int, int]] = {}  # (run, scenario) -> {episode count: an update}
    metrics_seen: set[str] = set()
    for path in paths:
        path = path / "results.csv" if path.is_dir() else path
        if not path.is_file():
            raise InputError(f"{path}: no such file (pass an evaluation folder or its results.csv)")
        try:
            rows = evaluate.read_table(path, ("planner", "scenario", "metric", "mean", "ci_low", "ci_high", "episodes"))
        except ValueError as err:
            raise InputError(str(err)) from None
        for row in rows:
            metrics_seen.add(row["metric"])
            key = series_key(row["planner"])
            if key is None or row["metric"] != metric:
                continue
            run, update = key
            points = series.setdefault(run, {}).setdefault(row["scenario"], {})
            if update in points:
                raise InputError(f"{run}, update {update} on {row['scenario']} is in two files")
            points[update] = Point(update, float(row["mean"]), float(row["ci_low"]), float(row["ci_high"]))
            counts = episodes.setdefault((run, row["scenario"]), {})
            counts.setdefault(int(row["episodes"]), update)
            if len(counts) > 1:
                raise InputError(f"{run} on {row['scenario']}: evaluated over different episode counts ("
                                 + ", ".join(f"{n} at update {u}" for n, u in counts.items())
                                 + "): evaluate its checkpoints with one `episodes=`")
    if metric not in metrics_seen:
        raise InputError(f"--metric: {metric!r} is in none of the files (they have {', '.join(sorted(metrics_seen))})")
    if not series:
        raise InputError("no planner labelled with a checkpoint update (evaluate runs/<name>/checkpoints/<update>)")
    return {run: {s: sorted(p.values()) for s, p in scenarios.items()} for run, scenarios in series.items()}


def env_steps(run_label: str, runs_dir: Path) -> dict[int, int] | None:
    """{update: env steps per seed} from the `metrics.csv` of the run named in `run_label` (its seed's
    rows; the first seed's if the label names none), if that folder is under `runs_dir`; else None."""
    from holonav_jax.run_csv import read_whole_rows

    match = RUN_LABEL.match(run_label)
    metrics = runs_dir / match["run"] / "metrics.csv" if match else None
    if metrics is None or not metrics.is_file():
        return None
    rows = read_whole_rows(metrics).rows
    seeds = sorted({int(r["seed"]) for r in rows})
    seed = int(match["seed"]) if match["seed"] is not None else (seeds[0] if seeds else 0)
    return {int(r["update"]): int(r["env_steps"]) for r in rows if int(r["seed"]) == seed}


def x_values(points: list[Point], steps: dict[int, int] | None) -> list[int]:
    """Env steps of the points' updates where the run's metrics.csv has them all, else the updates."""
    if steps and all(p.update in steps for p in points):
        return [steps[p.update] for p in points]
    return [p.update for p in points]


def markdown(series: dict[str, dict[str, list[Point]]], metric: str, steps: dict[str, dict[int, int] | None]) -> str:
    """One table per run: a row per update (and its env steps if known), a column per scenario."""
    out = []
    for run, scenarios in series.items():
        names = list(scenarios)
        updates = sorted({p.update for points in scenarios.values() for p in points})
        value = {(s, p.update): p.mean for s, points in scenarios.items() for p in points}
        out.append(f"### {run}: {metric}\n")
        out.append("| update | env steps | " + " | ".join(names) + " |")
        out.append("|---" * (len(names) + 2) + "|")
        for u in updates:
            env_steps = f"{steps[run][u]:,}" if steps[run] and u in steps[run] else ""
            cells = [f"{value[s, u]:.2f}" if (s, u) in value else "" for s in names]
            out.append(f"| {u} | {env_steps} | " + " | ".join(cells) + " |")
        out.append("")
    return "\n".join(out)


class Spread(NamedTuple):
    """The metric over a run's checkpoints: how many, their mean, sample standard deviation (nan for one
    checkpoint), lowest and highest checkpoint."""
    checkpoints: int
    mean: float
    sd: float
    low: float
    high: float


def spread(points: list[Point]) -> Spread:
    """The `Spread` of the points' means (each checkpoint counts once, whatever its episodes)."""
    values = [p.mean for p in points]
    mean = sum(values) / len(values)
    sd = math.sqrt(sum((v - mean) ** 2 for v in values) / (len(values) - 1)) if len(values) > 1 else math.nan
    return Spread(len(values), mean, sd, min(values), max(values))


def after_update(series: dict[str, dict[str, list[Point]]], update: int) -> dict[str, dict[str, list[Point]]]:
    """The series with only the checkpoints after `update`; InputError if that leaves a run none."""
    kept = {run: {s: [p for p in points if p.update > update] for s, points in scenarios.items()}
            for run, scenarios in series.items()}
    kept = {run: {s: points for s, points in scenarios.items() if points} for run, scenarios in kept.items()}
    empty = [run for run, scenarios in kept.items() if not scenarios]
    if empty:
        raise InputError(f"--after: {', '.join(empty)} has no checkpoint after update {update}")
    return kept


def summary_markdown(series: dict[str, dict[str, list[Point]]], metric: str) -> str:
    """A row per run and scenario: the metric's `Spread` over the run's checkpoints."""
    out = [f"### {metric} over the checkpoints\n",
           "| run | scenario | checkpoints | updates | mean | sd | lowest | highest |", "|---" * 8 + "|"]
    for run, scenarios in series.items():
        for scenario, points in scenarios.items():
            s = spread(points)
            sd = "" if math.isnan(s.sd) else f"{s.sd:.2f}"
            out.append(f"| {run} | {scenario} | {s.checkpoints} | {points[0].update}-{points[-1].update} | "
                       f"{s.mean:.2f} | {sd} | {s.low:.2f} | {s.high:.2f} |")
    return "\n".join(out) + "\n"


def panels(series: dict[str, dict[str, list[Point]]], by: str) -> dict[str, dict[str, tuple[str, list[Point]]]]:
    """{panel title: {line label: (run, points)}}: a panel per run with a line per scenario (`by="run"`)
    or a panel per scenario with a line per run (`by="scenario"`)."""
    if by == "run":
        return {run: {s: (run, points) for s, points in scenarios.items()} for run, scenarios in series.items()}
    out: dict[str, dict[str, tuple[str, list[Point]]]] = {}
    for run, scenarios in series.items():
        for scenario, points in scenarios.items():
            out.setdefault(scenario, {})[run] = (run, points)
    return out


def plot(series: dict[str, dict[str, list[Point]]], metric: str, steps: dict[str, dict[int, int] | None],
         out: Path, by: str = "run") -> list[tuple[str, list[str]]]:
    """One panel per run (each scenario a line) or per scenario (each run a line, `by="scenario"`): the
    metric over the checkpoints, its interval shaded. Returns each panel's (title, line labels)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    grouped = panels(series, by)
    fig, axes = plt.subplots(len(grouped), 1, figsize=(8, 3.6 * len(grouped)), squeeze=False)
    for ax, (title, lines) in zip(axes[:, 0], grouped.items()):
        in_steps = False
        for label, (run, points) in lines.items():
            x = x_values(points, steps[run])
            in_steps = in_steps or x != [p.update for p in points]
            line, = ax.plot(x, [p.mean for p in points], marker="o", label=label)
            ax.fill_between(x, [p.low for p in points], [p.high for p in points], color=line.get_color(),
                            alpha=0.15)
        ax.set_title(title)
        ax.set_xlabel("env steps per seed" if in_steps else "update")
        ax.set_ylabel(metric)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, ncol=3 if by == "run" else 1)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    drawn = [(ax.get_title(), [t.get_text() for t in ax.get_legend().get_texts()]) for ax in axes[:, 0]]
    plt.close(fig)
    return drawn


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("folders", nargs="+", type=Path, help="evaluation folders (or their results.csv)")
    ap.add_argument("--metric", default="success", help="a metric of results.csv (default: success)")
    ap.add_argument("--runs-dir", type=Path, default=Path("runs"),
                    help="where the runs' folders are, for env steps on the x axis (default: runs)")
    ap.add_argument("--run", action="append",
                    help="only this run's rows, as labelled without the update, e.g. 'agent 1 (a1_s0)' (repeatable)")
    ap.add_argument("--by", choices=("run", "scenario"), default="run",
                    help="one panel per run, a line per scenario (default), or per scenario, a line per run")
    ap.add_argument("--summary", action="store_true",
                    help="also print each run's mean, sd and range of the metric over its checkpoints")
    ap.add_argument("--after", type=int, metavar="UPDATE",
                    help="only the checkpoints after this update (e.g. leave out the one the runs started from)")
    ap.add_argument("--out", type=Path, help="write the figure here (PNG); without it, only the table")
    args = ap.parse_args(argv)
    from holonav_jax import cli

    try:
        if args.out is not None:  # before the table is printed
            if args.out.suffix != ".png":
                raise InputError(f"--out: must name a .png file, got {args.out}")
            problem = cli.unwritable_folder(args.out.parent)
            if problem:
                raise InputError(f"--out: {problem}")
        check_settings(args.folders)
        series = read_series(args.folders, args.metric)
        for run in args.run or []:
            if run not in series:
                raise InputError(f"--run: {run!r} has no checkpoint rows (runs: {', '.join(series)})")
        series = {run: v for run, v in series.items() if not args.run or run in args.run}
        if args.after is not None:
            series = after_update(series, args.after)
    except InputError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    steps = {run: env_steps(run, args.runs_dir) for run in series}
    print(markdown(series, args.metric, steps))
    if args.summary:
        print(summary_markdown(series, args.metric))
    if args.out is not None:
        plot(series, args.metric, steps, args.out, by=args.by)
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
