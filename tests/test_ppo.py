"""PPO pieces against references: GAE, LSTM resets, the loss at the old policy, the curriculum switch."""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from holonav_jax import curriculum, networks, ppo
from holonav_jax.config import EnvConfig
from holonav_jax.train_config import CurriculumConfig, NetworkConfig, PPOConfig


def _gae_reference(rewards, values, dones, last_value, gamma, lam):
    """Textbook GAE, one environment at a time, plain Python loops."""
    t_max, n = rewards.shape
    adv = np.zeros((t_max, n))
    for e in range(n):
        running = 0.0
        for t in reversed(range(t_max)):
            next_value = last_value[e] if t == t_max - 1 else values[t + 1, e]
            keep = 0.0 if dones[t, e] else 1.0
            delta = rewards[t, e] + gamma * next_value * keep - values[t, e]
            running = delta + gamma * lam * keep * running
            adv[t, e] = running
    return adv, adv + values


def test_gae_matches_the_reference():
    rng = np.random.default_rng(0)
    t_max, n = 23, 5
    rewards, values = rng.normal(size=(t_max, n)), rng.normal(size=(t_max, n))
    dones, last = rng.random((t_max, n)) < 0.15, rng.normal(size=n)
    adv, target = ppo.gae(jnp.asarray(rewards, jnp.float32), jnp.asarray(values, jnp.float32), jnp.asarray(dones),
                          jnp.asarray(last, jnp.float32), 0.99, 0.95)
    want_adv, want_target = _gae_reference(rewards, values, dones, last, 0.99, 0.95)
    np.testing.assert_allclose(adv, want_adv, rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(target, want_target, rtol=1e-4, atol=1e-4)


def test_gae_hand_case():
    """Two steps, episode ends after the first: A0 = r0 - V0, A1 = r1 + g V_last - V1."""
    adv, _ = ppo.gae(jnp.array([[1.0], [2.0]]), jnp.array([[0.5], [0.25]]), jnp.array([[True], [False]]),
                     jnp.array([4.0]), 0.9, 0.8)
    np.testing.assert_allclose(adv[:, 0], [1.0 - 0.5, 2.0 + 0.9 * 4.0 - 0.25], rtol=1e-6)


class TinyNetwork(NamedTuple):
    net: Any
    cfg: NetworkConfig
    params: Any
    obs: jax.Array  # [9 steps, 3 environments, 36 beams + 104]
    forward: Any  # jitted ppo.sequence_forward(net, params, <cfg's numbers>, carry, obs, start)
    apply: Any  # jitted net.apply(params, carry, obs, start, <cfg's numbers>)
    loss: Any  # jitted ppo.ppo_loss(net, params, <cfg's numbers>, carry, batch, advantages, targets, hyper)


@pytest.fixture(scope="module")
def network() -> TinyNetwork:
    """A tiny agent-1 network (jitted: run eagerly, each layer and scan step would compile on its own)."""
    cfg = NetworkConfig(scan_groups=(4, 3), scan_channels=(4, 8), scan_features=8, joint_features=8, lstm_size=6,
                        head_size=8)
    env_cfg = EnvConfig().replace(agent=1, num_beams=36)
    net = networks.make_network(cfg, env_cfg)
    obs = jnp.abs(jax.random.normal(jax.random.PRNGKey(0), (9, 3, 36 + 104)))
    numbers = networks.NetworkHyper.from_config(cfg)
    params = jax.jit(net.init)(jax.random.PRNGKey(1), networks.initial_carry(cfg, (3,)), obs[0], jnp.zeros(3, bool),
                               numbers)
    forward = jax.jit(lambda p, c, o, s: ppo.sequence_forward(net, p, numbers, c, o, s))
    loss = jax.jit(lambda p, c, b, a, t, h: ppo.ppo_loss(net, p, numbers, c, b, a, t, h))
    return TinyNetwork(net, cfg, params, obs, forward, jax.jit(lambda p, c, o, s: net.apply(p, c, o, s, numbers)),
                       loss)


def test_lstm_carry_is_reset_at_episode_starts(network):
    net, cfg, params, obs, forward, apply, _ = network
    start = jnp.zeros((9, 3), bool).at[4, 1].set(True)
    carry = jax.tree_util.tree_map(lambda x: x + 0.7, networks.initial_carry(cfg, (3,)))  # a non-zero carry
    mean, _, value = forward(params, carry, obs, start)
    # Environment 1 from step 4 on must equal a fresh sequence started there from a zero carry.
    fresh_mean, _, fresh_value = forward(params, networks.initial_carry(cfg, (3,)), obs[4:], jnp.zeros((5, 3), bool))
    np.testing.assert_allclose(mean[4:, 1], fresh_mean[:, 1], atol=1e-6)
    np.testing.assert_allclose(value[4:, 1], fresh_value[:, 1], atol=1e-6)
    # ... while environment 0 (no reset) still remembers its carry.
    assert not np.allclose(mean[4:, 0], fresh_mean[:, 0], atol=1e-4)
    # The step-wise call used while acting agrees with the sequence replay used in the update.
    c = carry
    for t in range(9):
        c, m, _, v = apply(params, c, obs[t], start[t])
        np.testing.assert_allclose(m, mean[t], atol=1e-5)
        np.testing.assert_allclose(v, value[t], atol=1e-5)


def test_loss_at_the_old_policy(network):
    """At the policy that collected the data: ratio 1, KL 0, nothing clipped; the policy loss is
    -mean(normalised advantages) = 0, and the value loss is half the mean squared error."""
    net, cfg, params, obs, forward, _, loss = network
    start = jnp.zeros((9, 3), bool)
    carry = networks.initial_carry(cfg, (3,))
    mean, log_std, value = forward(params, carry, obs, start)
    action = mean + 0.3
    batch = ppo.Transition(obs=obs, start=start, action=action,
                           log_prob=networks.gaussian_log_prob(action, mean, log_std),
                           value=value, reward=jnp.zeros((9, 3)), done=start)
    adv = jax.random.normal(jax.random.PRNGKey(3), (9, 3))
    targets = value + 2.0
    hp = ppo.PPOHyper.from_config(PPOConfig())
    total, parts = loss(params, carry, batch, adv, targets, hp)
    assert float(parts["approx_kl"]) == pytest.approx(0.0, abs=1e-6)
    assert float(parts["clip_fraction"]) == 0.0
    assert float(parts["policy_loss"]) == pytest.approx(0.0, abs=1e-5)
    assert float(parts["value_loss"]) == pytest.approx(0.5 * 4.0, rel=1e-5)
    want_entropy = float(np.sum(np.asarray(log_std) + 0.5 * np.log(2 * np.pi * np.e)))
    assert float(parts["entropy"]) == pytest.approx(want_entropy, rel=1e-5)
    assert float(total) == pytest.approx(0.22 * 2.0 - 0.005 * want_entropy, rel=1e-4)


def test_loss_away_from_the_old_policy_matches_numpy(network):
    """Ratios spread over 0.5-1.5 (the stored log-probabilities shifted), so that the clip acts on both
    sides for both signs of the advantage; clip, value and entropy coefficients all different."""
    net, cfg, params, obs, forward, _, loss = network
    start = jnp.zeros((9, 3), bool)
    carry = networks.initial_carry(cfg, (3,))
    mean, log_std, value = forward(params, carry, obs, start)
    action = mean - 0.2
    log_ratio = np.log(np.random.default_rng(4).uniform(0.5, 1.5, (9, 3)))
    new_log_prob = np.asarray(networks.gaussian_log_prob(action, mean, log_std))
    batch = ppo.Transition(obs=obs, start=start, action=action, log_prob=jnp.asarray(new_log_prob - log_ratio),
                           value=value, reward=jnp.zeros((9, 3)), done=start)
    adv = np.asarray(jax.random.normal(jax.random.PRNGKey(5), (9, 3)))
    targets = np.asarray(value) + np.linspace(-1.0, 1.0, 27).reshape(9, 3)
    hp = ppo.PPOHyper.from_config(PPOConfig(clip_epsilon=0.15, value_coef=0.4, entropy_coef=0.03))
    total, parts = loss(params, carry, batch, jnp.asarray(adv), jnp.asarray(targets), hp)

    ratio = np.exp(log_ratio)
    a = (adv - adv.mean()) / (adv.std() + 1e-8)
    policy = -np.mean(np.minimum(ratio * a, np.clip(ratio, 0.85, 1.15) * a))
    value_loss = 0.5 * np.mean((np.asarray(value) - targets) ** 2)
    entropy = float(np.sum(np.asarray(log_std) + 0.5 * np.log(2 * np.pi * np.e)))
    clipped = np.abs(ratio - 1) > 0.15
    assert 0 < clipped.mean() < 1 and (a[clipped] > 0).any() and (a[clipped] < 0).any()
    assert float(parts["policy_loss"]) == pytest.approx(policy, rel=1e-4, abs=1e-6)
    assert float(parts["value_loss"]) == pytest.approx(value_loss, rel=1e-5)
    assert float(parts["clip_fraction"]) == pytest.approx(clipped.mean(), abs=1e-6)
    assert float(parts["approx_kl"]) == pytest.approx(np.mean((ratio - 1) - log_ratio), rel=1e-3, abs=1e-6)
    assert float(total) == pytest.approx(policy + 0.4 * value_loss - 0.03 * entropy, rel=1e-4, abs=1e-6)
    # With ppo.normalize_advantages off (a number of the state), the advantages as they are.
    _, raw = loss(params, carry, batch, jnp.asarray(adv), jnp.asarray(targets),
                  hp._replace(normalize_advantages=jnp.asarray(False)))
    raw_policy = -np.mean(np.minimum(ratio * adv, np.clip(ratio, 0.85, 1.15) * adv))
    assert abs(raw_policy - policy) > 1e-3
    assert float(raw["policy_loss"]) == pytest.approx(raw_policy, rel=1e-4, abs=1e-6)


ROLLOUT_EPISODE_STEPS, ROLLOUT_STEPS = 7, 23  # every environment ends >= 3 episodes in one rollout


class TinyRollout(NamedTuple):
    env: Any
    env_params: Any
    net: Any
    ids: jax.Array
    state: ppo.RolloutState
    params: Any
    numbers: networks.NetworkHyper  # the network's numbers (its input scale), from its config
    run: Any  # jitted (state, hyper, sample quota, env params) -> ppo.rollout's outputs, key PRNGKey(2)


@pytest.fixture(scope="module")
def tiny_rollout() -> TinyRollout:
    """A stage-1 env with 7-step episodes, a tiny network and 6 environments, and one compiled rollout of
    23 steps (the PPO numbers and the sample quota are arguments, so every test shares it). The pool has
    the 8 levels and default laser of the other tests' environments, so its builder comes from the cache."""
    import holonav_jax

    env, env_params = holonav_jax.make(agent=2, stage=1, pool_size=8, episode_steps=ROLLOUT_EPISODE_STEPS)
    net_cfg = NetworkConfig(scan_groups=(4, 3), scan_channels=(4, 8), scan_features=8, joint_features=8,
                            lstm_size=6, head_size=8)
    net = networks.make_network(net_cfg, env.config)
    ids = jnp.arange(6)
    # Jitted: run eagerly, every operation of the reset would be compiled on its own.
    state = jax.jit(lambda ep, key: ppo.initial_rollout_state(env, ep, net_cfg, key, ids))(env_params,
                                                                                         jax.random.PRNGKey(0))
    numbers = networks.NetworkHyper.from_config(net_cfg)
    params = jax.jit(net.init)(jax.random.PRNGKey(1), state.carry, state.obs, state.start, numbers)
    cfg = PPOConfig(rollout_steps=ROLLOUT_STEPS)
    run = jax.jit(lambda p, ep, st, hp, quota: ppo.rollout(env, net, p, numbers, ep, st, jax.random.PRNGKey(2), ids,
                                                           cfg, hp, quota))
    return TinyRollout(env, env_params, net, ids, state, params, numbers,
                       lambda st, hp, quota=1, ep=env_params: run(params, ep, st, hp, jnp.int32(quota)))


def _hyper(**changes) -> ppo.PPOHyper:
    return ppo.PPOHyper.from_config(dataclasses.replace(PPOConfig(rollout_steps=ROLLOUT_STEPS), **changes))


def test_reward_scale_scales_the_learners_rewards_but_not_the_logged_returns(tiny_rollout):
    out = {scale: tiny_rollout.run(tiny_rollout.state, _hyper(reward_scale=scale)) for scale in (1.0, 0.25)}
    (_, raw, _, raw_stats), (_, scaled, _, scaled_stats) = out[1.0], out[0.25]
    np.testing.assert_array_equal(raw.action, scaled.action)  # the same trajectories
    assert bool(raw.done.any()) and bool((~raw.done).any())
    live = ~np.asarray(raw.done)
    np.testing.assert_allclose(np.asarray(scaled.reward)[live], 0.25 * np.asarray(raw.reward)[live],
                               rtol=1e-5, atol=1e-7)
    assert float(scaled_stats["return_sum"]) == pytest.approx(float(raw_stats["return_sum"]), rel=1e-6)


def test_truncated_steps_are_bootstrapped_from_the_final_observation_and_terminated_ones_are_not(tiny_rollout):
    """Oracle: the rollout replayed step by step in Python with the same keys. A time-limit ending adds
    gamma * V(final observation), V taken with the LSTM carry after that step (not before it, and not
    reset); an ending by collision or goal adds nothing. Environment 0 starts inside the border wall's
    robot radius, so its first episode ends in a collision at once."""
    env, env_params, net, ids, state, params, numbers, _ = tiny_rollout
    hp = _hyper(reward_scale=0.5)
    gamma = float(hp.gamma)
    state = state._replace(env_state=state.env_state._replace(pose=state.env_state.pose.at[0, 0].set(0.15)))
    _, traj, _, _ = tiny_rollout.run(state, hp)
    space = env.action_space(env_params)
    low, high = jnp.asarray(space.low), jnp.asarray(space.high)
    step = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))
    apply = jax.jit(lambda p, c, o, s: net.apply(p, c, o, s, numbers))
    rs, want, kinds = state, [], []
    for step_key in jax.random.split(jax.random.PRNGKey(2), ROLLOUT_STEPS):
        keys = jax.vmap(jax.random.split)(ppo.env_keys(step_key, ids))
        carry, mean, log_std, _ = apply(params, rs.carry, rs.obs, rs.start)
        action = mean + jnp.exp(log_std) * jax.vmap(lambda k: jax.random.normal(k, mean.shape[1:]))(keys[:, 0])
        obs, env_state, reward, terminated, truncated, info = step(keys[:, 1], rs.env_state,
                                                                   networks.to_command(action, low, high), env_params)
        _, _, _, final_value = apply(params, carry, info["final_observation"], jnp.zeros(len(ids), bool))
        want.append(0.5 * np.asarray(reward) + np.where(np.asarray(truncated), gamma * np.asarray(final_value), 0))
        kinds.append(np.where(np.asarray(truncated), 2, np.where(np.asarray(terminated), 1, 0)))
        rs = rs._replace(env_state=env_state, obs=obs, start=terminated | truncated, carry=carry)
    kinds = np.stack(kinds)
    assert (kinds == 2).sum() >= 6  # the environments reached the 7-step limit several times
    assert kinds[0, 0] == 1  # ... and environment 0 collided at its first step
    np.testing.assert_allclose(np.asarray(traj.reward), np.stack(want), rtol=1e-5, atol=1e-6)


