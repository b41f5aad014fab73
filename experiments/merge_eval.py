"""Merge the `results.csv` of several `python -m holonav_jax.evaluate` runs into one table and bar charts.

    python experiments/merge_eval.py eval_agents eval_classic --out eval_all

Useful when planners were evaluated separately (e.g. the classic planners once, each new agent later):
the scenarios' episodes are the same in every run as long as `episodes` and `max_steps` match (the
episode counts are checked; `max_steps` is not recorded in results.csv, so keep it the same). Writes
`results.csv`, `results.md` and `bars_<metric>.png` into `--out`, and `episodes.csv` when every folder has one.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

from holonav_jax import evaluate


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
    planners = list(dict.fromkeys(r["planner"] for r in rows))
    known = evaluate.scenarios_lib.SCENARIOS
    scenario_names = [s for s in known if any(r["scenario"] == s for r in rows)]
    scenario_names += [s for s in dict.fromkeys(r["scenario"] for r in rows) if s not in known]  # map_<name>
    counts = {(r["planner"], r["scenario"]): r["episodes"] for r in rows if r["metric"] == "success"}
    if len(set(counts.values())) > 1:
        print(f"error: the runs used different episode counts: {sorted(set(counts.values()))}", file=sys.stderr)
        return 2
    missing = [(p, s) for p in planners for s in scenario_names if (p, s) not in counts]
    if missing:
        print(f"error: no results for {missing}", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    evaluate.write_results(args.out, rows)
    have_episodes = [(folder / "episodes.csv").is_file() for folder in args.folders]
    if all(have_episodes):
        evaluate.write_episodes(args.out, [r for folder in args.folders for r in read_csv(folder / "episodes.csv")])
    elif any(have_episodes):
        print("note: not every folder has episodes.csv (older evaluations wrote none); merged results.csv only")
    (args.out / "results.md").write_text(evaluate.markdown(rows, planners, scenario_names))
    evaluate.bar_charts(args.out, rows, planners, scenario_names)
    print(f"merged {len(planners)} planners x {len(scenario_names)} scenarios -> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
