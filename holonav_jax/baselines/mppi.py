"""MPPI (labelled "MPPI (MPC)"): a sampling model-predictive controller, jitted and vmappable.

The paper's MPC baseline was Rösmann's gradient-based time-optimal MPC; MPPI (Williams et al. 2016/17,
Nav2's MPC-family controller) is the sampling member of that family and vectorises. Per control step:
K perturbations of the nominal control sequence U (H x 2), rolled out with the robot's exact unicycle
step; the cost of rollout k is

    S_k = sum_t [ w_obstacle * repulsion(clearance) + w_collision * (clearance < r + margin)
                  + w_path * distance to the global plan ] + w_goal * |x_H - local goal|
          + gamma * sum_t U_t^T Sigma^-1 eps_t

and U <- U + sum_k softmax(-(S - min S) / lambda)_k eps_k; the first control is applied and U is
shifted by one step (warm start). Obstacles are the current scan's hit points and the known map, held
static over the horizon (like a costmap-based ROS controller). Defaults follow the Nav2 MPPI README
and reference/baselines-metrics.md Sec. 2.4, with K and H sized for a CPU.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp

from holonav_jax import robot as robot_lib
from holonav_jax.baselines import common
from holonav_jax.env import EnvParams, EnvState, NavEnv


@dataclasses.dataclass(frozen=True)
class MPPIConfig:
    samples: int = 256  # K (Nav2: 1000)
    horizon: int = 20  # H steps of the environment's dt (2 s)
    v_std: float = 0.2  # m/s, Nav2 vx_std
    omega_std: float = 0.4  # rad/s, Nav2 wz_std
    temperature: float = 0.3  # lambda, Nav2
    gamma: float = 0.015  # control-cost trade-off, Nav2
    w_goal: float = 5.0  # terminal distance to the local goal (Nav2 goal critic weight)
    w_path: float = 1.0  # running distance to the plan, per step
    w_obstacle: float = 1.5  # repulsion, Nav2 obstacles critic
    w_collision: float = 10000.0  # per point inside robot radius + margin, Nav2 collision_cost
    collision_margin: float = 0.10  # m, Nav2
    inflation_radius: float = 0.55  # m, costmap_2d default
    cost_scaling_factor: float = 10.0  # costmap_2d default
    local_goal_distance: float = 3.0  # m along the plan (~ the horizon's reach)
    seed: int = 0


class MPPIState(NamedTuple):
    nominal: jax.Array  # f32[H, 2] the warm-started control sequence
    key: jax.Array


def make(env: NavEnv, cfg: MPPIConfig = MPPIConfig()):
    """(prepare, init, act) of the MPPI planner for `env` (see `evaluate.Policy`)."""
    rc = env.config.robot
    low = jnp.array([rc.v_min, -rc.omega_max])
    high = jnp.array([rc.v_max, rc.omega_max])
    std = jnp.array([cfg.v_std, cfg.omega_std])

    def init(batch: int) -> MPPIState:
        keys = jax.random.split(jax.random.PRNGKey(cfg.seed), batch)
        return MPPIState(nominal=jnp.zeros((batch, cfg.horizon, 2)), key=keys)

    def rollout(pose, controls):  # [H, 2] -> positions [H, 2]
        def step(p, u):
            p = robot_lib.integrate(p, u, rc.dt)
            return p, p[:2]
        return jax.lax.scan(step, pose, controls)[1]

    def act(ctx: common.Context, st: MPPIState, obs: jax.Array, state: EnvState, params: EnvParams):
        key, k_noise = jax.random.split(st.key)
        scan = obs[: env.config.laser.num_beams]
        view = common.local_view(env, params, state, scan, cfg.local_goal_distance)
        eps = std * jax.random.normal(k_noise, (cfg.samples, cfg.horizon, 2))
        controls = jnp.clip(st.nominal + eps, low, high)
        eps = controls - st.nominal  # the perturbation actually applied
        positions = jax.vmap(lambda u: rollout(state.pose, u))(controls)  # [K, H, 2]
        clearance = common.obstacle_distance(ctx, env, state.level_id, view, positions)
        repulsion = jnp.where(clearance < cfg.inflation_radius,
                              jnp.exp(-cfg.cost_scaling_factor * (clearance - rc.radius)), 0.0)
        running = (cfg.w_obstacle * repulsion
                   + cfg.w_collision * (clearance < rc.radius + cfg.collision_margin)
                   + cfg.w_path * common.path_distance(view, positions))
        terminal = cfg.w_goal * jnp.linalg.norm(positions[:, -1] - view.local_goal, axis=-1)
        control_cost = cfg.gamma * jnp.sum(st.nominal[None] * eps / std**2, axis=(1, 2))
        cost = jnp.sum(running, axis=1) + terminal + control_cost
        weights = jax.nn.softmax(-(cost - jnp.min(cost)) / cfg.temperature)
        nominal = jnp.clip(st.nominal + jnp.einsum("k,khc->hc", weights, eps), low, high)
        action = nominal[0]
        shifted = jnp.concatenate([nominal[1:], nominal[-1:]], axis=0)
        return action, MPPIState(nominal=shifted, key=key)

    return common.prepare, init, act