def test_the_epochs_replay_each_minibatch_from_the_carry_its_rollout_started_with(tiny_rollout):
    """At learning rate 0 every minibatch step sees the rollout's own network: replayed from the carry the
    rollout started with (non-zero here: the second rollout of a run), each sequence's values are the
    rollout's, so the value loss averaged over the minibatches of both epochs is numpy's over all the
    rollout's steps (which also needs each environment in one minibatch per epoch), the approximate KL
    is ~0 and nothing is clipped; replayed from zero carries (the wrong start) the values differ. The
    parameters stay as they were."""
    first, _, _, _ = tiny_rollout.run(tiny_rollout.state, _hyper())
    assert all(np.any(np.asarray(x) != 0) for x in jax.tree_util.tree_leaves(first.carry))
    _, traj, last_value, _ = tiny_rollout.run(first, _hyper())
    hp = _hyper(learning_rate=0.0)
    cfg = PPOConfig(rollout_steps=ROLLOUT_STEPS, num_minibatches=3, epochs=2, learning_rate=0.0)
    optimizer = ppo.make_optimizer(cfg, num_updates=1)
    advantages, targets = ppo.gae(traj.reward, traj.value, traj.done, last_value, hp.gamma, hp.gae_lambda)

    @jax.jit
    def epochs(carry):
        params = tiny_rollout.params
        return ppo.update_epochs(tiny_rollout.net, optimizer, params, tiny_rollout.numbers, optimizer.init(params),
                                 carry, traj, advantages, targets, jax.random.PRNGKey(3), cfg, hp)

    want = 0.5 * np.mean((np.asarray(traj.value, np.float64) - np.asarray(targets, np.float64)) ** 2)
    params, _, parts = epochs(first.carry)
    np.testing.assert_allclose(float(parts["value_loss"]), want, rtol=1e-5)
    assert float(parts["approx_kl"]) < 1e-7 and float(parts["clip_fraction"]) == 0.0
    assert jax.tree_util.tree_all(jax.tree_util.tree_map(np.array_equal, params, tiny_rollout.params))
    _, _, wrong = epochs(jax.tree_util.tree_map(jnp.zeros_like, first.carry))
    assert abs(float(wrong["value_loss"]) - want) > 1e-2 * want  # measured: 6 % apart


