"""Paired comparison of planners on the same evaluation episodes, from `episodes.csv` files.

    python experiments/paired_eval.py docs/eval_30M/seed0/episodes.csv docs/eval_30M/agents45_seed0/episodes.csv \
        --scenario clusters --metric path_length --reference "agent 2 (agent2_30M)"

`python -m holonav_jax.evaluate` draws a scenario's episodes from the scenario's seed alone, so two
evaluations with the same settings run every planner on the same starts, goals and obstacles.
Comparing planners episode by episode then removes the variation between episodes, which the
per-planner intervals of `results.md` carry in full. The files' folders' `eval_config.yaml` must agree
as `experiments/merge_eval.py` requires (`max_steps`, `max_collisions`, the map scenarios' goal
distances and map files, ...; exit 2 naming the setting); a folder without one (written before
2026-12-17) is paired with a note.

- `success` (and the other 0/1 rates): the difference of the rates, with the exact two-sided McNemar
  test on the discordant episodes (one planner succeeds, the other does not).
- every other metric: the mean of the per-episode differences A - B with a 95 % interval and the
  two-sided p-value of the paired t test (Student's t with n - 1 degrees of freedom; until 2026-12-18
  the normal approximation, too small a p and too narrow an interval for a few pairs). Episodes count
  only where both values are defined, and by default only where both planners succeeded
  (`--all-episodes` drops that condition): an episode that fails drives on
  until the time limit (in evaluation a collision stops the robot's move but not the episode), so its
  path length, time and smoothness measure something else.

Episode `e` of a scenario is the same whatever `episodes` an evaluation ran (its seed is the scenario's
seed folded with `e`), so an evaluation of 30 episodes shares its episodes with the first 30 of one of
150: `--shared-episodes` pairs on the episodes both planners ran (otherwise different episode sets are
an error). `--pooled` adds, for each pair of planners, one row over the episodes of every scenario
compared, where they share two or more (one McNemar test or one paired t test on all of them).
`--holm` adds Holm-adjusted p-values, for reading many comparisons at once: over the per-scenario rows,
and separately over the pooled rows. `--only FILE NAME` (repeatable) reads only the named planners from
that file (the others' rows are left out), e.g. an older evaluation of a planner that another file also
holds.

Prints one markdown table. A p-value is per comparison: with many comparisons, expect some small ones
by chance.
"""

from __future__ import annotations

import argparse
import itertools
import math
import sys
from fractions import Fraction
from pathlib import Path
from typing import NamedTuple

import numpy as np

from holonav_jax import metrics

RATE_METRICS = ("success", "timeout")


class Comparison(NamedTuple):
    first: str
    second: str
    scenario: str
    pairs: int  # episodes compared
    mean_first: float
    mean_second: float
    difference: float  # first - second
    low: float  # 95 % interval of the difference (NaN for rates: the test is exact instead)
    high: float
    p_value: float
    only_first: int | None = None  # rates: episodes where only the first planner scored 1 (None otherwise)
    only_second: int | None = None


class InputError(ValueError):
    """Episodes that cannot be paired: raised with a message that names the planner or scenario."""


def check_settings(paths: list[Path]) -> list[Path]:
    """The files whose folder has no eval_config.yaml (not checked); InputError if the others' settings
    make their episodes or metrics incomparable (evaluate.settings_conflict)."""
    from holonav_jax import evaluate

    settings = {path: evaluate.read_settings(path.parent) for path in dict.fromkeys(paths)}
    conflict = evaluate.settings_conflict(settings)
    if conflict:
        raise InputError(conflict)
    return [path for path, s in settings.items() if s is None]


def read_episodes(paths: list[Path], only: dict[Path, set[str]] | None = None,
                  ) -> dict[tuple[str, str], dict[int, dict[str, float]]]:
    """{(planner, scenario): {episode: {metric: value}}} over every file; a planner may be in one file only.

    `only`: {file: planners}: from a file named there only those planners are read (InputError for a
    file that is not among `paths` or a planner the file does not hold); the other files are read whole.
    InputError too for a file that is not an evaluation's episodes.csv.
    """
    from holonav_jax import evaluate

    resolved: dict[Path, set[str]] = {}
    for path, names in (only or {}).items():
        resolved.setdefault(path.resolve(), set()).update(names)
    only = resolved
    for path in only:
        if path not in {p.resolve() for p in paths}:
            raise InputError(f"--only: {path} is not among the files")
    table: dict[tuple[str, str], dict[int, dict[str, float]]] = {}
    origin: dict[tuple[str, str], Path] = {}
    for path in paths:
        if not path.is_file():
            raise InputError(f"{path}: no such file (pass the episodes.csv of an evaluation)")
        held: set[str] = set()
        try:
            read = evaluate.read_table(path, ("planner", "scenario", "episode"))
        except ValueError as err:
            raise InputError(str(err)) from None
        for row in read:
            held.add(row["planner"])
            if path.resolve() in only and row["planner"] not in only[path.resolve()]:
                continue
            key = (row["planner"], row["scenario"])
            if key in origin and origin[key].resolve() != path.resolve():
                raise InputError(f"planner {key[0]!r} on {key[1]} is in both {origin[key]} and {path}: "
                                 "pass evaluations of one seed set, rename the runs, or keep one with "
                                 "--only FILE NAME")
            origin[key] = path
            values = {k: float(v) for k, v in row.items() if k not in ("planner", "scenario", "episode", "map")}
            table.setdefault(key, {})[int(row["episode"])] = values
        for name in sorted(only.get(path.resolve(), set()) - held):
            raise InputError(f"--only: {path} holds no planner {name!r} (it holds {', '.join(sorted(held))})")
    if not table:
        raise InputError(f"no episodes in {', '.join(map(str, paths))}")
    return table


