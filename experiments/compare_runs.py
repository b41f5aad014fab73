"""Where two training runs part, and how each fares in one curriculum stage, from their `metrics.csv`.

    python experiments/compare_runs.py runs/a4_s0_v19_16M runs/a4_s0_v19_s7mixed --stage 7
    python experiments/compare_runs.py runs/a1_s0_v19/metrics.csv runs/a1_s0_v19_rerun/metrics.csv

A paired experiment (two runs branched from one checkpoint, or trained from scratch with one setting
changed) is only clean if the runs are the same run until the setting takes effect. This prints:

- **agreement**: the last update up to which every row of both files agrees in every column but the
  timings (`steps_per_s`), compared as written (the CSV's text, so "equal" means bit for bit as logged),
  and the first update and columns where they differ, with its env-steps; or that one file is a prefix
  of the other, or that they agree over all their rows.
- **stage** (`--stage K`, repeatable): per run, the updates it spent in stage K and the episode-weighted
  success, collision and timeout rates over all of them and over the last `--last` (default 20) of
  them. A row's rates are over the episodes that ended in that update, so weighting by `episodes`
  gives the rate over every episode of those updates.

Runs with several seeds (`num_seeds` > 1) are compared seed by seed. A last row cut short (a run killed
while writing, or still training) is left out with a note. Bad input (a missing or empty file, files
with different columns, a stage no run reached) exits with status 2 and a message.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import NamedTuple

from holonav_jax.run_csv import read_whole_rows

TIMING_COLUMNS = ("steps_per_s",)  # differ between identical runs: wall-clock only
COLUMNS_SHOWN = 4  # differing columns named in the one-line description
DEFAULT_LAST_UPDATES = 20


class InputError(ValueError):
    """Metrics that cannot be compared: raised with a message that names the file or option."""


class Agreement(NamedTuple):
    seed: str
    last_equal_update: int | None  # None: they differ from their first row
    first_differing_update: int | None  # None: no row differs (one may be longer)
    first_differing_env_steps: int | None
    differing_columns: tuple[str, ...]
    rows: tuple[int, int]  # rows of this seed in each file


class StageRates(NamedTuple):
    run: str
    seed: str
    stage: str
    updates: int
    first_update: int
    success: float  # episode-weighted rates over every update in the stage
    collision: float
    timeout: float
    last_updates: int  # how many updates the `last_*` rates cover
    last_success: float
    last_collision: float
    last_timeout: float


def read_metrics(path: Path, warn=None) -> tuple[list[str], list[dict]]:
    """The columns and rows of a run folder's (or a file's) `metrics.csv`, as text. Rows cut short (a run
    killed while writing, or still training) are left out, with a note to `warn`."""
    path = path / "metrics.csv" if path.is_dir() else path
    if not path.is_file():
        raise InputError(f"{path}: no such file (pass a run folder or its metrics.csv)")
    columns, rows, cut_short = read_whole_rows(path)
    for needed in ("seed", "update", "env_steps", "stage", "episodes", "success_rate"):
        if needed not in columns:
            raise InputError(f"{path}: no `{needed}` column; is it a training run's metrics.csv?")
    if not rows:
        raise InputError(f"{path} has no rows yet")
    if cut_short and warn:
        warn(f"note: {path}: left out {cut_short} row(s) cut short (a run killed while writing, or still training)")
    return columns, rows


def _by_seed(rows: list[dict]) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {}
    for r in rows:
        out.setdefault(r["seed"], []).append(r)
    return out


def agreement(columns_a: list[str], rows_a: list[dict], columns_b: list[str], rows_b: list[dict]) -> list[Agreement]:
    """Per seed (in the first file's order), how far the two runs' rows agree."""
    if columns_a != columns_b:
        only = sorted(set(columns_a) ^ set(columns_b))
        raise InputError(f"the files have different columns ({', '.join(only) or 'same names, other order'}); "
                         "they were written by different versions of the trainer")
    compared = [c for c in columns_a if c not in TIMING_COLUMNS]
    a_seeds, b_seeds = _by_seed(rows_a), _by_seed(rows_b)
    if set(a_seeds) != set(b_seeds):
        raise InputError(f"the runs have different seeds ({sorted(a_seeds)} against {sorted(b_seeds)})")
    out = []
    for seed, a in a_seeds.items():
        b = b_seeds[seed]
        last_equal, first_diff, diff_steps, diff_cols = None, None, None, ()
        for ra, rb in zip(a, b):
            cols = tuple(c for c in compared if ra[c] != rb[c])
            if cols:
                first_diff, diff_steps, diff_cols = int(ra["update"]), int(ra["env_steps"]), cols
                break
            last_equal = int(ra["update"])
        out.append(Agreement(seed, last_equal, first_diff, diff_steps, diff_cols, (len(a), len(b))))
    return out


def _weighted(rows: list[dict], column: str) -> float:
    """The rate over every episode of `rows` (an update that finished none logs NaN rates; it adds
    nothing); NaN if none finished an episode."""
    with_episodes = [r for r in rows if float(r["episodes"]) > 0]
    episodes = sum(float(r["episodes"]) for r in with_episodes)
    return (sum(float(r[column]) * float(r["episodes"]) for r in with_episodes) / episodes if episodes
            else float("nan"))


def stage_rates(name: str, rows: list[dict], stage: str, last: int) -> list[StageRates]:
    """Per seed that reached `stage`, its rates over the stage's updates and over the last `last`."""
    out = []
    for seed, seed_rows in _by_seed(rows).items():
        in_stage = [r for r in seed_rows if r["stage"] == stage]
        if not in_stage:
            continue
        tail = in_stage[-last:]
        out.append(StageRates(name, seed, stage, len(in_stage), int(in_stage[0]["update"]),
                              _weighted(in_stage, "success_rate"), _weighted(in_stage, "collision_rate"),
                              _weighted(in_stage, "timeout_rate"), len(tail), _weighted(tail, "success_rate"),
                              _weighted(tail, "collision_rate"), _weighted(tail, "timeout_rate")))
    return out


def describe_agreement(a: Agreement) -> str:
    """One line in words."""
    prefix = f"seed {a.seed}: "
    if a.first_differing_update is None:
        if a.rows[0] == a.rows[1]:
            return prefix + f"all {a.rows[0]} rows agree in every column but the timings"
        return prefix + (f"the shorter run's {min(a.rows)} rows agree with the longer's first {min(a.rows)} "
                         f"(of {max(a.rows)}) in every column but the timings")
    shown = ", ".join(a.differing_columns[:COLUMNS_SHOWN])
    more = len(a.differing_columns) - COLUMNS_SHOWN
    shown += f" and {more} more" if more > 0 else ""
    agreed = ("they differ from their first row" if a.last_equal_update is None
              else f"equal in every column but the timings up to update {a.last_equal_update}")
    return prefix + (f"{agreed}; first difference at update {a.first_differing_update} "
                     f"({a.first_differing_env_steps:,} env-steps) in {shown}")


def markdown_stage(rows: list[StageRates]) -> str:
    """One table over every run and seed."""
    lines = ["| run | seed | stage | updates in it | from update | success | collisions | timeouts "
             "| last updates | success (last) | collisions (last) | timeouts (last) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r.run} | {r.seed} | {r.stage} | {r.updates} | {r.first_update} | {r.success:.3f} "
                     f"| {r.collision:.3f} | {r.timeout:.3f} | {r.last_updates} | {r.last_success:.3f} "
                     f"| {r.last_collision:.3f} | {r.last_timeout:.3f} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("runs", nargs="+", type=Path, help="run folders or their metrics.csv files (two to compare)")
    ap.add_argument("--stage", action="append", default=[], help="curriculum stage to summarise (repeatable)")
    ap.add_argument("--last", type=int, default=DEFAULT_LAST_UPDATES,
                    help=f"updates at the end of the stage for the `last` rates (default {DEFAULT_LAST_UPDATES})")
    args = ap.parse_args(argv)
    try:
        if args.last < 1:
            raise InputError(f"--last must be at least 1, got {args.last}")
        metrics = [read_metrics(p, warn=lambda msg: print(msg, file=sys.stderr)) for p in args.runs]
        if len(metrics) != 2 and not args.stage:
            raise InputError(f"pass two runs to compare (got {len(metrics)}), or --stage K to summarise any number")
        lines = []
        if len(metrics) == 2:
            lines += [f"{args.runs[0]} against {args.runs[1]}:"]
            lines += ["- " + describe_agreement(a) for a in agreement(*metrics[0], *metrics[1])]
            lines.append("")
        for stage in args.stage:
            rates = [r for p, (_, rows) in zip(args.runs, metrics) for r in stage_rates(str(p), rows, stage, args.last)]
            if not rates:
                raise InputError(f"--stage {stage}: no run reached it")
            lines += [markdown_stage(rates), ""]
    except InputError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
