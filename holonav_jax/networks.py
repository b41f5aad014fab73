"""The recurrent actor-critic (flax linen): scan encoder -> join the planner features -> LSTM -> heads.

The scan encoder is a stack of *non-overlapping* 1-D convolutions: each layer groups `g` neighbouring
beams (or feature vectors) and applies one dense layer to the group. That is a convolution with
kernel = stride = g, written as a reshape and a matrix product, because XLA's CPU convolutions (and
their gradients) are slow while matrix products are fast (DESIGN.md, performance principle 3;
`experiments/bench_train.py` measures the whole update). Only the input layer differs between the six
agents: their planner features have different lengths.

Actions are Gaussian in a normalised space (-1..1 covers the robot's limits, see `to_command`); the
standard deviation is a state-independent learned parameter.

The network's one number, the scale its distances are divided by, is an argument of the step and of `encode`
(`NetworkHyper`, kept in the training state), not a module attribute, so that changing it does not
recompile the training program.
"""

from __future__ import annotations

from typing import NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp

from holonav_jax import observations
from holonav_jax.train_config import NetworkConfig

LSTMCarry = tuple[jax.Array, jax.Array]  # (cell, hidden), each f32[..., lstm_size]


class NetworkHyper(NamedTuple):
    """The network's numbers as arrays (in the training state: changing one does not recompile)."""

    distance_scale: jax.Array  # f32 m: rho and the plan length are divided by it before the network

    @classmethod
    def from_config(cls, cfg: NetworkConfig) -> "NetworkHyper":
        return cls(distance_scale=jnp.asarray(cfg.distance_scale, jnp.float32))


def preprocess(obs: jax.Array, agent: int, num_beams: int, num_waypoints: int, max_range: float,
               distance_scale: float | jax.Array) -> tuple[jax.Array, jax.Array]:
    """(scan f32[..., num_beams] in 0..1, planner features f32[..., F]) from a raw observation.

    Every (rho, phi) point becomes (rho / distance_scale, cos phi, sin phi) so the bearing has no jump at
    +-pi; the plan length is divided by `distance_scale`.
    """
    # Times the reciprocal, as XLA computes a division by a constant: the same bits as when the scale was
    # compiled in.
    per_metre = 1.0 / jnp.asarray(distance_scale, jnp.float32)
    parts, scan = [], None
    for name, idx in observations.layout(agent, num_beams, num_waypoints).items():
        block = obs[..., idx]
        if name == "scan":
            scan = block / max_range
        elif name == "plan_length":
            parts.append(block * per_metre)
        else:
            pairs = block.reshape(*block.shape[:-1], -1, 2)
            rho, phi = pairs[..., 0], pairs[..., 1]
            feats = jnp.stack([rho * per_metre, jnp.cos(phi), jnp.sin(phi)], axis=-1)
            parts.append(feats.reshape(*block.shape[:-1], -1))
    return scan, jnp.concatenate(parts, axis=-1)


