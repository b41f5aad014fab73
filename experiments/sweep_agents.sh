#!/usr/bin/env bash
# Train the paper's six agents one after another; every argument is passed through to the trainer.
#
#   bash experiments/sweep_agents.sh total_steps=30000000 seed=0
#   AGENTS="1 2" bash experiments/sweep_agents.sh total_steps=2000000
#
# Each agent gets its own run folder runs/agent<N>_seed<S> (or name=<prefix> -> <prefix>_agent<N>_seed<S>).
# A failing agent stops the sweep (set -e); rerunning skips agents whose run folder exists, so an
# interrupted sweep continues where it stopped (resume those with resume=runs/<name> by hand).
set -euo pipefail

agents=${AGENTS:-"1 2 3 4 5 6"}
runs_dir=runs
seed=0
prefix=""
pass=()
for arg in "$@"; do
  case "$arg" in
    agent=*) echo "sweep_agents.sh: do not pass agent= (set AGENTS=\"1 2 ...\" instead)" >&2; exit 2 ;;
    runs_dir=*) runs_dir=${arg#runs_dir=}; pass+=("$arg") ;;
    seed=*) seed=${arg#seed=}; pass+=("$arg") ;;
    name=*) prefix=${arg#name=} ;;
    *) pass+=("$arg") ;;
  esac
done

for agent in $agents; do
  name=${prefix:+${prefix}_}agent${agent}_seed${seed}
  if [[ -d "$runs_dir/$name" ]]; then
    echo "== agent $agent: $runs_dir/$name exists, skipped"
    continue
  fi
  echo "== agent $agent -> $runs_dir/$name"
  python -m holonav_jax.train agent="$agent" name="$name" "${pass[@]}"
done
echo "== done; plot with: python -m holonav_jax.plots $runs_dir/*agent*_seed${seed} --out $runs_dir/figures"