def mcnemar_p(only_first: int, only_second: int) -> float:
    """Exact two-sided McNemar p-value: discordant counts against Binomial(n, 1/2)."""
    n = only_first + only_second
    if n == 0:
        return 1.0
    k = min(only_first, only_second)
    tail = Fraction(sum(math.comb(n, i) for i in range(k + 1)), 2**n)  # exact: 2.0**n overflows from n = 1024
    return min(1.0, float(2 * tail))


def compare(first: dict, second: dict, metric: str, both_succeeded: bool, shared_episodes: bool = False,
            ) -> tuple:
    """(pairs, mean first, mean second, difference, low, high, p) over the episodes both planners ran;
    for a rate metric also the two discordant counts (only first, only second).

    `first`, `second`: {episode: {metric: value}} (any sortable episode key). With `shared_episodes`
    the episodes only one of them ran are left out; otherwise they must have run the same ones.
    """
    if shared_episodes:
        episodes = sorted(first.keys() & second.keys())
        if not episodes:
            raise InputError("the two planners share no episode")
    else:
        episodes = sorted(first)
        if sorted(second) != episodes:
            raise InputError("the two planners ran different episodes (evaluate both with the same `episodes`, "
                             "or pass --shared-episodes to pair on the episodes both ran)")
    a = np.array([first[e][metric] for e in episodes])
    b = np.array([second[e][metric] for e in episodes])
    if metric in RATE_METRICS:
        only_first, only_second = int(np.sum((a == 1) & (b == 0))), int(np.sum((a == 0) & (b == 1)))
        return (len(a), float(a.mean()), float(b.mean()), float(a.mean() - b.mean()), math.nan, math.nan,
                mcnemar_p(only_first, only_second), only_first, only_second)
    keep = np.isfinite(a) & np.isfinite(b)
    if both_succeeded:
        keep &= np.array([first[e]["success"] == 1 and second[e]["success"] == 1 for e in episodes])
    a, b = a[keep], b[keep]
    n = len(a)
    if n < 2:
        return n, math.nan, math.nan, math.nan, math.nan, math.nan, math.nan
    d = a - b
    mean = float(d.mean())
    sd = float(d.std(ddof=1))
    half = metrics.student_t_95(n - 1) * sd / math.sqrt(n)
    if sd > 0:  # two-sided paired t test
        p = 1.0 - metrics.student_t_central(mean / (sd / math.sqrt(n)), n - 1)
    else:  # every difference equal: no doubt either way
        p = 1.0 if mean == 0 else 0.0
    return n, float(a.mean()), float(b.mean()), mean, mean - half, mean + half, p


POOLED = "pooled over {} scenarios"  # the scenario column of a --pooled row


def comparisons(table, metric: str, scenarios: list[str] | None, reference: str | None,
                both_succeeded: bool, shared_episodes: bool = False, pooled: bool = False) -> list[Comparison]:
    """Every pair of planners (or each against `reference`) on each scenario they share; with `pooled`,
    after them one row per pair over the episodes of all those scenarios together (where they share two
    or more)."""
    planners = sorted({p for p, _ in table})
    all_scenarios = sorted({s for _, s in table})
    for s in scenarios or []:
        if s not in all_scenarios:
            raise InputError(f"--scenario: {s!r} is in none of the files (they have {', '.join(all_scenarios)})")
    if reference is not None and reference not in planners:
        raise InputError(f"--reference: {reference!r} is in none of the files (planners: {', '.join(planners)})")
    some_row = next(iter(next(iter(table.values())).values()))
    if metric not in some_row:
        raise InputError(f"--metric: {metric!r} is not a column (columns: {', '.join(some_row)})")
    if reference is None:
        pairs = list(itertools.combinations(planners, 2))
    else:
        pairs = [(p, reference) for p in planners if p != reference]
    out = []
    shared: dict[tuple[str, str], list[str]] = {pair: [] for pair in pairs}
    for scenario in scenarios or all_scenarios:
        for first, second in pairs:
            if (first, scenario) not in table or (second, scenario) not in table:
                continue
            try:
                stats = compare(table[first, scenario], table[second, scenario], metric, both_succeeded,
                                shared_episodes)
            except InputError as err:
                raise InputError(f"{first} against {second} on {scenario}: {err}") from None
            out.append(Comparison(first, second, scenario, *stats))
            shared[first, second].append(scenario)
    if pooled:
        for (first, second), names in shared.items():
            if len(names) < 2:  # one scenario: its own row already
                continue
            episodes = [{(s, e): v for s in names for e, v in table[planner, s].items()} for planner in (first, second)]
            out.append(Comparison(first, second, POOLED.format(len(names)),
                                  *compare(*episodes, metric, both_succeeded, shared_episodes)))
    return out


