"""A real learning test: PPO-LSTM on stage 1 (empty 10 m map) gets from near 0 to clearly higher success.

About 2 minutes on 2 CPU cores. The configuration is the default with a smaller batch per update
(256 environments x 32 steps, 4 minibatches of 2,048 samples as in the default) and learning rate 1e-3;
the curriculum is held at stage 1. Thresholds were set from measured runs with wide margins: random
actions succeed in ~3 % of stage-1 episodes. Measured on 2026-12-17 with the current code and defaults
(reward_scale 0.1; after the near-straight unicycle fix), per chunk of 2 updates: 0.0, 0.026, 0.14, 0.669,
0.915, 0.806, 0.705, 0.871; over updates 11-16 (chunks 6-8, the ones asserted): 0.80. (Before that fix,
the same day: 0.0, 0.025, 0.131, 0.681, 0.902, 0.784, 0.748, 0.771, and 0.77; on 2026-12-16, with an
earlier commit: 0.0, 0.025, 0.129, 0.683, 0.909, 0.851, 0.776, 0.902, and 0.84 over updates 11-16. With
unscaled rewards and chunks of 10 updates it was 0.03, 0.09, 0.20, 0.31, 0.39, 0.58.) An 8-level pool
(refresh 1 level per update) learned, then collapsed: 0.94 at chunk 5, 0.17 at chunk 8.
"""

from __future__ import annotations

import jax
import numpy as np

from holonav_jax import cli, trainer
from holonav_jax.train_config import TrainConfig, validate

LEARN = ["agent=1", "num_envs=256", "ppo.rollout_steps=32", "ppo.num_minibatches=4", "ppo.learning_rate=1e-3",
         "env.episode_steps=150", "env.pool_size=32", "curriculum.min_episodes=1000000000", "updates_per_chunk=2"]
FINAL_AT_LEAST = 0.6  # success over the last 6 updates (measured 0.77-0.84)
CHUNKS = 8  # 16 updates = 131,072 steps; chunks of 2 updates, so the first one is still near random
LAST = 3  # chunks whose success is asserted


def success_rate(metrics) -> float:
    return float(np.sum(metrics["successes"]) / max(np.sum(metrics["episodes"]), 1))


def test_stage_one_success_rises():
    cfg = validate(cli.parse(TrainConfig, LEARN).with_env_resolved(), jax.device_count())
    prog = trainer.make_program(cfg)
    state = trainer.make_init(prog)(jax.vmap(jax.random.PRNGKey)(np.arange(1)))
    chunk = trainer.make_chunk(prog, state)
    rates, last = [], []
    for i in range(CHUNKS):
        state, metrics = chunk(state)
        metrics = jax.device_get(metrics)
        assert np.all(metrics["finite"]) and np.all(metrics["stage"] == 1)
        rates.append(success_rate(metrics))
        if i >= CHUNKS - LAST:
            last.append(metrics)
    final = float(sum(np.sum(m["successes"]) for m in last) / max(sum(np.sum(m["episodes"]) for m in last), 1))
    print("success per chunk of 2 updates:", [round(r, 3) for r in rates], f"last {2 * LAST} updates:", round(final, 3))
    assert rates[0] < 0.12  # near random at the start
    assert final > FINAL_AT_LEAST and final > 3 * rates[0]