def test_gaussian_log_prob_matches_the_formula():
    x, mean, log_std = jnp.array([0.3, -1.0]), jnp.array([0.0, 0.5]), jnp.array([-0.5, 0.2])
    std = np.exp(np.asarray(log_std))
    want = np.sum(-0.5 * ((np.asarray(x) - np.asarray(mean)) / std) ** 2 - np.log(std) - 0.5 * np.log(2 * np.pi))
    assert float(networks.gaussian_log_prob(x, mean, log_std)) == pytest.approx(want, rel=1e-6)


def test_to_command_spans_the_action_limits():
    low, high = jnp.array([0.0, -2.0]), jnp.array([1.0, 2.0])
    np.testing.assert_allclose(networks.to_command(jnp.array([-1.0, 1.0]), low, high), [0.0, 2.0])
    np.testing.assert_allclose(networks.to_command(jnp.array([0.0, 0.0]), low, high), [0.5, 0.0])


# ------------------------------------------------------------------------------------------ curriculum
def _decide(state, stage, episodes, successes, **cfg):
    params = curriculum.CurriculumParams.from_config(CurriculumConfig(min_episodes=100, **cfg))
    state, stage, _ = curriculum.decide(state, jnp.int32(stage), jnp.int32(episodes), jnp.int32(successes), params,
                                        num_envs=10)
    return state, stage


