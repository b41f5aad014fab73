"""Success and failure per fixed map of a scenario, from evaluations' `episodes.csv` files.

    python experiments/per_map.py docs/eval_office_40m_agent1_16M_seed0 [--scenario map_office]
    python experiments/per_map.py old_folder/episodes.csv --maps 4      # written before the `map` column

A scenario's episodes cycle through its fixed maps (a map: one start, goal and obstacle layout; the
built-in scenarios have one, a ROS map scenario four start-goal pairs), so a planner can succeed on
some maps every time and never on another (the office floor's detour pairs). Prints one markdown
table per scenario: for every planner and map the episodes, the success rate with its 95 % Wilson
interval, the timeouts, the episodes with at least one collision, and the mean path length in metres
over every episode (a failed episode drives on until the time runs out, so a long mean path with many
timeouts means the robot wandered); then the planner's row over all maps.

Evaluations written before 2026-12-18 have no `map` column: a built-in scenario's episodes then get
episode % its own number of maps, and those of a ROS map scenario episode % `--maps N`, the evaluation's
own rule (`scenarios.episode_levels`). Evaluations whose settings differ (another map file under the same
scenario name, max_steps, ...: evaluate.settings_conflict, as merge_eval and paired_eval check) are
refused. Bad input exits with status 2 and a message.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import NamedTuple

from holonav_jax.metrics import wilson_interval
from holonav_jax.scenarios import SCENARIOS

ALL_MAPS = "all"  # the map label of a planner's row over every map


class MapRow(NamedTuple):
    planner: str
    scenario: str
    map: str  # the map index, or ALL_MAPS
    episodes: int
    success: float  # rate
    low: float  # 95 % Wilson interval of the success rate
    high: float
    timeouts: int
    collided: int  # episodes with at least one collision
    mean_path_m: float


class InputError(ValueError):
    """Episodes that cannot be split by map: raised with a message that names the file or option."""


def read_rows(paths: list[Path], maps: int | None) -> list[dict]:
    """Every episode row of the files (or evaluation folders), each with an int `map`; InputError if an
    episode of a planner and scenario is in two files (it would be counted twice), or a file is not an
    evaluation's episodes.csv."""
    from holonav_jax import evaluate

    rows = []
    origin: dict[tuple[str, str, str], Path] = {}
    for path in paths:
        path = path / "episodes.csv" if path.is_dir() else path
        if not path.is_file():
            raise InputError(f"{path}: no such file (pass an evaluation folder or its episodes.csv)")
        try:
            read = evaluate.read_table(path, ("planner", "scenario", "episode"))
        except ValueError as err:
            raise InputError(str(err)) from None
        for row in read:
            episode = (row["planner"], row["scenario"], row["episode"])
            if episode in origin:
                raise InputError(f"episode {episode[2]} of {episode[0]!r} on {episode[1]} is in {origin[episode]} "
                                 f"and in {path}: pass each evaluation once")
            origin[episode] = path
            if row.get("map", "") != "":
                row["map"] = int(row["map"])
            elif row["scenario"] in SCENARIOS:  # a built-in scenario: its own number of maps
                row["map"] = int(row["episode"]) % SCENARIOS[row["scenario"]].num_maps
            elif maps is not None:
                row["map"] = int(row["episode"]) % maps
            else:
                raise InputError(f"{path}: the episodes of {row['scenario']} have no `map` column (an evaluation "
                                 "written before 2026-12-18): pass --maps N, the scenario's number of maps "
                                 "(4 for a ROS map)")
            rows.append(row)
    return rows


def _summary(planner: str, scenario: str, label: str, rows: list[dict]) -> MapRow:
    successes = sum(float(r["success"]) == 1.0 for r in rows)
    low, high = wilson_interval(successes, len(rows))
    return MapRow(planner, scenario, label, len(rows), successes / len(rows), low, high,
                  sum(float(r["timeout"]) == 1.0 for r in rows), sum(float(r["collisions"]) > 0 for r in rows),
                  sum(float(r["path_length"]) for r in rows) / len(rows))


def per_map(rows: list[dict], scenarios: list[str] | None = None) -> list[MapRow]:
    """One `MapRow` per (scenario, planner, map) in order of first appearance, each planner's maps in
    index order and followed by its row over all maps."""
    groups: dict[tuple[str, str], dict[int, list[dict]]] = {}
    for r in rows:
        if scenarios is None or r["scenario"] in scenarios:
            groups.setdefault((r["scenario"], r["planner"]), {}).setdefault(r["map"], []).append(r)
    if scenarios is not None:
        missing = sorted(set(scenarios) - {scenario for scenario, _ in groups})
        if missing:
            have = sorted({r["scenario"] for r in rows})
            raise InputError(f"--scenario {', '.join(missing)}: not in the episodes (they hold {', '.join(have)})")
    out = []
    for (scenario, planner), by_map in groups.items():
        out += [_summary(planner, scenario, str(m), by_map[m]) for m in sorted(by_map)]
        out.append(_summary(planner, scenario, ALL_MAPS, [r for m in sorted(by_map) for r in by_map[m]]))
    return out


def check_settings(paths: list[Path]) -> None:
    """InputError if the evaluations' settings make their episodes incomparable (what merge_eval and
    paired_eval refuse: another map under the same scenario name, so other start-goal pairs behind the same
    map numbers, other goal distances, max_steps, ...)."""
    from holonav_jax import evaluate

    folders = [path if path.is_dir() else path.parent for path in paths]
    conflict = evaluate.settings_conflict({folder: evaluate.read_settings(folder) for folder in dict.fromkeys(folders)})
    if conflict:
        raise InputError(conflict)


def markdown(rows: list[MapRow]) -> str:
    """One table per scenario."""
    lines = []
    for scenario in dict.fromkeys(r.scenario for r in rows):
        lines += [f"### {scenario}", "",
                  "| planner | map | episodes | success [95 %] | timeouts | collided | mean path (m) |",
                  "|---|---|---|---|---|---|---|"]
        for r in rows:
            if r.scenario == scenario:
                lines.append(f"| {r.planner} | {r.map} | {r.episodes} | {r.success:.2f} [{r.low:.2f}, {r.high:.2f}] "
                             f"| {r.timeouts} | {r.collided} | {r.mean_path_m:.1f} |")
        lines.append("")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("paths", nargs="+", type=Path, help="evaluation folders or their episodes.csv files")
    ap.add_argument("--scenario", action="append", help="scenario to show (repeatable; default: all)")
    ap.add_argument("--maps", type=int, help="a ROS map scenario's number of maps, for files without a `map` column")
    args = ap.parse_args(argv)
    try:
        if args.maps is not None and args.maps < 1:
            raise InputError(f"--maps must be at least 1, got {args.maps}")
        episodes = read_rows(args.paths, args.maps)
        check_settings(args.paths)
        if not episodes:
            raise InputError(f"no episodes in {', '.join(map(str, args.paths))}")
        rows = per_map(episodes, args.scenario)
    except InputError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(markdown(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
