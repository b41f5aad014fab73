#!/usr/bin/env bash
# One paired comparison of the last stage's map kind (README, "The last stage's maps and the office
# floor"): a trained run's latest checkpoint (or the one named) goes on to TOTAL_STEPS twice, once with the default stage
# table (outdoor stage 7) and once with stage 7 on mixed maps, both started from it by init_from, the
# two trainings side by side, each keeping a checkpoint every CHECKPOINT_EVERY chunks (4: ~1 M steps);
# then the start and every kept checkpoint of both runs are evaluated on the same episodes of the five
# scenarios and of the 40 x 30 m office floor, and the script prints where the two runs part, each
# run's success per checkpoint and its spread (one checkpoint's figure on the office floor can be far
# from the run's level: docs/results_training.md), the paired test of the two final checkpoints, and
# the pair in one row (experiments/stage7_pairs_table.py sets several pairs side by side).
#
#   bash experiments/stage7_map_kind_pair.sh runs/a1_s1_v19            # 16 M steps, 150 episodes
#   TOTAL_STEPS=12000000 EPISODES=50 DOCS=out bash experiments/stage7_map_kind_pair.sh runs/a6_s2_v19
#   bash experiments/stage7_map_kind_pair.sh runs/a6_s0_8M/checkpoints/240 init_stage=7   # that checkpoint
#   bash experiments/stage7_map_kind_pair.sh runs/a1_s0_8M init_stage=7   # a run in stage 6: stage 7 at once
#   TAG=r1 bash experiments/stage7_map_kind_pair.sh runs/a1_s0_8M init_stage=7 init_stream=1   # a second training
#
# Writes runs/<run>_16M and runs/<run>_s7mixed with their .log files (the suffix follows TOTAL_STEPS, a
# whole number of millions), and
# $DOCS/eval_<M>M_stage7_map_kind_agent<K>_seed<S> and $DOCS/eval_office_40m_agent<K>_<M>M_stage7_map_kind_seed<S>
# (with TAG=x set, each of these names takes _x, before .log for the logs: a second pair from the same
# run, trained with init_stream=N so that it is another training and not a repeat, gets its own folders)
# (DOCS defaults to docs; the two runs' training figures go to the first one's training/, the success
# per checkpoint to checkpoints.png in each). Refuses to start if any of them exists (nothing is
# overwritten); a stopped training is continued by hand with resume=runs/<name>. Extra arguments go to
# both trainings (init_stage=7 moves a run that stays in stage 6 on to stage 7 at its start, and
# restarts one already in stage 7 within it, the mixed run then on mixed levels from its first update;
# until 2026-12-21, curriculum.advance_success=0.4 did the first at the next curriculum decision).
# Until 2026-12-21 the default-table run was a resumed copy of the source (its 3 latest checkpoints
# kept) and only the final checkpoints were evaluated.
set -euo pipefail

