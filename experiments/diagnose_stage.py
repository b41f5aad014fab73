"""Where and how a trained agent fails in one curriculum stage: outcomes by how far the way round is.

    python experiments/diagnose_stage.py runs/agent1_seed0 --stage 2 [--episodes 256] [--plot out.png]

Rolls the run's policy (mean action, as `evaluate` does) for one episode on each of `--episodes` freshly
generated levels of `--stage` in training mode (a collision ends the episode), up to the training time
limit. Prints, per outcome, the start's straight-line and geodesic distance to the goal, the mean speed,
the share of slow steps and how far the robot moved in its last 10 s; then the outcomes binned by the
detour ratio = geodesic / straight-line distance at the start. The geodesic is the level's 8-connected
cost-to-go for the robot's centre, which is up to 8 % longer than a straight line on an open map, so
ratios below ~1.1 mean nothing stands in the way. `--plot` draws the first timeouts and successes on
their maps.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

SLOW_SPEED = 0.05  # m/s: a step slower than this counts as standing
TAIL_STEPS = 100  # steps (10 s) over which the final displacement is measured


def episode_summary(start_xy, goal_xy, geodesic_at_start, rec, dt: float) -> dict[str, np.ndarray]:
    """Per-episode numbers ([E] arrays) from an `evaluate.Record` of a rollout (axes [T, E])."""
    valid = np.asarray(rec.valid)
    steps = valid.sum(0)
    reached, collided = rec.reached.any(0), rec.collided.any(0)
    e = np.arange(valid.shape[1])
    final = rec.position[np.maximum(steps - 1, 0), e]
    tail = rec.position[np.maximum(steps - 1 - TAIL_STEPS, 0), e]
    poses = np.concatenate([np.asarray(start_xy)[None], rec.position], axis=0)  # the start first
    moved = np.linalg.norm(np.diff(poses, axis=0), axis=-1) * valid
    straight = np.linalg.norm(goal_xy - start_xy, axis=1)
    with np.errstate(invalid="ignore"):
        return {
            "success": reached, "collision": collided & ~reached, "timeout": ~reached & ~collided,
            "straight": straight, "geodesic": geodesic_at_start, "detour": geodesic_at_start / straight,
            "mean_speed": np.where(valid, rec.speed, 0.0).sum(0) / np.maximum(steps, 1),
            "slow_share": np.where(valid, rec.speed < SLOW_SPEED, False).sum(0) / np.maximum(steps, 1),
            "path": moved.sum(0), "final_straight": np.linalg.norm(goal_xy - final, axis=1),
            "tail_displacement": np.linalg.norm(final - tail, axis=1), "seconds": steps * dt,
        }


def detour_table(summary: dict[str, np.ndarray], edges: list[float]) -> list[tuple[str, int, float, float, float]]:
    """(bin label, episodes, success, collision, timeout rates) per detour-ratio bin."""
    bounds = [0.0, *edges, np.inf]
    rows = []
    for lo, hi in zip(bounds[:-1], bounds[1:]):
        m = (summary["detour"] >= lo) & (summary["detour"] < hi)
        if m.any():
            rows.append((f"{lo:.2f}-{hi:.2f}", int(m.sum()), *(float(summary[k][m].mean())
                                                            for k in ("success", "collision", "timeout"))))
    return rows


def _bin_edges(text: str) -> list[float]:
    """`--bins`' edges, increasing; ValueError otherwise."""
    edges = [float(x) for x in text.split(",")]
    if not all(math.isfinite(e) for e in edges) or any(b <= a for a, b in zip(edges, edges[1:])):
        raise ValueError(text)
    return edges


