#!/usr/bin/env bash
# One paired comparison of the last stage's map kind (README, "The last stage's maps and the office
# floor"): a trained run's latest checkpoint goes on to TOTAL_STEPS twice, once with the default stage
# table (outdoor stage 7, a resumed copy of the run) and once with stage 7 on mixed maps (init_from), the
# two trainings side by side; then both are evaluated on the same episodes of the five scenarios and of
# the 40 x 30 m office floor, and the script prints where the two runs part and the paired test.
#
#   bash experiments/stage7_map_kind_pair.sh runs/a1_s1_v19            # 16 M steps, 150 episodes
#   TOTAL_STEPS=12000000 EPISODES=50 DOCS=out bash experiments/stage7_map_kind_pair.sh runs/a6_s2_v19
#
# Writes runs/<run>_16M and runs/<run>_s7mixed with their .log files (the suffix follows TOTAL_STEPS, a
# whole number of millions), and
# $DOCS/eval_<M>M_stage7_map_kind_agent<K>_seed<S> and $DOCS/eval_office_40m_agent<K>_<M>M_stage7_map_kind_seed<S>
# (DOCS defaults to docs; the two runs' training figures go to the first one's training/). Refuses to
# start if any of them exists (nothing is overwritten); a stopped training is continued by hand with
# resume=runs/<name>. Extra arguments go to both trainings.
set -euo pipefail

source_run=${1:?usage: stage7_map_kind_pair.sh runs/<trained run> [train key=value ...]}
shift
source_run=${source_run%/}
steps=${TOTAL_STEPS:-16000000}
episodes=${EPISODES:-150}
docs=${DOCS:-docs}
office=${OFFICE_MAP:-maps/office.yaml}
mixed_kinds="[0,2,0,1,0,1,2]"   # the default table's map kinds with stage 7 mixed (2) instead of outdoor (0)

config="$source_run/config.yaml"
[[ -f "$config" ]] || { echo "stage7_map_kind_pair.sh: $config not found (give a trained run's folder)" >&2; exit 2; }
agent=$(sed -n 's/^agent: //p' "$config")
seed=$(sed -n 's/^seed: //p' "$config")
millions=$((steps / 1000000))
default_run="${source_run}_${millions}M"
mixed_run="${source_run}_s7mixed"
[[ $millions -ge 1 && $((steps % 1000000)) -eq 0 ]] || {
  echo "stage7_map_kind_pair.sh: TOTAL_STEPS=$steps must be a whole number of millions (it names the outputs)" >&2
  exit 2
}
eval_scenarios="$docs/eval_${millions}M_stage7_map_kind_agent${agent}_seed${seed}"
eval_office="$docs/eval_office_40m_agent${agent}_${millions}M_stage7_map_kind_seed${seed}"
for path in "$default_run" "$mixed_run" "$default_run.log" "$mixed_run.log" "$eval_scenarios" "$eval_office"; do
  [[ ! -e "$path" ]] || { echo "stage7_map_kind_pair.sh: $path exists; nothing was started" >&2; exit 2; }
done
python -c "import jax, holonav_jax" 2>/dev/null || {
  echo "stage7_map_kind_pair.sh: python cannot import jax and holonav_jax (activate the project's virtualenv:" \
    ". .venv/bin/activate); nothing was started" >&2
  exit 2
}
[[ -f "$office" ]] || python experiments/office_map.py "$office"

echo "== $source_run (agent $agent, seed $seed) -> $default_run (default table), $mixed_run (stage 7 mixed)"
cp -r "$source_run" "$default_run"
python -m holonav_jax.train resume="$default_run" total_steps="$steps" "$@" > "$default_run.log" 2>&1 &
default_pid=$!
python -m holonav_jax.train init_from="$source_run" name="$(basename "$mixed_run")" \
  runs_dir="$(dirname "$mixed_run")" total_steps="$steps" "env.stages.map_kind=$mixed_kinds" "$@" \
  > "$mixed_run.log" 2>&1 &
mixed_pid=$!
status=0
wait $default_pid || { status=$?; echo "== the default-table run failed, see $default_run.log" >&2; }
wait $mixed_pid || { status=$?; echo "== the mixed run failed, see $mixed_run.log" >&2; }
[[ $status -eq 0 ]] || exit $status

python -m holonav_jax.evaluate planners="$default_run,$mixed_run" scenarios=all episodes="$episodes" \
  out="$eval_scenarios"
python -m holonav_jax.evaluate planners="$default_run,$mixed_run" scenarios="map:$office" \
  map_goal_distance_min=8 map_goal_distance_max=20 episodes="$episodes" out="$eval_office"
# exit 2 when no metrics row of either run is in stage 7: then stage 7's map kind never applied
python experiments/compare_runs.py "$default_run" "$mixed_run" --stage 7 || {
  echo "== no update of either run in stage 7 within $steps steps: not a pair (the same training twice?)"
  python experiments/compare_runs.py "$default_run" "$mixed_run"
}
python experiments/paired_eval.py "$eval_scenarios/episodes.csv" --metric success --pooled
python experiments/paired_eval.py "$eval_office/episodes.csv" --metric success
python experiments/per_map.py "$eval_office"
python -m holonav_jax.plots "$default_run" "$mixed_run" --out "$eval_scenarios/training"
echo "== $eval_scenarios (with training/*.png, the two runs' training figures), $eval_office"
