"""PPO with a recurrent policy, readable top to bottom: rollout -> GAE -> epochs of minibatch updates.

Everything here works on the environments of *one seed on one device* (`axis_name` names the device
axis that gradients and statistics are averaged over; `train.py` adds the seed `vmap` and the device
`shard_map` around it).

- Rollout: T steps of N environments. The LSTM carry is zeroed before the first step of every episode
  (`start` flags). A truncated episode (time limit) is bootstrapped: gamma * V(final observation) is
  added to its last reward, V evaluated with the carry of that step.
- GAE(gamma, lambda) over the rollout, cut at episode ends.
- Update: `epochs` passes over `num_minibatches` fixed, strided sets of environments (j, j + M, ...),
  in a fresh random order each epoch, of whole T-step sequences, replayed through the LSTM from the
  carry the rollout started with (so the LSTM sees exactly what it saw when acting); clipped surrogate
  + value + entropy terms, global-norm gradient clipping, Adam.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import optax

from holonav_jax import networks
from holonav_jax.env import EnvParams, EnvState, NavEnv
from holonav_jax.networks import ActorCritic, LSTMCarry, NetworkHyper
from holonav_jax.rewards import TERMS
from holonav_jax.train_config import PPOConfig


class RolloutState(NamedTuple):
    """What carries over from one rollout to the next (leading axis: environments)."""

    env_state: EnvState
    obs: jax.Array  # f32[N, D] observation to act on next
    start: jax.Array  # bool[N]: `obs` is the first of its episode (the LSTM carry is reset before it)
    carry: LSTMCarry  # f32[N, H] x 2
    # The curriculum's sample (see `curriculum`): does the running episode count, and how many of this
    # environment's episodes the current decision has taken.
    sample_armed: jax.Array  # bool[N]: the running episode started after the last curriculum decision
    sampled: jax.Array  # int32[N]


class Transition(NamedTuple):
    """One rollout, every field with leading axes [T, N]."""

    obs: jax.Array
    start: jax.Array
    action: jax.Array  # normalised action (see networks.to_command)
    log_prob: jax.Array
    value: jax.Array
    reward: jax.Array  # includes gamma * V(final observation) on truncation
    done: jax.Array  # episode ended at this step (terminated or truncated)


class PPOHyper(NamedTuple):
    """PPO numbers as arrays in the training state: changing one does not recompile."""

    gamma: jax.Array
    gae_lambda: jax.Array
    clip_epsilon: jax.Array
    entropy_coef: jax.Array
    value_coef: jax.Array
    reward_scale: jax.Array
    normalize_advantages: jax.Array  # bool

    @classmethod
    def from_config(cls, cfg: PPOConfig) -> "PPOHyper":
        return cls(*(jnp.asarray(getattr(cfg, name), bool if name == "normalize_advantages" else jnp.float32)
                     for name in cls._fields))


# Per-rollout statistics (sums over the environments of this device; `train.py` reduces them).
EPISODE_STATS = ("episodes", "successes", "collisions", "timeouts", "return_sum", "length_sum")


def env_keys(key: jax.Array, env_ids: jax.Array) -> jax.Array:
    """One key per environment from its global index: the same streams however the environments are
    split over devices."""
    return jax.vmap(jax.random.fold_in, in_axes=(None, 0))(key, env_ids)


def initial_rollout_state(env: NavEnv, env_params: EnvParams, net_config, key: jax.Array,
                          env_ids: jax.Array) -> RolloutState:
    """Fresh environments `env_ids` (int32[N], their reset keys folded from `key`), each at an episode
    start, with zero LSTM carries and an armed curriculum sample."""
    obs, env_state = jax.vmap(env.reset, in_axes=(0, None))(env_keys(key, env_ids), env_params)
    return RolloutState(env_state=env_state, obs=obs, start=jnp.ones(env_ids.shape, bool),
                        carry=networks.initial_carry(net_config, env_ids.shape),
                        sample_armed=jnp.ones(env_ids.shape, bool), sampled=jnp.zeros(env_ids.shape, jnp.int32))


def rollout(env: NavEnv, network: ActorCritic, net_params: Any, net_hyper: NetworkHyper, env_params: EnvParams,
            state: RolloutState, key: jax.Array, env_ids: jax.Array, cfg: PPOConfig, hp: PPOHyper,
            sample_quota: jax.Array | int = 1) -> tuple[RolloutState, Transition, jax.Array, dict[str, jax.Array]]:
    """T steps of every environment: (next state, transitions, V of the next observation, statistics).

    `env_ids` (int32[N]) are the environments' global indices (their random streams). Besides every
    finished episode, the statistics count the curriculum's sample (`sample_episodes`,
    `sample_successes`): an environment's episodes that started after the last decision, up to
    `sample_quota` per environment."""
    space = env.action_space(env_params)
    low, high = jnp.asarray(space.low), jnp.asarray(space.high)
    num_envs = state.obs.shape[0]

    def one_step(rs: RolloutState, step_key):
        keys = jax.vmap(jax.random.split)(env_keys(step_key, env_ids))  # [N, 2, key]
        carry, mean, log_std, value = network.apply(net_params, rs.carry, rs.obs, rs.start, net_hyper)
        noise = jax.vmap(lambda k: jax.random.normal(k, mean.shape[1:]))(keys[:, 0])
        action = mean + jnp.exp(log_std) * noise
        log_prob = networks.gaussian_log_prob(action, mean, log_std)
        command = networks.to_command(action, low, high)
        obs, env_state, reward, terminated, truncated, info = jax.vmap(env.step, in_axes=(0, 0, 0, None))(
            keys[:, 1], rs.env_state, command, env_params)
        # Bootstrap a time-limit ending from the observation the episode ended on.
        _, _, _, final_value = network.apply(net_params, carry, info["final_observation"], jnp.zeros(num_envs, bool),
                                             net_hyper)
        # The learner sees scaled rewards (values are in those units); the logged returns stay raw.
        reward = hp.reward_scale * reward + hp.gamma * jnp.where(truncated, final_value, 0.0)
        done = terminated | truncated
        taken = done & rs.sample_armed & (rs.sampled < sample_quota)
        transition = Transition(obs=rs.obs, start=rs.start, action=action, log_prob=log_prob, value=value,
                                reward=reward, done=done)
        stats = {
            "episodes": done.sum(), "successes": (info["success"] & done).sum(),
            "collisions": (info["collision"] & done).sum(), "timeouts": (info["timeout"] & done).sum(),
            "return_sum": jnp.where(done, info["episode_return"], 0.0).sum(),
            "length_sum": jnp.where(done, info["episode_length"], 0).sum(),
            **{f"reward_{t}": info["reward_terms"][t].sum() for t in TERMS},
            "replans": info["replanned"].sum(),
            "sample_episodes": taken.sum(), "sample_successes": (taken & info["success"]).sum(),
        }
        next_rs = RolloutState(env_state=env_state, obs=obs, start=done, carry=carry,
                               sample_armed=rs.sample_armed | done, sampled=rs.sampled + taken)
        return next_rs, (transition, stats)

    state, (transitions, stats) = jax.lax.scan(one_step, state, jax.random.split(key, cfg.rollout_steps))
    _, _, _, last_value = network.apply(net_params, state.carry, state.obs, state.start, net_hyper)
    return state, transitions, last_value, jax.tree_util.tree_map(jnp.sum, stats)


def gae(rewards: jax.Array, values: jax.Array, dones: jax.Array, last_value: jax.Array, gamma,
        lam) -> tuple[jax.Array, jax.Array]:
    """(advantages, value targets), both f32[T, N]. `dones[t]` cuts the trace after step t."""

    def step(carry, x):
        next_advantage, next_value = carry
        reward, value, done = x
        keep = 1.0 - done.astype(jnp.float32)
        delta = reward + gamma * next_value * keep - value
        advantage = delta + gamma * lam * keep * next_advantage
        return (advantage, value), advantage

    _, advantages = jax.lax.scan(step, (jnp.zeros_like(last_value), last_value), (rewards, values, dones),
                                 reverse=True)
    return advantages, advantages + values


def sequence_forward(network: ActorCritic, net_params: Any, net_hyper: NetworkHyper, carry: LSTMCarry,
                     obs: jax.Array, start: jax.Array):
    """Replay [T, B] observations through the policy: (action mean [T, B, 2], log std, values [T, B])."""
    features = network.apply(net_params, obs, net_hyper, method=ActorCritic.encode)  # one big matrix product

    def step(c, x):
        f, s = x
        return network.apply(net_params, c, f, s, method=ActorCritic.core)

    _, hidden = jax.lax.scan(step, carry, (features, start))
    return network.apply(net_params, hidden, method=ActorCritic.heads)


def ppo_loss(network: ActorCritic, net_params: Any, net_hyper: NetworkHyper, carry: LSTMCarry, batch: Transition,
             advantages: jax.Array, targets: jax.Array, hp: PPOHyper,
             axis_name: str | None = None) -> tuple[jax.Array, dict[str, jax.Array]]:
    """Clipped-surrogate PPO loss of one minibatch of sequences, and its parts (advantages are
    normalised with the statistics of the whole minibatch, over every device of `axis_name`)."""
    mean, log_std, value = sequence_forward(network, net_params, net_hyper, carry, batch.obs, batch.start)
    log_prob = networks.gaussian_log_prob(batch.action, mean, log_std)
    log_ratio = log_prob - batch.log_prob
    ratio = jnp.exp(log_ratio)
    mean_adv = advantages.mean() if axis_name is None else jax.lax.pmean(advantages.mean(), axis_name)
    var = jnp.mean((advantages - mean_adv) ** 2)
    var = var if axis_name is None else jax.lax.pmean(var, axis_name)
    # Switched through the two scalars (off: (a - 0) / 1 = a exactly), so that switched on the program
    # computes the very expression it did when the switch was compiled in (a select of the whole arrays
    # is fused differently and changes the last bits).
    shift = jnp.where(hp.normalize_advantages, mean_adv, 0.0)
    scale = jnp.where(hp.normalize_advantages, jnp.sqrt(var) + 1e-8, 1.0)
    advantages = (advantages - shift) / scale
    clipped = jnp.clip(ratio, 1.0 - hp.clip_epsilon, 1.0 + hp.clip_epsilon)
    policy_loss = -jnp.mean(jnp.minimum(ratio * advantages, clipped * advantages))
    value_loss = 0.5 * jnp.mean((value - targets) ** 2)
    entropy = jnp.mean(networks.gaussian_entropy(log_std))
    total = policy_loss + hp.value_coef * value_loss - hp.entropy_coef * entropy
    parts = {"policy_loss": policy_loss, "value_loss": value_loss, "entropy": entropy,
             "approx_kl": jnp.mean((ratio - 1.0) - log_ratio),
             "clip_fraction": jnp.mean(jnp.abs(ratio - 1.0) > hp.clip_epsilon)}
    return total, parts


def make_optimizer(cfg: PPOConfig, num_updates: int) -> optax.GradientTransformation:
    """Adam after global-norm clipping. The clipping norm, Adam's epsilon and a constant learning rate
    live in the optimizer state (`optax.inject_hyperparams`), not in the program, so changing them does
    not recompile. With `anneal_learning_rate` the learning rate is instead a linear decay to 0 over
    `num_updates` x epochs x minibatches optimizer steps, computed in the program from the step count
    (the stored `learning_rate` is then overwritten each step)."""
    steps_per_update = cfg.epochs * cfg.num_minibatches
    lr = (optax.linear_schedule(cfg.learning_rate, 0.0, num_updates * steps_per_update)
          if cfg.anneal_learning_rate else cfg.learning_rate)

    def chain(learning_rate, max_grad_norm, adam_eps):
        return optax.chain(optax.clip_by_global_norm(max_grad_norm), optax.adam(learning_rate, eps=adam_eps))

    return optax.inject_hyperparams(chain)(learning_rate=lr, max_grad_norm=cfg.max_grad_norm, adam_eps=cfg.adam_eps)


def _per_device(tree: Any, axis_name: str) -> Any:
    """`tree` marked as varying over `axis_name` inside shard_map (no data moves)."""
    if hasattr(jax.lax, "pcast"):
        return jax.lax.pcast(tree, axis_name, to="varying")
    return jax.lax.pvary(tree, axis_name)  # older jax: the same operation under its former name


def update_epochs(network: ActorCritic, optimizer: optax.GradientTransformation, net_params: Any,
                  net_hyper: NetworkHyper, opt_state: Any, initial_carry: LSTMCarry, transitions: Transition,
                  advantages: jax.Array, targets: jax.Array, key: jax.Array, cfg: PPOConfig, hp: PPOHyper,
                  axis_name: str | None = None):
    """`cfg.epochs` passes of minibatch updates: (params, optimizer state, mean loss parts and mean
    `grad_norm`, the global norm of the device-averaged gradient before clipping).

    Minibatch j holds the environments j, j + M, j + 2M, ... (M = num_minibatches), in a random order
    of minibatches every epoch. Strided sets split evenly over devices, so the update is the same
    however the environments are sharded; gradients are averaged over `axis_name` (the devices)."""
    num_envs = transitions.reward.shape[1]
    per_batch = num_envs // cfg.num_minibatches
    members = jnp.arange(num_envs).reshape(per_batch, cfg.num_minibatches).T  # [M, B]: strided sets
    grad_fn = jax.value_and_grad(lambda p, *a: ppo_loss(network, p, net_hyper, *a, hp, axis_name), has_aux=True)

    def minibatch_step(carry, idx):
        params, opt = carry

        def take_env(x):  # [T, N, ...] -> [T, B, ...]: whole sequences of the minibatch's environments
            return jnp.take(x, idx, axis=1)

        batch = jax.tree_util.tree_map(take_env, transitions)
        mb_carry = jax.tree_util.tree_map(lambda x: x[idx], initial_carry)
        if axis_name is None:
            (loss, parts), grads = grad_fn(params, mb_carry, batch, take_env(advantages), take_env(targets))
        else:
            # Differentiate with respect to a per-device ("varying") copy of the replicated parameters and
            # average once. Differentiating the replicated parameters themselves makes shard_map sum the
            # devices' gradients (the transpose of its implicit broadcast), and inside the LSTM's scan it
            # does so at every step: the gradient came out num_devices times too large, and the update
            # spent half its time in those all-reduces.
            local = _per_device(params, axis_name)
            (loss, parts), grads = grad_fn(local, mb_carry, batch, take_env(advantages), take_env(targets))
            grads = jax.lax.pmean(grads, axis_name)
        updates, opt = optimizer.update(grads, opt, params)
        params = optax.apply_updates(params, updates)
        return (params, opt), {"loss": loss, **parts, "grad_norm": optax.tree_utils.tree_norm(grads)}

    def epoch(carry, epoch_key):
        return jax.lax.scan(minibatch_step, carry, members[jax.random.permutation(epoch_key, cfg.num_minibatches)])

    (net_params, opt_state), parts = jax.lax.scan(epoch, (net_params, opt_state), jax.random.split(key, cfg.epochs))
    parts = jax.tree_util.tree_map(jnp.mean, parts)
    if axis_name is not None:
        parts = jax.lax.pmean(parts, axis_name)
    return net_params, opt_state, parts