def _bad_argument(args) -> str | None:
    """What is wrong with the command line (None if nothing), naming the flag."""
    from holonav_jax import cli
    from holonav_jax.config import NUM_STAGES

    if not 1 <= args.stage <= NUM_STAGES:
        return f"--stage: must be in 1..{NUM_STAGES}, got {args.stage}"
    if args.episodes < 1:
        return f"--episodes: must be >= 1, got {args.episodes}"
    try:
        _bin_edges(args.bins)
    except ValueError:
        return f"--bins: must be increasing numbers separated by commas, got {args.bins!r}"
    if args.plot:
        if not args.plot.endswith(".png"):
            return f"--plot: must name a .png file, got {args.plot!r}"
        problem = cli.unwritable_folder(Path(args.plot).parent)
        if problem:
            return f"--plot: {problem}"
    return None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", help="a run folder (runs/<name>, or runs/<name>@<seed>)")
    ap.add_argument("--stage", type=int, default=2)
    ap.add_argument("--episodes", type=int, default=256)
    ap.add_argument("--pool-seed", type=int, default=123, help="seed of the generated levels")
    ap.add_argument("--seed", type=int, default=0, help="seed of the crowds")
    ap.add_argument("--bins", default="1.1,1.3,2.0", help="detour-ratio bin edges")
    ap.add_argument("--plot", default="", help="PNG with the first timeouts and successes on their maps")
    args = ap.parse_args(argv)
    problem = _bad_argument(args)  # before minutes of rollouts
    if problem:
        print(f"diagnose_stage: {problem}", file=sys.stderr)
        return 2

    import jax
    import jax.numpy as jnp

    from holonav_jax import evaluate
    from holonav_jax.env import NavEnv

    made = {}

    def env_for(agent):  # the run's training environment (robot, laser, maps, crowd, ...), on `--stage`
        if agent not in made:
            trained = run_cfg.resolved_env()
            cfg = dataclasses.replace(trained, agent=agent, stage=args.stage, pool_size=args.episodes,
                                      pool_seed=args.pool_seed).validate()
            env = NavEnv(cfg)
            made[agent] = env, env.default_params()
        return made[agent][0]

    try:
        evaluate.check_planner(args.run)
        run_cfg = evaluate.run_config(args.run)
        policy = evaluate.load_policy(args.run, env_for)
    except ValueError as err:  # UsageError, or a --stage the run's stage table has not
        print(f"diagnose_stage: {err}", file=sys.stderr)
        return 2
    env, params = made[policy.agent]
    levels = jax.device_get(params.pool.levels)
    keys = jax.random.split(jax.random.PRNGKey(args.seed), args.episodes)
    _, rec = evaluate.rollout_levels(env, params, policy, keys, jnp.arange(args.episodes), env.config.episode_steps,
                                     clearance_reach=env.config.robot.clearance_range)  # (clearance unused here)

    res = env.config.map.resolution
    start, goal = levels.start[:, :2], levels.goal[:, :2]
    rc = np.floor(start[:, ::-1] / res).astype(int)
    geodesic = levels.goal_geodesic[np.arange(args.episodes), rc[:, 0], rc[:, 1]]
    s = episode_summary(start, goal, geodesic, rec, env.config.robot.dt)

    print(f"{policy.name}, stage {args.stage}, {args.episodes} levels, time limit {env.config.episode_steps} steps")
    print("| outcome | episodes | straight m | geodesic m | detour | mean v m/s | slow share | path m | "
          "moved in last 10 s m |")
    print("|---|---|---|---|---|---|---|---|---|")
    for outcome in ("success", "collision", "timeout"):
        m = s[outcome]
        if m.any():
            print(f"| {outcome} | {int(m.sum())} | {s['straight'][m].mean():.2f} | {s['geodesic'][m].mean():.2f} | "
                  f"{np.median(s['detour'][m]):.2f} | {s['mean_speed'][m].mean():.2f} | "
                  f"{s['slow_share'][m].mean():.2f} | "
                  f"{s['path'][m].mean():.1f} | {np.median(s['tail_displacement'][m]):.2f} |")
    print("\n| detour ratio | episodes | success | collision | timeout |\n|---|---|---|---|---|")
    for label, n, *rates in detour_table(s, _bin_edges(args.bins)):
        print(f"| {label} | {n} | " + " | ".join(f"{r:.2f}" for r in rates) + " |")
    print("(detour: median per outcome; the geodesic is up to 8 % longer than the straight line on open ground)")

    if args.plot:
        _plot(args.plot, levels, rec, s, env.config.map.resolution, env.config.stages.size[args.stage - 1])
        print(f"wrote {args.plot}")
    return 0


def _plot(path, levels, rec, s, res, cells, panels=(8, 4)):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    picks = [(i, "timeout") for i in np.flatnonzero(s["timeout"])[:panels[0]]]
    picks += [(i, "success") for i in np.flatnonzero(s["success"])[:panels[1]]]
    cols = 4
    rows = max(1, -(-len(picks) // cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 4 * rows), squeeze=False)
    side = cells * res
    for ax in axes.flat:
        ax.set_axis_off()
    for ax, (i, outcome) in zip(axes.flat, picks):
        ax.set_axis_on()
        ax.imshow(levels.occupied[i][:cells, :cells], origin="lower", extent=(0, side, 0, side), cmap="gray_r")
        p = rec.position[rec.valid[:, i], i]
        ax.plot(p[:, 0], p[:, 1], "-", color="tab:blue", lw=1)
        ax.plot(*levels.start[i, :2], "o", color="tab:green")
        ax.plot(*levels.goal[i, :2], "*", color="tab:red", ms=12)
        ax.set_title(f"level {i}: {outcome}, detour {s['detour'][i]:.2f}", fontsize=9)
    fig.suptitle("start (green), goal (red), trajectory (blue)")
    fig.tight_layout()
    fig.savefig(path, dpi=80)


if __name__ == "__main__":
    sys.exit(main())