def test_curriculum_waits_for_enough_episodes_then_decides_at_the_threshold():
    state, stage = _decide(curriculum.initial_state(), 1, 60, 60)
    assert int(stage) == 1 and int(state.episodes) == 60  # 60 < 100 episodes: no decision yet
    state, stage = _decide(state, 1, 40, 20)  # 80 of 100 = 0.8: advance, counts restart
    assert int(stage) == 2 and int(state.episodes) == 0 and int(state.successes) == 0
    state, stage = _decide(state, 2, 100, 79)  # 0.79: stay, counts restart
    assert int(stage) == 2 and int(state.episodes) == 0
    _, stage = _decide(curriculum.initial_state(), 7, 500, 500)
    assert int(stage) == 7  # no stage after the last


def test_curriculum_sample_is_a_whole_number_of_episodes_per_environment():
    params = curriculum.CurriculumParams.from_config(CurriculumConfig(min_episodes=50))
    assert int(curriculum.sample_quota(params, 16)) == 4 and int(curriculum.sample_quota(params, 512)) == 1
    state, _, decided = curriculum.decide(curriculum.initial_state(), jnp.int32(1), jnp.int32(60), jnp.int32(60),
                                          params, num_envs=16)
    assert not bool(decided) and int(state.episodes) == 60  # 60 < 4 x 16
    _, stage, decided = curriculum.decide(state, jnp.int32(1), jnp.int32(4), jnp.int32(4), params, num_envs=16)
    assert bool(decided) and int(stage) == 2


