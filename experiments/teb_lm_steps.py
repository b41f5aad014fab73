"""How many of the TEB-like planner's Levenberg-Marquardt iterations accept a step, in evaluation episodes.

    python experiments/teb_lm_steps.py --scenario obs5 --episodes 6 --max-steps 200

Rolls the scenario's first episodes out (the evaluation's episodes, `holonav_jax.evaluate`) once per
preset of `holonav_jax.baselines.teb.PRESETS` and records every optimisation of every candidate band at
every control step (`max_steps` per episode, steps after an episode's end included): the iterations
that lowered the cost (of `TEBConfig.iterations`), the damped steps tried, and the cost after the
iterations over the cost before. Prints one markdown table. `single_trial` counts a rejected step as an
iteration (the optimiser before 2026-12-21); `g2o` retries within the iteration as TEB's solver does.
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
import numpy as np

from holonav_jax import evaluate, scenarios
from holonav_jax.baselines import teb


def record_optimisations(preset: str, scenario_name: str, episodes: int, max_steps: int) -> dict[str, np.ndarray]:
    """Per optimisation: accepted iterations, trials, and the final / initial cost, for one preset."""
    cfg = teb.PRESETS[preset]
    records: list[tuple[np.ndarray, ...]] = []
    original = teb.optimise

    def recording(z, residuals_of, cfg):
        out = original(z, residuals_of, cfg)
        before = jnp.sum(residuals_of(z) ** 2)
        jax.debug.callback(lambda *a: records.append(tuple(np.ravel(np.asarray(x)) for x in a)),
                           out.accepted, out.trials, out.cost, before)
        return out

    teb.optimise = recording  # `teb.make`'s act looks it up when it is traced
    try:
        env = evaluate.env_for(2, max_steps)
        scenario = scenarios.SCENARIOS[scenario_name]
        policy = evaluate.Policy(preset, 2, *teb.make(env, cfg))
        evaluate.run_episodes(env, scenarios.build_params(env, scenario), policy, scenario, episodes, max_steps)
    finally:
        teb.optimise = original
    accepted, trials, after, before = (np.concatenate(column) for column in zip(*records))
    return {"accepted": accepted, "trials": trials, "cost_ratio": after / np.maximum(before, 1e-9)}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenario", default="obs5", choices=sorted(scenarios.SCENARIOS))
    parser.add_argument("--episodes", type=int, default=6)
    parser.add_argument("--max-steps", type=int, default=200)
    args = parser.parse_args(argv)
    if args.episodes < 1 or args.max_steps < 1:
        parser.error("--episodes and --max-steps must be >= 1")
    print(f"{args.scenario}, {args.episodes} episodes x {args.max_steps} steps\n")
    print("| preset | optimisations | iterations | max trials | accepted iterations (mean) | trials (mean) "
          "| cost after / before (median) |")
    print("|---|---|---|---|---|---|---|")
    for preset, cfg in teb.PRESETS.items():
        r = record_optimisations(preset, args.scenario, args.episodes, args.max_steps)
        print(f"| {preset} | {r['accepted'].size:,} | {cfg.iterations} | {cfg.max_trials} "
              f"| {r['accepted'].mean():.2f} | {r['trials'].mean():.2f} | {np.median(r['cost_ratio']):.4f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
