#!/usr/bin/env bash
# The evaluation half of experiments/stage7_map_kind_pair.sh, for two runs trained on from one checkpoint
# (there: stage 7 outdoor and stage 7 mixed): the start and every checkpoint each run kept after it, on
# the same episodes of the five scenarios and of the 40 x 30 m office floor; then where the two runs
# part (compare_runs.py), each run's success per checkpoint with its spread over the checkpoints
# (checkpoint_curve.py: a table and checkpoints.png in each folder), the final checkpoints paired
# episode by episode (paired_eval.py), the office floor per start-goal pair (per_map.py), the pair in
# one row (stage7_pairs_table.py, the second run as the mixed one) and the two runs' training figures
# (in the first folder's training/).
#
#   bash experiments/stage7_pair_eval.sh runs/a1_s0_8M/checkpoints/248 runs/a1_s0_8M_s7out \
#       runs/a1_s0_8M_s7mix docs/eval_<...> docs/eval_office_40m_<...>      # EPISODES=150 by default
#
# Refuses (exit 2, nothing written) output folders that exist, a start that is not a checkpoint, a run
# folder without config.yaml, a run of several seeds (num_seeds > 1: its checkpoints' labels name a seed),
# two runs in different folders, and a run that kept no checkpoint after the start; says so when a run's
# recorded init_from is another checkpoint. If an evaluation fails after the first has written its
# folder, remove that folder before running again.
set -euo pipefail

usage="usage: stage7_pair_eval.sh runs/<source>/checkpoints/<update> runs/<first> runs/<second> SCENARIOS_OUT OFFICE_OUT"
[[ $# -eq 5 ]] || { echo "$usage" >&2; exit 2; }
start_checkpoint=${1%/}
first_run=${2%/}
second_run=${3%/}
eval_scenarios=$4
eval_office=$5
episodes=${EPISODES:-150}
office=${OFFICE_MAP:-maps/office.yaml}

start=$(basename "$start_checkpoint")
[[ "$start" =~ ^[0-9]+$ && -d "$start_checkpoint" && $(basename "$(dirname "$start_checkpoint")") == checkpoints ]] || {
  echo "stage7_pair_eval.sh: $start_checkpoint is not a run's checkpoint (runs/<name>/checkpoints/<update>)" >&2
  exit 2
}
for path in "$eval_scenarios" "$eval_office"; do
  [[ ! -e "$path" ]] || { echo "stage7_pair_eval.sh: $path exists; nothing was evaluated" >&2; exit 2; }
done
[[ -f "$office" ]] || { echo "stage7_pair_eval.sh: $office not found (python experiments/office_map.py $office)" >&2; exit 2; }

[[ "$(dirname "$first_run")" == "$(dirname "$second_run")" ]] || {
  echo "stage7_pair_eval.sh: $first_run and $second_run must be in one folder (checkpoint_curve reads their env steps from it)" >&2
  exit 2
}

after() {  # a run's kept checkpoints after the start, comma-separated as planners (empty if none)
  python -c "import sys; from pathlib import Path; from holonav_jax.run_folder import saved_checkpoints
print(','.join(f'{sys.argv[1]}/checkpoints/{u}' for u in saved_checkpoints(Path(sys.argv[1])) if u > int(sys.argv[2])))" \
    "$1" "$start"
}
planners="$start_checkpoint"
labels=()
finals=()
for run in "$first_run" "$second_run"; do
  [[ -f "$run/config.yaml" ]] || { echo "stage7_pair_eval.sh: $run/config.yaml not found (give a run's folder)" >&2; exit 2; }
  [[ "$(sed -n 's/^num_seeds: //p' "$run/config.yaml")" == 1 ]] || {
    echo "stage7_pair_eval.sh: $run trains several seeds (num_seeds); evaluate one seed's checkpoints by hand" >&2
    exit 2
  }
  from=$(sed -n "s/^init_from: //p" "$run/config.yaml" | tr -d "'")
  [[ "$(realpath -m "$from")" == "$(realpath -m "$start_checkpoint")" ]] ||
    echo "stage7_pair_eval.sh: note: $run started from ${from:-no checkpoint}, not $start_checkpoint" >&2
  kept=$(after "$run")
  [[ -n "$kept" ]] || { echo "stage7_pair_eval.sh: $run kept no checkpoint after update $start; nothing was evaluated" >&2; exit 2; }
  agent=$(sed -n 's/^agent: //p' "$run/config.yaml")
  planners="$planners,$kept"
  labels+=("agent $agent ($(basename "$run"))")
  finals+=("agent $agent ($(basename "$run"), update ${kept##*/})")
done

python -m holonav_jax.evaluate planners="$planners" scenarios=all episodes="$episodes" out="$eval_scenarios"
python -m holonav_jax.evaluate planners="$planners" scenarios="map:$office" \
  map_goal_distance_min=8 map_goal_distance_max=20 episodes="$episodes" out="$eval_office"
# exit 2 when no metrics row of either run is in stage 7: then stage 7's map kind never applied
python experiments/compare_runs.py "$first_run" "$second_run" --stage 7 || {
  echo "== no update of either run in stage 7: not a pair of stage-7 map kinds (the same training twice?)"
  python experiments/compare_runs.py "$first_run" "$second_run"
}
for folder in "$eval_scenarios" "$eval_office"; do
  python experiments/checkpoint_curve.py "$folder" --runs-dir "$(dirname "$first_run")" --summary \
    --after "$start" --by scenario --run "${labels[0]}" --run "${labels[1]}" --out "$folder/checkpoints.png"
done
for folder in "$eval_scenarios" "$eval_office"; do  # the final checkpoints, episode by episode
  python experiments/paired_eval.py "$folder/episodes.csv" --metric success --pooled \
    --only "$folder/episodes.csv" "${finals[0]}" --only "$folder/episodes.csv" "${finals[1]}"
done
python experiments/per_map.py "$eval_office"
# the pair in one row, as experiments/stage7_pairs_table.py sets several side by side (the second run is
# the mixed one, named exactly)
mixed_name=$(python -c "import re, sys; print(re.escape(sys.argv[1]))" "$(basename "$second_run")")
python experiments/stage7_pairs_table.py --pair "$eval_scenarios" "$eval_office" --mixed "^${mixed_name}\$"
python -m holonav_jax.plots "$first_run" "$second_run" --out "$eval_scenarios/training"
echo "== $eval_scenarios and $eval_office (checkpoints.png in each; training/*.png, the runs' training figures)"
