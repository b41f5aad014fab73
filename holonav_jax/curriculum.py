"""The curriculum as a jitted stage switch (paper: 7 stages, next stage at >= 80 % success).

The stage is part of the training state (`EnvParams.stage`). After every update the episodes that
finished in the current stage are added to a count; once at least `min_episodes` have finished, their
success rate decides: >= `advance_success` moves to the next stage, <= `step_back_success` (when
`step_back` is on) to the previous one, and the count restarts either way. A switch rebuilds the whole
level pool for the new stage (the trainer also restarts every episode, since their levels are gone).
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
    episodes: jax.Array  # int32 episodes finished in the current stage since the last decision
    successes: jax.Array  # int32 of which reached the goal


def initial_state() -> CurriculumState:
    return CurriculumState(episodes=jnp.int32(0), successes=jnp.int32(0))


def decide(state: CurriculumState, stage: jax.Array, episodes: jax.Array, successes: jax.Array,
           cfg: CurriculumParams) -> tuple[CurriculumState, jax.Array]:
    """Add one update's finished episodes; (new counts, stage for the next update). Jittable."""
    episodes = state.episodes + episodes.astype(jnp.int32)
    successes = state.successes + successes.astype(jnp.int32)
    ready = episodes >= cfg.min_episodes
    rate = successes / jnp.maximum(episodes, 1)
    up = ready & (rate >= cfg.advance_success) & (stage < NUM_STAGES)
    down = ready & cfg.step_back & (rate <= cfg.step_back_success) & (stage > 1)
    new_stage = jnp.where(up, stage + 1, jnp.where(down, stage - 1, stage)).astype(jnp.int32)
    keep = ~ready
    return CurriculumState(episodes=jnp.where(keep, episodes, 0), successes=jnp.where(keep, successes, 0)), new_stage