def holm(p_values: list[float]) -> list[float]:
    """Holm's step-down adjustment of p-values for testing them all at once (in the input's order): the
    k-th smallest becomes max over j <= k of min(1, (m - j + 1) p_(j)). An adjusted p below alpha keeps
    the chance of any false rejection among the m below alpha. NaN (no test) stays NaN and is not counted."""
    tested = sorted((p, i) for i, p in enumerate(p_values) if not math.isnan(p))
    out = [math.nan] * len(p_values)
    running = 0.0
    for rank, (p, i) in enumerate(tested):
        running = max(running, min(1.0, (len(tested) - rank) * p))
        out[i] = running
    return out


def holm_by_kind(rows: list[Comparison]) -> list[float]:
    """Holm-adjusted p-values of `rows`, in their order, adjusted within each kind of row: the
    per-scenario rows together, the pooled rows together (a pooled row restates its scenarios' episodes,
    so the two kinds are two readings of the same data, not one family)."""
    pooled = [r.scenario.startswith(POOLED.split("{")[0]) for r in rows]
    adjusted = [math.nan] * len(rows)
    for kind in (False, True):
        index = [i for i, is_pooled in enumerate(pooled) if is_pooled == kind]
        for i, p in zip(index, holm([rows[i].p_value for i in index])):
            adjusted[i] = p
    return adjusted


def markdown(rows: list[Comparison], metric: str, adjusted: list[float] | None = None) -> str:
    """One table row per comparison; rates get the discordant counts and the McNemar p, other metrics
    an interval and a p; `adjusted` (one per row, e.g. `holm`) adds a column."""
    rate = metric in RATE_METRICS
    tail = "A only | B only | McNemar p (exact)" if rate else "95 % interval of A - B | p"
    header = f"| scenario | A | B | episodes | {metric} A | {metric} B | A - B | {tail} |"
    if adjusted is not None:
        header += " Holm p |"
    lines = [header, "|---" * header.count(" | ") + "|---|"]
    for i, r in enumerate(rows):
        if rate:
            stats = f"{r.only_first} | {r.only_second} | {r.p_value:.3g}"
        else:
            stats = f"[{r.low:+.3f}, {r.high:+.3f}] | {r.p_value:.3g}"
        line = (f"| {r.scenario} | {r.first} | {r.second} | {r.pairs} | {r.mean_first:.3f} | "
                f"{r.mean_second:.3f} | {r.difference:+.3f} | {stats} |")
        if adjusted is not None:
            line += f" {adjusted[i]:.3g} |"
        lines.append(line)
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("files", nargs="+", type=Path, help="episodes.csv files of evaluations with the same episodes")
    ap.add_argument("--metric", default="success", help="a column of episodes.csv (default: success)")
    ap.add_argument("--scenario", action="append", help="scenario to compare on (repeatable; default: all)")
    ap.add_argument("--reference", help="compare every planner with this one (default: every pair)")
    ap.add_argument("--all-episodes", action="store_true",
                    help="for metrics other than rates, count episodes that a planner failed as well")
    ap.add_argument("--shared-episodes", action="store_true",
                    help="pair on the episodes both planners ran (e.g. 30 against the first 30 of 150)")
    ap.add_argument("--pooled", action="store_true",
                    help="add one row per pair of planners over all the scenarios compared")
    ap.add_argument("--holm", action="store_true",
                    help="add Holm-adjusted p-values (many comparisons at once): over the per-scenario rows, "
                         "and separately over the pooled rows")
    ap.add_argument("--only", nargs=2, action="append", metavar=("FILE", "NAME"), default=[],
                    help="from FILE (one of the files) read only planner NAME (repeatable)")
    args = ap.parse_args(argv)
    only: dict[Path, set[str]] = {}
    for file, name in args.only:
        only.setdefault(Path(file), set()).add(name)
    try:
        table = read_episodes(args.files, only)
        unchecked = check_settings(args.files)
        rows = comparisons(table, args.metric, args.scenario, args.reference, both_succeeded=not args.all_episodes,
                           shared_episodes=args.shared_episodes, pooled=args.pooled)
    except InputError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if unchecked:
        print(f"note: {', '.join(map(str, unchecked))}: no eval_config.yaml beside it (evaluated before "
              "2026-12-17), its settings are not checked", file=sys.stderr)
    print(markdown(rows, args.metric, holm_by_kind(rows) if args.holm else None))
    return 0


if __name__ == "__main__":
    sys.exit(main())
