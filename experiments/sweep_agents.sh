#!/usr/bin/env bash
# Train the paper's six agents one after another; every argument is passed through to the trainer.
#
#   bash experiments/sweep_agents.sh total_steps=30000000 seed=0
#   AGENTS="1 2" bash experiments/sweep_agents.sh total_steps=2000000
#
# Each agent gets its own run folder runs/agent<N>_seed<S> (or name=<prefix> -> <prefix>_agent<N>_seed<S>).
# A failing agent stops the sweep (set -e). Rerunning continues where it stopped: an agent whose run
# folder exists is resumed (resume=runs/<name>, with total_steps= and progress= if given; its other
# settings stay the run's own), which for a finished run returns at once.
set -euo pipefail

agents=${AGENTS:-"1 2 3 4 5 6"}
runs_dir=runs
seed=0
prefix=""
pass=()
resume_pass=()  # the settings a resume may change
for arg in "$@"; do
  case "$arg" in
    agent=*) echo "sweep_agents.sh: do not pass agent= (set AGENTS=\"1 2 ...\" instead)" >&2; exit 2 ;;
    resume=*|init_from=*) echo "sweep_agents.sh: do not pass ${arg%%=*}= (the sweep resumes its own runs)" >&2; exit 2 ;;
    runs_dir=*) runs_dir=${arg#runs_dir=}; pass+=("$arg") ;;
    seed=*) seed=${arg#seed=}; pass+=("$arg") ;;
    name=*) prefix=${arg#name=} ;;
    total_steps=*|progress=*) pass+=("$arg"); resume_pass+=("$arg") ;;
    *) pass+=("$arg") ;;
  esac
done

for agent in $agents; do
  name=${prefix:+${prefix}_}agent${agent}_seed${seed}
  if [[ -d "$runs_dir/$name" ]]; then
    echo "== agent $agent: $runs_dir/$name exists; resuming it (a finished run returns at once)"
    python -m holonav_jax.train resume="$runs_dir/$name" "${resume_pass[@]}"
    continue
  fi
  echo "== agent $agent -> $runs_dir/$name"
  python -m holonav_jax.train agent="$agent" name="$name" "${pass[@]}"
done
echo "== done; plot with: python -m holonav_jax.plots $runs_dir/*agent*_seed${seed} --out $runs_dir/figures"