class ScanEncoder(nn.Module):
    """f32[..., B] scan -> f32[..., features]: non-overlapping 1-D convolutions (kernel = stride = group).

    `kind="dense"` writes each layer as reshape + matrix product (fast on a CPU); `kind="conv"` uses
    `nn.Conv` for the same function (for comparison: `experiments/bench_train.py network.scan_encoder=conv`).
    """

    groups: tuple[int, ...]
    channels: tuple[int, ...]
    features: int
    kind: str = "dense"

    @nn.compact
    def __call__(self, scan: jax.Array) -> jax.Array:
        x = scan[..., None]  # [..., B, 1]
        for i, (group, channels) in enumerate(zip(self.groups, self.channels)):
            if self.kind == "conv":
                batch = x.shape[:-2]
                y = nn.Conv(channels, kernel_size=(group,), strides=(group,), padding="VALID", name=f"conv{i}")(
                    x.reshape(-1, *x.shape[-2:]))
                x = nn.relu(y.reshape(*batch, *y.shape[-2:]))
            else:
                x = x.reshape(*x.shape[:-2], x.shape[-2] // group, group * x.shape[-1])
                x = nn.relu(nn.Dense(channels, name=f"conv{i}")(x))
        x = x.reshape(*x.shape[:-2], -1)
        return nn.relu(nn.Dense(self.features, name="dense")(x))


class ActorCritic(nn.Module):
    """One step of the recurrent policy; `encode` / `core` / `heads` let PPO batch the sequence. `hyper`
    (`NetworkHyper`) is an argument of `encode` and of the whole step: the module reads its sizes from
    `config`, never `config.distance_scale`."""

    config: NetworkConfig
    agent: int
    num_beams: int
    num_waypoints: int
    max_range: float
    action_dim: int = 2

    def setup(self):
        c = self.config
        self.scan_encoder = ScanEncoder(tuple(c.scan_groups), tuple(c.scan_channels), c.scan_features,
                                        c.scan_encoder)
        self.joint = nn.Dense(c.joint_features)
        self.lstm = nn.OptimizedLSTMCell(c.lstm_size)
        self.actor_hidden = nn.Dense(c.head_size)
        self.actor_mean = nn.Dense(self.action_dim, kernel_init=nn.initializers.orthogonal(c.actor_init_scale))
        self.critic_hidden = nn.Dense(c.head_size)
        self.critic_out = nn.Dense(1, kernel_init=nn.initializers.orthogonal(c.critic_init_scale))
        self.log_std = self.param("log_std", nn.initializers.constant(c.initial_log_std), (self.action_dim,))

    def encode(self, obs: jax.Array, hyper: NetworkHyper) -> jax.Array:
        """f32[..., joint_features]: scan features joined with the planner features."""
        scan, rest = preprocess(obs, self.agent, self.num_beams, self.num_waypoints, self.max_range,
                                hyper.distance_scale)
        return nn.relu(self.joint(jnp.concatenate([self.scan_encoder(scan), rest], axis=-1)))

    def core(self, carry: LSTMCarry, features: jax.Array, reset: jax.Array) -> tuple[LSTMCarry, jax.Array]:
        """One LSTM step; `reset` (bool[...]) zeroes the carry first (an episode starts at this step)."""
        carry = jax.tree_util.tree_map(lambda x: jnp.where(reset[..., None], 0.0, x), carry)
        return self.lstm(carry, features)

    def heads(self, hidden: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
        """(action mean f32[..., 2], log std f32[2], value f32[...])."""
        mean = self.actor_mean(nn.relu(self.actor_hidden(hidden)))
        value = self.critic_out(nn.relu(self.critic_hidden(hidden)))[..., 0]
        return mean, self.log_std, value

    def __call__(self, carry: LSTMCarry, obs: jax.Array, reset: jax.Array, hyper: NetworkHyper):
        """One step: (carry, action mean, log std, value)."""
        carry, hidden = self.core(carry, self.encode(obs, hyper), reset)
        return (carry, *self.heads(hidden))


def initial_carry(config: NetworkConfig, batch_shape: tuple[int, ...]) -> LSTMCarry:
    """The LSTM's (cell, hidden) state at an episode start: zeros, f32[*batch_shape, lstm_size] each."""
    zeros = jnp.zeros((*batch_shape, config.lstm_size), jnp.float32)
    return zeros, zeros


def make_network(config: NetworkConfig, env_config) -> ActorCritic:
    """The actor-critic for the agent of `env_config` (its observation layout, beams and waypoints)."""
    return ActorCritic(config=config, agent=env_config.agent, num_beams=env_config.laser.num_beams,
                       num_waypoints=env_config.plan.num_waypoints, max_range=env_config.laser.max_range)


def gaussian_log_prob(x: jax.Array, mean: jax.Array, log_std: jax.Array) -> jax.Array:
    """Sum over the last axis of the diagonal Gaussian's log density."""
    z = (x - mean) * jnp.exp(-log_std)
    return jnp.sum(-0.5 * z**2 - log_std - 0.5 * jnp.log(2 * jnp.pi), axis=-1)


def gaussian_entropy(log_std: jax.Array) -> jax.Array:
    """Entropy (nats) of a diagonal Gaussian with `log_std` [..., A], summed over the A action dimensions."""
    return jnp.sum(log_std + 0.5 * jnp.log(2 * jnp.pi * jnp.e), axis=-1)


def to_command(action: jax.Array, low: jax.Array, high: jax.Array) -> jax.Array:
    """Normalised action (-1..1 spans the limits; the environment clips beyond) -> (v, omega)."""
    return low + (action + 1.0) * 0.5 * (high - low)
