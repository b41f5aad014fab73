#!/usr/bin/env bash
# The paper's experiment in one folder: train the six agents, draw the training figure, evaluate them
# against the classic planners on every scenario, and write the tables and figures.
#
#   bash experiments/reproduce_paper.sh                      # 30 M steps per agent, 150 episodes
#   OUT=quick TOTAL_STEPS=2000000 EPISODES=20 bash experiments/reproduce_paper.sh
#
# Extra arguments go to every training run (e.g. num_envs=1024); the seed and the folder are SEED= and
# OUT=, not seed=, name= or runs_dir=. Rerunning continues where it stopped: finished agents return at
# once, an interrupted one is resumed (experiments/sweep_agents.sh), then the figures and the evaluation
# are made again (the evaluation into $OUT/evaluation, replacing an earlier one there).
set -euo pipefail

for arg in "$@"; do
  case "$arg" in
    seed=*|name=*|runs_dir=*)
      echo "reproduce_paper.sh: do not pass ${arg%%=*}= (the plots and the evaluation look for" \
        "\$OUT/runs/agent<N>_seed\$SEED: set SEED= or OUT= instead)" >&2
      exit 2 ;;
  esac
done

out=${OUT:-paper}
steps=${TOTAL_STEPS:-30000000}
episodes=${EPISODES:-150}
seed=${SEED:-0}
mkdir -p "$out"

AGENTS=${AGENTS:-"1 2 3 4 5 6"} bash "$(dirname "$0")/sweep_agents.sh" total_steps="$steps" seed="$seed" \
  runs_dir="$out/runs" "$@"
python -m holonav_jax.plots "$out"/runs/agent*_seed"$seed" --out "$out/figures"
planners=$(ls -d "$out"/runs/agent*_seed"$seed" | paste -sd, -)
python -m holonav_jax.evaluate planners="$planners,dwa,mppi,teb" scenarios=all episodes="$episodes" \
  out="$out/evaluation" overwrite=true
echo "== $out/figures (training), $out/evaluation (results.md, results.csv, bars_*.png, trajectories_*.png)"
