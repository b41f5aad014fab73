#!/usr/bin/env bash
# The paper's experiment in one folder: train the six agents, draw the training figure, evaluate them
# against the classic planners on every scenario, and write the tables and figures.
#
#   bash experiments/reproduce_paper.sh                      # 30 M steps per agent, 150 episodes
#   OUT=quick TOTAL_STEPS=2000000 EPISODES=20 bash experiments/reproduce_paper.sh
#
# Extra arguments go to every training run (e.g. num_envs=1024). Rerunning skips agents already trained.
set -euo pipefail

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
  out="$out/evaluation"
echo "== $out/figures (training), $out/evaluation (results.md, results.csv, bars_*.png, trajectories_*.png)"
