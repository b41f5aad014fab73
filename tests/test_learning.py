"""A real learning test: PPO-LSTM on stage 1 (empty 10 m map) gets from near 0 to clearly higher success.

About 2 minutes on 2 CPU cores. The configuration is the default with a smaller batch per update
(256 environments x 32 steps) and learning rate 1e-3, which learns stage 1 in ~0.5 M steps (measured
curves in the issue note); the curriculum is held at stage 1. Thresholds were set from measured runs
with wide margins: random actions succeed in ~3 % of stage-1 episodes; measured per chunk with the
default reward: 0.03, 0.09, 0.20, 0.31, 0.39, 0.58 (0.02 ... 0.79 with the paper's follow-plan term).
"""

from __future__ import annotations

import jax
import numpy as np

from holonav_jax import cli, trainer
from holonav_jax.train_config import TrainConfig, validate

LEARN = ["agent=1", "num_envs=256", "ppo.rollout_steps=32", "ppo.num_minibatches=4", "ppo.learning_rate=1e-3",
         "env.episode_steps=150", "env.pool_size=32", "curriculum.min_episodes=1000000000", "updates_per_chunk=10"]
CHUNKS = 6  # 60 updates = 491,520 steps


def success_rate(metrics) -> float:
    return float(np.sum(metrics["successes"]) / max(np.sum(metrics["episodes"]), 1))


def test_stage_one_success_rises():
    cfg = validate(cli.parse(TrainConfig, LEARN).with_env_resolved(), jax.device_count())
    prog = trainer.make_program(cfg)
    state = trainer.make_init(prog)(jax.vmap(jax.random.PRNGKey)(np.arange(1)))
    chunk = trainer.make_chunk(prog, state)
    rates = []
    for _ in range(CHUNKS):
        state, metrics = chunk(state)
        metrics = jax.device_get(metrics)
        assert np.all(metrics["finite"]) and np.all(metrics["stage"] == 1)
        rates.append(success_rate(metrics))
    print("success per chunk of 10 updates:", [round(r, 3) for r in rates])
    assert rates[0] < 0.12  # near random at the start
    assert rates[-1] > 0.25 and rates[-1] > 3 * rates[0]
