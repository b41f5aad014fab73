"""The paper's reward (Eq. 1-8), each term returned separately so training can log it.

Issue "arena" covers goal, collision, goal approach, safe distance and the (undefined in the paper)
time cost r_tc, which we make a configurable per-step cost defaulting to 0. The planner and smoothness
terms arrive with the holistic stack.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from holonav_jax.config import RewardConfig


class RewardParams(NamedTuple):
    """Reward weights (part of `EnvParams`; changing them does not recompile)."""

    goal: jax.Array
    collision: jax.Array
    approach_closer: jax.Array
    approach_farther: jax.Array
    safe_distance: jax.Array  # m from the robot centre
    safe_distance_penalty: jax.Array
    time_cost: jax.Array

    @classmethod
    def from_config(cls, cfg: RewardConfig) -> "RewardParams":
        return cls(**{name: jnp.float32(getattr(cfg, name)) for name in cls._fields})


TERMS = ("goal", "collision", "approach", "safe_distance", "time")


def reward_terms(w: RewardParams, prev_goal_distance: jax.Array, goal_distance: jax.Array, success: jax.Array,
                 collision: jax.Array, nearest_obstacle: jax.Array) -> dict[str, jax.Array]:
    """Every reward term of one step (f32 scalars; their sum is the reward).

    Args:
      prev_goal_distance, goal_distance: metres to the goal before and after the step.
      success, collision: outcome of the step.
      nearest_obstacle: metres from the robot centre to the nearest static or dynamic obstacle.
    """
    progress = prev_goal_distance - goal_distance  # > 0 when the robot got closer
    factor = jnp.where(progress > 0, w.approach_closer, w.approach_farther)
    return {
        "goal": jnp.where(success, w.goal, 0.0),
        "collision": jnp.where(collision, w.collision, 0.0),
        "approach": factor * progress,
        "safe_distance": jnp.where(nearest_obstacle < w.safe_distance, w.safe_distance_penalty, 0.0),
        "time": -w.time_cost,
    }
