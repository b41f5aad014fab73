"""Evaluate planners with another unicycle straight-line threshold, to measure what the step's fix did.

    python experiments/eval_straight_threshold.py 1e-7 planners=runs/a1_s2_v19 scenarios=all \
        episodes=150 out=figures/eval_old_step

The first argument replaces `holonav_jax.robot.STRAIGHT_TURN_RAD` (rad of turn per step below which
`robot.integrate` moves along the chord instead of the arc formula; 1e-3 in the code). `1e-7` with the
default 0.1 s step is the step before the fix of 2026-12-17: the arc formula down to |omega| = 1e-6
rad/s, where its differences of sines cancel in float32 (about 1 mm wrong at 1e-5 rad/s and 0.3 m/s).
The rest of the arguments are `python -m holonav_jax.evaluate`'s keys, unchanged; the episodes are the
same as that command's, so the two `episodes.csv` files compare episode by episode.

The threshold is read when the step is traced, so setting it before the evaluator compiles anything
changes every rollout it runs (agents and MPPI's model alike) and nothing else; it is put back after.
The output folder's `eval_config.yaml` records it (`straight_turn_rad`), so `experiments/merge_eval.py`
will not merge the results with those of the fixed step.
"""

from __future__ import annotations

import sys

from holonav_jax import evaluate, robot


def main(argv: list[str]) -> int:
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__.strip())
        return 0 if argv else 2
    try:
        threshold = float(argv[0])
    except ValueError:
        print(f"error: the first argument is the straight-line threshold in rad per step, got {argv[0]!r}",
              file=sys.stderr)
        return 2
    if not threshold > 0:
        print(f"error: the straight-line threshold must be > 0 rad per step, got {threshold}", file=sys.stderr)
        return 2
    default, robot.STRAIGHT_TURN_RAD = robot.STRAIGHT_TURN_RAD, threshold
    try:
        return evaluate.main(argv[1:])
    finally:  # for callers in the same process (the tests)
        robot.STRAIGHT_TURN_RAD = default


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