def test_rollout_samples_episodes_started_after_the_decision_up_to_the_quota(tiny_rollout):
    """Oracle from the rollout's own `done` flags: an environment whose running episode began before the
    decision (not armed) skips that episode's end, then gives its next `quota` episodes, no more."""
    armed0 = np.array([False, False, False, True, True, True])
    state = tiny_rollout.state._replace(sample_armed=jnp.asarray(armed0))
    quota = 2
    new, traj, _, stats = tiny_rollout.run(state, _hyper(), quota)
    done = np.asarray(traj.done)
    want = []
    for e in range(6):
        ends = int(done[:, e].sum())
        want.append(min(quota, ends - (0 if armed0[e] else 1)) if ends else 0)
    assert done.sum(0).min() >= 3  # every environment ended several episodes (7-step limit, 23 steps)
    np.testing.assert_array_equal(np.asarray(new.sampled), np.maximum(want, 0))
    assert int(stats["sample_episodes"]) == sum(max(w, 0) for w in want)
    assert int(stats["successes"]) == 0 and int(stats["sample_successes"]) == 0  # no episode reaches its goal
    assert np.all(np.asarray(new.sample_armed))


def test_the_sample_skips_the_end_of_an_episode_begun_before_the_decision_and_counts_its_successes(tiny_rollout):
    """A goal radius larger than the map: every episode succeeds on its first step, so each of the 23 steps
    ends one. With a quota above that, an armed environment gives all 23 to the sample, one whose running
    episode began before the decision 22 (that episode's end is skipped), and every one is a success."""
    ep = tiny_rollout.env_params
    forced = ep._replace(robot=ep.robot._replace(goal_radius=jnp.full_like(ep.robot.goal_radius, 50.0)))
    armed0 = np.array([False, True, False, True, True, False])
    state = tiny_rollout.state._replace(sample_armed=jnp.asarray(armed0))
    new, traj, _, stats = tiny_rollout.run(state, _hyper(), ROLLOUT_STEPS + 5, forced)
    assert np.all(np.asarray(traj.done))
    want = np.where(armed0, ROLLOUT_STEPS, ROLLOUT_STEPS - 1)
    np.testing.assert_array_equal(np.asarray(new.sampled), want)
    assert int(stats["successes"]) == int(stats["episodes"]) == 6 * ROLLOUT_STEPS
    assert int(stats["sample_episodes"]) == int(stats["sample_successes"]) == want.sum()