source_run=${1:?usage: stage7_map_kind_pair.sh runs/<trained run>[/checkpoints/<update>] [train key=value ...]}
shift
while [[ "$source_run" == */ ]]; do source_run=${source_run%/}; done
start=""
if [[ ! -f "$source_run/config.yaml" && "$(basename "$(dirname "$source_run")")" == checkpoints ]]; then
  start=$(basename "$source_run")  # a checkpoint of the run, not its latest
  source_run=$(dirname "$(dirname "$source_run")")
  [[ "$start" =~ ^[0-9]+$ ]] || {
    echo "stage7_map_kind_pair.sh: $source_run/checkpoints/$start is not a checkpoint (checkpoints/<update>)" >&2
    exit 2
  }
  start=$((10#$start))  # 0240 is checkpoint 240
fi
[[ "$(basename "$source_run")" != . ]] || {
  echo "stage7_map_kind_pair.sh: name the run by its folder (runs/<name>), not ., so that the pair's runs get names" >&2
  exit 2
}
steps=${TOTAL_STEPS:-16000000}
episodes=${EPISODES:-150}
docs=${DOCS:-docs}
office=${OFFICE_MAP:-maps/office.yaml}
checkpoint_every=${CHECKPOINT_EVERY:-4}
keep_checkpoints=${KEEP_CHECKPOINTS:-20}
tag=${TAG:+_$TAG}
[[ "$tag" =~ ^[A-Za-z0-9_]*$ ]] || {
  echo "stage7_map_kind_pair.sh: TAG=$TAG must be letters, digits and _ only (it ends the outputs' names)" >&2
  exit 2
}
mixed_kinds="[0,2,0,1,0,1,2]"   # the default table's map kinds with stage 7 mixed (2) instead of outdoor (0)

config="$source_run/config.yaml"
[[ -f "$config" ]] || {
  echo "stage7_map_kind_pair.sh: $config not found (give a trained run's folder, or one of its checkpoints)" >&2
  exit 2
}
agent=$(sed -n 's/^agent: //p' "$config")
seed=$(sed -n 's/^seed: //p' "$config")
[[ "$(sed -n 's/^num_seeds: //p' "$config")" == 1 ]] || {
  echo "stage7_map_kind_pair.sh: $source_run trains several seeds (num_seeds); pair one seed's run" >&2
  exit 2
}
millions=$((steps / 1000000))
default_run="${source_run}_${millions}M$tag"
mixed_run="${source_run}_s7mixed$tag"
[[ $millions -ge 1 && $((steps % 1000000)) -eq 0 ]] || {
  echo "stage7_map_kind_pair.sh: TOTAL_STEPS=$steps must be a whole number of millions (it names the outputs)" >&2
  exit 2
}
eval_scenarios="$docs/eval_${millions}M_stage7_map_kind_agent${agent}_seed${seed}$tag"
eval_office="$docs/eval_office_40m_agent${agent}_${millions}M_stage7_map_kind_seed${seed}$tag"
for path in "$default_run" "$mixed_run" "$default_run.log" "$mixed_run.log" "$eval_scenarios" "$eval_office"; do
  [[ ! -e "$path" ]] || { echo "stage7_map_kind_pair.sh: $path exists; nothing was started" >&2; exit 2; }
done
python -c "import jax, holonav_jax" 2>/dev/null || {
  echo "stage7_map_kind_pair.sh: python cannot import jax and holonav_jax (activate the project's virtualenv:" \
    ". .venv/bin/activate); nothing was started" >&2
  exit 2
}
saved=$(python -c "import sys; from pathlib import Path; from holonav_jax.run_folder import saved_checkpoints
print(*saved_checkpoints(Path(sys.argv[1])))" "$source_run")
[[ -n "$saved" ]] || { echo "stage7_map_kind_pair.sh: $source_run has no checkpoint; nothing was started" >&2; exit 2; }
if [[ -z "$start" ]]; then
  start=${saved##* }
elif [[ " $saved " != *" $start "* ]]; then
  echo "stage7_map_kind_pair.sh: $source_run has no complete checkpoint $start (it keeps: $saved); nothing was started" >&2
  exit 2
fi

[[ -f "$office" ]] || python experiments/office_map.py "$office"

if [[ -n "$tag" && " $* " != *" init_stream="* ]]; then
  echo "stage7_map_kind_pair.sh: note: TAG=$TAG without init_stream=N: unless other settings differ, the two" \
    "trainings repeat an untagged pair's from this checkpoint bit for bit" >&2
fi
echo "== $source_run (agent $agent, seed $seed, update $start) -> $default_run (default table), $mixed_run (stage 7 mixed)"
python -m holonav_jax.train init_from="$source_run/checkpoints/$start" name="$(basename "$default_run")" \
  runs_dir="$(dirname "$default_run")" total_steps="$steps" checkpoint_every="$checkpoint_every" \
  keep_checkpoints="$keep_checkpoints" "$@" > "$default_run.log" 2>&1 &
default_pid=$!
python -m holonav_jax.train init_from="$source_run/checkpoints/$start" name="$(basename "$mixed_run")" \
  runs_dir="$(dirname "$mixed_run")" total_steps="$steps" checkpoint_every="$checkpoint_every" \
  keep_checkpoints="$keep_checkpoints" "env.stages.map_kind=$mixed_kinds" "$@" > "$mixed_run.log" 2>&1 &
mixed_pid=$!
status=0
wait $default_pid || { status=$?; echo "== the default-table run failed, see $default_run.log" >&2; }
wait $mixed_pid || { status=$?; echo "== the mixed run failed, see $mixed_run.log" >&2; }
[[ $status -eq 0 ]] || exit $status

EPISODES="$episodes" OFFICE_MAP="$office" bash "$(dirname "$0")/stage7_pair_eval.sh" \
  "$source_run/checkpoints/$start" "$default_run" "$mixed_run" "$eval_scenarios" "$eval_office"
