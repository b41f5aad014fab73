"""Merge the `results.csv` of several `python -m holonav_jax.evaluate` runs into one table and bar charts.

    python experiments/merge_eval.py eval_agents eval_classic --out eval_all

Useful when planners were evaluated separately (e.g. the classic planners once, each new agent later):
the scenarios' episodes are the same in every run as long as `episodes` and the settings that change
episodes or metrics match (`max_steps`, `clearance_reach`, ...: evaluate.COMPARABLE_SETTINGS, read from
each folder's eval_config.yaml; a mismatch exits with status 2 and names the setting), and a map
scenario they share ran on the same map files (their sha256, recorded since 2026-12-18). Folders written
before 2026-12-17 have no eval_config.yaml: they are merged with a note, as their settings cannot be
checked (and their min_clearance was capped at 0.4 m). Writes `results.csv`, `results.md`,
`bars_<metric>.png` and `eval_config.yaml` (the settings the folders that have them share, with
`unchecked_from` naming the folders that had none, so a later merge or pairing still checks the rest)
into `--out`, and `episodes.csv` when every folder has one; an `--out` that holds earlier results is
refused, and on an error nothing is left in it (the outputs are staged as `evaluate` stages its own).
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

from holonav_jax import cli, evaluate

UNCHECKED_FROM = "unchecked_from"  # eval_config.yaml: the merged folders whose settings were not recorded


def read_csv(path: Path) -> list[dict]:
    with path.open() as f:
        return list(csv.DictReader(f))


def read_rows(folder: Path) -> list[dict]:
    return [{**r, "mean": float(r["mean"]), "ci_low": float(r["ci_low"]), "ci_high": float(r["ci_high"]),
             "episodes": int(r["episodes"])} for r in read_csv(folder / "results.csv")]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("folders", nargs="+", type=Path, help="evaluation output folders (with results.csv)")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)
    problem = cli.unwritable_folder(args.out)
    if problem:
        print(f"error: --out: {problem}", file=sys.stderr)
        return 2
    rows: list[dict] = []
    seen: dict[str, Path] = {}  # planner label -> the folder it came from
    for folder in args.folders:
        if not (folder / "results.csv").is_file():
            print(f"error: {folder} has no results.csv", file=sys.stderr)
            return 2
        folder_rows = read_rows(folder)
        for planner in dict.fromkeys(r["planner"] for r in folder_rows):
            if planner in seen:
                print(f"error: planner {planner!r} is in both {seen[planner]} and {folder}: its rows could not "
                      "be told apart (rename a run folder and evaluate it again)", file=sys.stderr)
                return 2
            seen[planner] = folder
        rows += folder_rows
    earlier = evaluate.earlier_results(args.out)
    if earlier:
        print(f"error: --out {args.out} holds earlier results ({', '.join(earlier)}): choose another --out or "
              "remove it", file=sys.stderr)
        return 2
    settings = {folder: evaluate.read_settings(folder) for folder in args.folders}
    checked = {folder: s for folder, s in settings.items() if s is not None}
    conflict = evaluate.settings_conflict(settings)
    if conflict:
        print(f"error: {conflict}", file=sys.stderr)
        return 2
    unchecked = [str(folder) for folder, s in settings.items() if s is None]
    if unchecked:
        print(f"note: {', '.join(unchecked)} have no {evaluate.SETTINGS_FILE} (evaluated before 2026-12-17): their "
              "max_steps and clearance_reach cannot be checked, and their min_clearance was capped at 0.4 m",
              file=sys.stderr)
    inherited = [f for s in checked.values() for f in s.get(UNCHECKED_FROM) or []]  # merged into an input before
    if inherited:
        print(f"note: the inputs hold results of {', '.join(inherited)}, merged without {evaluate.SETTINGS_FILE}: "
              "their settings are not checked", file=sys.stderr)
    unchecked += inherited
    planners = list(dict.fromkeys(r["planner"] for r in rows))
    known = evaluate.scenarios_lib.SCENARIOS
    scenario_names = [s for s in known if any(r["scenario"] == s for r in rows)]
    scenario_names += [s for s in dict.fromkeys(r["scenario"] for r in rows) if s not in known]  # map_<name>
    counts = {(r["planner"], r["scenario"]): r["episodes"] for r in rows if r["metric"] == "success"}
    if len(set(counts.values())) > 1:
        print(f"error: the runs used different episode counts: {sorted(set(counts.values()))}", file=sys.stderr)
        return 2
    present = {(r["planner"], r["scenario"], r["metric"]) for r in rows}
    missing = [(p, s, m) for p in planners for s in scenario_names for m in evaluate.METRICS
               if (p, s, m) not in present]
    if missing:
        print(f"error: no results for {missing[:5]}{' ...' if len(missing) > 5 else ''} ({len(missing)} planner, "
              "scenario and metric rows missing)", file=sys.stderr)
        return 2
    have_episodes = [(folder / "episodes.csv").is_file() for folder in args.folders]
    with evaluate.staged_output(args.out, replace=False) as staging:
        evaluate.write_results(staging, rows)
        if all(have_episodes):
            evaluate.write_episodes(staging, [r for folder in args.folders for r in read_csv(folder / "episodes.csv")])
        elif any(have_episodes):
            print("note: not every folder has episodes.csv (older evaluations wrote none); merged results.csv only",
                  file=sys.stderr)
        if checked:
            first = next(iter(checked.values()))
            hashes = {name: h for s in checked.values() for name, h in (s.get(evaluate.MAP_HASHES) or {}).items()}
            classic = {label: c for s in checked.values()
                       for label, c in (s.get(evaluate.CLASSIC_SETTINGS) or {}).items()}
            evaluate.write_settings(staging, {**{k: first.get(k) for k in evaluate.COMPARABLE_SETTINGS},
                                              "episodes": int(next(iter(counts.values()))),
                                              **({evaluate.MAP_HASHES: hashes} if hashes else {}),
                                              **({evaluate.CLASSIC_SETTINGS: classic} if classic else {}),
                                              "merged_from": [str(f) for f in args.folders],
                                              **({UNCHECKED_FROM: unchecked} if unchecked else {})})
        (staging / "results.md").write_text(evaluate.markdown(rows, planners, scenario_names))
        evaluate.bar_charts(staging, rows, planners, scenario_names)
    print(f"merged {len(planners)} planners x {len(scenario_names)} scenarios -> {args.out}")
    return 0

if __name__ == "__main__":
    sys.exit(main())
