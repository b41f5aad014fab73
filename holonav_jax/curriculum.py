"""The curriculum as a jitted stage switch (paper: 7 stages, next stage at >= 80 % success).

The stage is part of the training state (`EnvParams.stage`). Each decision takes a fair sample: from
every one of the N environments, its first k = ceil(`min_episodes` / N) episodes that *started* after
the last decision (the rollout counts them, `ppo.rollout`). Once all N x k have finished, their success
rate decides: >= `advance_success` moves to the next stage, <= `step_back_success` (when `step_back` is
on) to the previous one, and the sample restarts either way. A switch rebuilds the whole level pool for
the new stage (the trainer also restarts every episode, since their levels are gone).

Why not simply the first `min_episodes` episodes to finish: after a switch every episode starts at
once, and the first 200 of 512 to end are the short ones, mostly quick successes. With that rule (this
project's until 2026-12-14) a run passed stages 3, 4 and 5 within two updates of entering each. An episode
already running at a decision is left out for the same reason (the one in progress is biased long).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from holonav_jax.config import NUM_STAGES
from holonav_jax.train_config import CurriculumConfig


class CurriculumParams(NamedTuple):
    """The thresholds as arrays in the training state: changing one does not recompile."""

    advance_success: jax.Array
    min_episodes: jax.Array
    step_back: jax.Array  # bool
    step_back_success: jax.Array

    @classmethod
    def from_config(cls, cfg: CurriculumConfig) -> "CurriculumParams":
        return cls(advance_success=jnp.float32(cfg.advance_success), min_episodes=jnp.int32(cfg.min_episodes),
                   step_back=jnp.asarray(cfg.step_back), step_back_success=jnp.float32(cfg.step_back_success))


class CurriculumState(NamedTuple):
    episodes: jax.Array  # int32 episodes of the current sample finished so far
    successes: jax.Array  # int32 of which reached the goal


def initial_state() -> CurriculumState:
    """No episode of the sample counted yet."""
    return CurriculumState(episodes=jnp.int32(0), successes=jnp.int32(0))


def sample_quota(cfg: CurriculumParams, num_envs: int) -> jax.Array:
    """int32 k: episodes each of the `num_envs` environments gives to a decision's sample."""
    return ((cfg.min_episodes + num_envs - 1) // num_envs).astype(jnp.int32)


def decide(state: CurriculumState, stage: jax.Array, episodes: jax.Array, successes: jax.Array,
           cfg: CurriculumParams, num_envs: int) -> tuple[CurriculumState, jax.Array, jax.Array]:
    """Add one update's sample episodes (`ppo.rollout`'s `sample_episodes` / `sample_successes` over
    all `num_envs` environments); returns (new counts, stage for the next update, whether a decision was
    made: the sample is complete and restarts). Jittable."""
    episodes = state.episodes + episodes.astype(jnp.int32)
    successes = state.successes + successes.astype(jnp.int32)
    ready = episodes >= sample_quota(cfg, num_envs) * num_envs
    rate = successes / jnp.maximum(episodes, 1)
    up = ready & (rate >= cfg.advance_success) & (stage < NUM_STAGES)
    down = ready & cfg.step_back & (rate <= cfg.step_back_success) & (stage > 1)
    new_stage = jnp.where(up, stage + 1, jnp.where(down, stage - 1, stage)).astype(jnp.int32)
    keep = ~ready
    return (CurriculumState(episodes=jnp.where(keep, episodes, 0), successes=jnp.where(keep, successes, 0)),
            new_stage, ready)
