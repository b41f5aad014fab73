"""What the evaluation's exact clearance costs: one planner's rollout of a scenario with the step's own
clearance (`clearance_reach` = robot.clearance_range, 0.4 m: nothing re-measured) and with the default
reach (5 m), alternately, after each has compiled.

    python experiments/bench_eval_clearance.py runs/agent1_seed0 --scenario obs20 --episodes 150
    python experiments/bench_eval_clearance.py dwa --episodes 30

Prints the best and median of `--repeats` timed rollouts per reach (this VM's timings are noisy, and the
one that runs second has often been faster) and checks that episodes whose minimum clearance is below
0.4 m read the same with both.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time

import jax
import numpy as np

from holonav_jax import evaluate, scenarios


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("planner", help="a run folder or dwa, dwa_ros, mppi, teb")
    ap.add_argument("--scenario", default="obs20")
    ap.add_argument("--episodes", type=int, default=150)
    ap.add_argument("--max-steps", type=int, default=600)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    settings = evaluate.run_settings(args.planner)  # a run drives its own robot, laser and plan

    def env_for(agent):
        return evaluate.env_for(agent, args.max_steps, settings=settings)

    policy = evaluate.load_policy(args.planner, env_for)
    env = env_for(policy.agent)
    scenario = scenarios.resolve(args.scenario)[0]
    params = scenarios.build_params(env, scenario)
    reaches = (env.config.robot.clearance_range, evaluate.CLEARANCE_REACH)
    times: dict[float, list[float]] = {r: [] for r in reaches}
    minimum: dict[float, np.ndarray] = {}
    for reach in reaches:  # compile both first
        _, rec = evaluate.run_episodes(env, params, policy, scenario, args.episodes, args.max_steps, reach)
        minimum[reach] = np.where(rec.valid, rec.clearance, np.inf).min(axis=0)
    for _ in range(args.repeats):
        for reach in reaches:
            start = time.perf_counter()
            evaluate.run_episodes(env, params, policy, scenario, args.episodes, args.max_steps, reach)
            times[reach].append(time.perf_counter() - start)
    print(f"# bench_eval_clearance: jax {jax.__version__} on {jax.default_backend()} ({platform.machine()}); "
          f"{policy.name}, {args.scenario}, {args.episodes} episodes x {args.max_steps} steps")
    print("| clearance_reach (m) | rollout s (best) | median | episodes whose minimum reads 0.4 m |")
    print("|---|---|---|---|")
    for reach in reaches:
        capped = np.mean(np.abs(minimum[reach] - 0.4) < 1e-6)
        print(f"| {reach:g} | {min(times[reach]):.2f} | {statistics.median(times[reach]):.2f} | {capped:.2f} |")
    near = minimum[reaches[0]] < 0.4 - 1e-6
    same = np.array_equal(minimum[reaches[0]][near], minimum[reaches[1]][near])
    print(f"episodes with a minimum below 0.4 m: {int(near.sum())}, the same with both reaches: {same}")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
