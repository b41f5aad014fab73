"""The paper's reward (Eq. 1-8), each term returned separately so training can log it.

Goal, collision, goal approach, safe distance, following and approaching the global plan, abrupt angular
change, and the time cost r_tc, which the paper names but never defines: here a configurable per-step
cost, default 0 (an assumption). Optionally (arena-rosnav's gating, default off) the plan and smoothness
terms count only while the nearest obstacle is farther than safe distance + a margin.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from holonav_jax.config import RewardConfig


class RewardParams(NamedTuple):
    """Reward weights (part of `EnvParams`; changing them does not recompile).

    The environment measures clearance exactly only up to `robot.clearance_range` (static), which config
    validation checks the safe distance (and, with gating, the gate) against; values set here directly
    must stay within it too.
    """

    goal: jax.Array
    collision: jax.Array
    approach_closer: jax.Array
    approach_farther: jax.Array
    safe_distance: jax.Array  # m from the robot centre
    safe_distance_penalty: jax.Array
    time_cost: jax.Array
    follow_plan: jax.Array
    follow_plan_distance: jax.Array  # m
    follow_plan_heading: jax.Array  # bool
    follow_plan_heading_points: jax.Array  # int32
    approach_plan: jax.Array
    approach_geodesic: jax.Array  # bool: the env measures the goal distance along the plan field
    abrupt_turn: jax.Array
    gate_near_obstacles: jax.Array  # bool
    gate_margin: jax.Array  # m

    @classmethod
    def from_config(cls, cfg: RewardConfig) -> "RewardParams":
        dtypes = {"gate_near_obstacles": bool, "follow_plan_heading": bool, "follow_plan_heading_points": jnp.int32,
                  "approach_geodesic": bool}
        return cls(**{name: jnp.asarray(getattr(cfg, name), dtypes.get(name, jnp.float32)) for name in cls._fields})


TERMS = ("goal", "collision", "approach", "safe_distance", "follow_plan", "approach_plan", "abrupt_turn", "time")


def reward_terms(w: RewardParams, prev_goal_distance: jax.Array, goal_distance: jax.Array, success: jax.Array,
                 collision: jax.Array, nearest_obstacle: jax.Array, prev_plan_distance: jax.Array,
                 plan_distance: jax.Array, velocity: jax.Array, prev_omega: jax.Array,
                 plan_alignment: jax.Array) -> dict[str, jax.Array]:
    """Every reward term of one step (f32 scalars; their sum is the reward).

    Args:
      prev_goal_distance, goal_distance: metres to the goal before and after the step (in a straight
        line, or along the known map with `approach_geodesic`; the env measures them).
      success, collision: outcome of the step.
      nearest_obstacle: metres from the robot centre to the nearest static or dynamic obstacle.
      prev_plan_distance, plan_distance: metres to the nearest global-plan point before and after.
      velocity: (v, omega) executed in this step; prev_omega: omega of the step before.
      plan_alignment: cosine between the heading and the plan's direction at the closest plan point
        (used by the follow-plan term when `follow_plan_heading` is on).
    """
    progress = prev_goal_distance - goal_distance  # > 0 when the robot got closer
    factor = jnp.where(progress > 0, w.approach_closer, w.approach_farther)
    towards_plan = prev_plan_distance - plan_distance
    gate = ~w.gate_near_obstacles | (nearest_obstacle > w.safe_distance + w.gate_margin)
    return {
        "goal": jnp.where(success, w.goal, 0.0),
        "collision": jnp.where(collision, w.collision, 0.0),
        "approach": factor * progress,
        "safe_distance": jnp.where(nearest_obstacle < w.safe_distance, w.safe_distance_penalty, 0.0),
        # (arena-rosnav gates its distance-to-plan and smoothness terms, not the follow-plan one)
        "follow_plan": jnp.where(plan_distance < w.follow_plan_distance,
                                 w.follow_plan * velocity[0] * jnp.where(w.follow_plan_heading, plan_alignment, 1.0),
                                 0.0),
        "approach_plan": jnp.where(gate & (towards_plan > 0), w.approach_plan * towards_plan, 0.0),
        "abrupt_turn": jnp.where(gate, -w.abrupt_turn * jnp.abs(velocity[1] - prev_omega) ** 4, 0.0),
        "time": -w.time_cost,
    }