def test_curriculum_steps_back_only_when_enabled():
    _, stage = _decide(curriculum.initial_state(), 3, 100, 60)
    assert int(stage) == 3
    _, stage = _decide(curriculum.initial_state(), 3, 100, 60, step_back=True)
    assert int(stage) == 2
    _, stage = _decide(curriculum.initial_state(), 3, 100, 61, step_back=True)
    assert int(stage) == 3
    _, stage = _decide(curriculum.initial_state(), 1, 100, 0, step_back=True)
    assert int(stage) == 1
    state, stage = _decide(curriculum.initial_state(), 3, 50, 0, step_back=True)  # half a sample: no decision
    assert int(stage) == 3 and int(state.episodes) == 50


def test_dense_and_conv_scan_encoders_compute_the_same_function():
    """The grouped-dense encoder is a non-overlapping convolution: with the conv kernels copied into
    the dense weights, both give the same features."""
    scan = jax.random.uniform(jax.random.PRNGKey(0), (5, 36))
    dense = networks.ScanEncoder((4, 3), (4, 8), 8, "dense")
    conv = networks.ScanEncoder((4, 3), (4, 8), 8, "conv")
    pc = jax.jit(conv.init)(jax.random.PRNGKey(1), scan)
    pd = jax.tree_util.tree_map(lambda x: x, pc)
    for i in range(2):  # Conv kernel [k, c_in, c_out] == Dense kernel [k * c_in, c_out] (row-major groups)
        k = pc["params"][f"conv{i}"]["kernel"]
        pd["params"][f"conv{i}"]["kernel"] = k.reshape(-1, k.shape[-1])
    np.testing.assert_allclose(jax.jit(dense.apply)(pd, scan), jax.jit(conv.apply)(pc, scan), atol=1e-5)
