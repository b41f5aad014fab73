"""What building the levels of a ROS-map scenario costs, by the size of the square it runs in: time and
the process's peak memory (what set `scenarios.MAX_MAP_CELLS`).

    python experiments/bench_map_pool.py 200 400 600     # one fresh process per size

Each size runs in its own subprocess (peak memory is per process): an office floor
(`office_map.office_floor`) filling the square, the evaluation's 4 levels on it (`NavEnv.params_on_map`
as `scenarios.build_params` calls it, start-goal distances 8-20 m, sizes beyond the evaluation's limit
allowed), timed with its compile. Prints one line per size.
"""

from __future__ import annotations

import argparse
import platform
import resource
import subprocess
import sys
import time


def one(cells: int) -> None:
    import jax

    from experiments import office_map
    from holonav_jax import env as env_lib
    from holonav_jax import scenarios

    res = scenarios.eval_env_config(2, 10).map.resolution
    grid = office_map.office_floor(cells * res, cells * res, res)
    # What `scenarios.build_params` does for a map scenario, without its size limit (to measure beyond it).
    scenario = scenarios.Scenario("office", "office floor", dynamic=5, known_static=0, unknown_static=0,
                                  goal_distance_min=8.0, goal_distance_max=20.0, num_maps=scenarios.MAX_MAPS)
    env = env_lib.NavEnv(scenarios.eval_env_config(2, 10, map_size=cells))
    t = time.perf_counter()
    jax.block_until_ready(env.params_on_map(grid, key=jax.random.PRNGKey(0), stage=1,
                                            stages=scenario.stage_table()))
    seconds = time.perf_counter() - t
    peak_gb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20  # kB on Linux
    print(f"{cells} cells ({cells * res:g} m): levels built in {seconds:.1f} s (with compile), "
          f"peak memory {peak_gb:.2f} GB", flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("cells", type=int, nargs="+", help="square sides in cells (multiples of 100)")
    ap.add_argument("--one", action="store_true", help=argparse.SUPPRESS)  # the per-size subprocess
    args = ap.parse_args(argv)
    if args.one:
        one(args.cells[0])
        return 0
    print(f"# {platform.processor() or platform.machine()}, python {platform.python_version()}")
    for cells in args.cells:
        subprocess.run([sys.executable, "-m", "experiments.bench_map_pool", "--one", str(cells)], check=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
