"""The jitted training program: state, one update, a chunk of K updates, sharding and seeds.

    TrainState --update--> TrainState: rollout -> GAE -> PPO epochs -> statistics -> curriculum ->
    pool renewal (a few levels refreshed, or at a stage switch the whole pool rebuilt, in one loop) ->
    every episode restarted after a switch.

`make_chunk` wraps `update` in `lax.scan` (K updates), `vmap` over seeds and `shard_map`
over devices (axis "env": environments split, parameters and level pool replicated, gradients and
statistics averaged) and jits it. `train.py` is the thin host loop around it.
"""

from __future__ import annotations

import collections
import dataclasses
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from holonav_jax import curriculum, level_pool, networks, ppo
from holonav_jax import env as env_lib
from holonav_jax.checkpoint import leaf_name
from holonav_jax.curriculum import CurriculumState
from holonav_jax.env import EnvParams, NavEnv
from holonav_jax.ppo import RolloutState
from holonav_jax.train_config import RUN_BOOKKEEPING, TrainConfig

ENV_AXIS = "env"

SHARED_PROGRAMS_KEPT = 16  # jitted programs `_shared` keeps, the least recently used dropped first


class Hyper(NamedTuple):
    """Training numbers kept in the state rather than compiled in (the learning rate and gradient clip
    are in the optimizer state)."""

    ppo: ppo.PPOHyper
    curriculum: curriculum.CurriculumParams
    network: networks.NetworkHyper


class TrainState(NamedTuple):
    """Everything one seed's training needs; a checkpoint saves exactly this."""

    params: Any  # network parameters
    opt_state: Any  # Adam state
    rollout: RolloutState  # environments, last observations, LSTM carries (sharded over devices)
    env_params: EnvParams  # stage, level pool, reward weights, ...
    curriculum: CurriculumState
    hyper: Hyper
    key: jax.Array
    update: jax.Array  # int32 updates done


class Program(NamedTuple):
    cfg: TrainConfig
    env: NavEnv
    network: networks.ActorCritic
    optimizer: Any
    mesh: Mesh


def program_key(cfg: TrainConfig) -> TrainConfig:
    """`cfg` with its bookkeeping settings (`RUN_BOOKKEEPING`) at their defaults: configs with one key
    compile to the same programs. The run's length stays where annealing compiles it into the learning
    rate's schedule."""
    defaults = TrainConfig()
    kept = {"total_steps"} if cfg.ppo.anneal_learning_rate else set()
    return dataclasses.replace(cfg, **{name: getattr(defaults, name) for name in RUN_BOOKKEEPING if name not in kept})


_SHARED: collections.OrderedDict[Any, Any] = collections.OrderedDict()


def _shared(kind: str, prog: Program, example: Any, build: Callable[[], Any]) -> Any:
    """The jitted program `build()` makes for `prog` and states shaped like `example`, made once per
    process for all programs of one `program_key`, mesh and state signature. A second run in the
    process (a sweep in a notebook, the tests) then neither traces nor lowers it again: jit's own caches
    hold that work per function object, and a fresh closure is a new one. The program kept closes over the
    first such `prog`, which differs from a later one in bookkeeping only."""
    leaves, tree = jax.tree_util.tree_flatten(example)
    signature = (tree, tuple((np.shape(x), jnp.result_type(x)) for x in leaves))
    key = (kind, program_key(prog.cfg), prog.mesh, signature)
    if key in _SHARED:
        _SHARED.move_to_end(key)
    else:
        _SHARED[key] = build()
        while len(_SHARED) > SHARED_PROGRAMS_KEPT:
            _SHARED.popitem(last=False)
    return _SHARED[key]


def make_program(cfg: TrainConfig) -> Program:
    """What the compiled programs of `cfg` close over: the environment, network, optimizer and device mesh
    (everything else of `cfg` reaches them as numbers of the state, `init_numbers`)."""
    env = NavEnv(cfg.resolved_env())
    network = networks.make_network(cfg.network, env.config)
    optimizer = ppo.make_optimizer(cfg.ppo, cfg.num_updates)
    mesh = Mesh(np.asarray(jax.devices()), (ENV_AXIS,))
    return Program(cfg, env, network, optimizer, mesh)


def _local_env_ids(cfg: TrainConfig, device_index) -> jax.Array:
    local = cfg.num_envs // jax.device_count()
    return device_index * local + jnp.arange(local)


class InitNumbers(NamedTuple):
    """The config's numbers in the initial state, passed to the jitted init as arguments rather than baked
    in as constants, so that a run with another learning rate, reward weight or threshold reuses the
    compiled init (as it reuses the chunk, which reads them from the state)."""

    env_params: EnvParams  # without a pool
    hyper: Hyper
    optimizer: Any  # the optimizer's injected hyperparameters (learning rate, gradient clip)


def init_numbers(prog: Program) -> InitNumbers:
    """The config's numbers of `prog` as concrete arrays (computed outside jit), for `init_seed`."""
    cfg = prog.cfg
    env_params = prog.env.params_without_pool()._replace(pool_reserve=jnp.int32(cfg.pool_reserve()))
    hyper = Hyper(ppo=ppo.PPOHyper.from_config(cfg.ppo),
                  curriculum=curriculum.CurriculumParams.from_config(cfg.curriculum),
                  network=networks.NetworkHyper.from_config(cfg.network))
    return InitNumbers(env_params=env_params, hyper=hyper, optimizer=prog.optimizer.init({}).hyperparams)


def _split_init_key(key: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
    """A seed key's (pool, network, environments, training) keys."""
    k_pool, k_net, k_env, key = jax.random.split(key, 4)
    return k_pool, k_net, k_env, key


def build_pools(prog: Program, keys: jax.Array) -> level_pool.LevelPool:
    """The initial level pool of every seed (stacked over seeds), of `curriculum.start_stage`.

    Built outside the jitted init by the environment's compiled pool builder (`env.pool_builder`), one
    seed at a time: that program depends on neither the seed count, nor the devices, nor the training
    numbers, so runs that differ in those (and the environment's own tests) share it through the XLA
    cache, where an init holding its own copy of level generation would compile it again."""
    builder = env_lib.pool_builder(prog.env.config)
    numbers = env_lib.level_numbers(prog.env.params_without_pool())
    stage = jnp.int32(prog.cfg.curriculum.start_stage)
    pools = [builder(_split_init_key(key)[0], numbers, stage) for key in keys]
    return jax.tree_util.tree_map(lambda *seeds: jnp.stack(seeds), *pools)


def init_seed(prog: Program, key: jax.Array, pool: level_pool.LevelPool, numbers: InitNumbers) -> TrainState:
    """One seed's initial state (all environments, unsharded) around its level pool. Jittable; mapped
    over seeds by `init_program`."""
    cfg, env = prog.cfg, prog.env
    _, k_net, k_env, key = _split_init_key(key)
    env_params = numbers.env_params._replace(stage=pool.levels.stage[0], pool=pool)
    rollout = ppo.initial_rollout_state(env, env_params, cfg.network, k_env, jnp.arange(cfg.num_envs))
    params = prog.network.init(k_net, networks.initial_carry(cfg.network, (1,)), rollout.obs[:1], rollout.start[:1],
                               numbers.hyper.network)
    opt_state = prog.optimizer.init(params)._replace(hyperparams=numbers.optimizer)
    return TrainState(params=params, opt_state=opt_state, rollout=rollout, env_params=env_params,
                      curriculum=curriculum.initial_state(), hyper=numbers.hyper, key=key, update=jnp.int32(0))


def _stacked_numbers(prog: Program, seeds: int) -> InitNumbers:
    """The config's numbers of `prog` with a leading axis of `seeds` (the environment's without the
    pool and the stage, which are drawn and learnt, not configured)."""
    numbers = init_numbers(prog)
    numbers = numbers._replace(env_params=numbers.env_params._replace(pool=None, stage=None))
    return jax.tree_util.tree_map(lambda x: jnp.broadcast_to(jnp.asarray(x), (seeds, *jnp.shape(x))), numbers)


def number_leaves(prog: Program, seeds: int) -> dict[str, jax.Array]:
    """Every config number of the training state of `seeds` seeds, by the dotted name a checkpoint
    gives the leaf (`env_params.map.door_width`, `opt_state.hyperparams.learning_rate`, ...): what
    `checkpoint.Store.restore` fills into a checkpoint written before some of them joined the state."""
    numbers = _stacked_numbers(prog, seeds)
    trees = {"env_params": numbers.env_params, "opt_state": {"hyperparams": numbers.optimizer},
             "hyper": numbers.hyper}
    return {leaf_name(path): x for path, x in jax.tree_util.tree_leaves_with_path(trees)}


def adopt_numbers(prog: Program, state: TrainState) -> TrainState:
    """`state` (stacked over seeds, e.g. restored from another run's checkpoint) with `prog`'s config
    numbers in place of its own: the environment's numbers (stage table, rewards, robot limits, map and
    crowd settings, episode length, plan settings, pool reserve), the PPO and curriculum numbers, the
    network's input scale and the optimizer's learning rate, gradient clip and epsilon. Everything learnt
    or drawn stays: parameters, Adam moments and count, environments, LSTM carries, the stage, the level
    pool (its levels are replaced by the new table and map settings only as `curriculum.refresh_levels`
    renews them, and all at the next stage switch), the curriculum's sample, the random key and the update
    count. With the config that wrote `state`, returns it unchanged."""
    numbers = _stacked_numbers(prog, state.update.shape[0])
    env_params = numbers.env_params._replace(stage=state.env_params.stage, pool=state.env_params.pool)
    opt_state = state.opt_state._replace(hyperparams=numbers.optimizer)
    adopted = state._replace(env_params=env_params, opt_state=opt_state, hyper=numbers.hyper)
    want = jax.tree_util.tree_map(lambda x: (x.shape, x.dtype), state)
    got = jax.tree_util.tree_map(lambda x: (x.shape, x.dtype), adopted)
    if got != want:  # a config number of another dtype would change the compiled chunk's signature
        raise ValueError("the config's numbers do not have the training state's shapes and dtypes")
    return jax.device_put(adopted, state_shardings(prog, adopted))


def reseed(prog: Program, state: TrainState, stream: int) -> TrainState:
    """`state` (stacked over seeds) with each seed's random key folded with `stream`, so that training on
    from it draws other rollouts, minibatches and levels than the same state with its own key; everything
    else unchanged. Stream 0 returns `state` as it is (its own key)."""
    if not stream:
        return state
    keys = jax.vmap(jax.random.fold_in, in_axes=(0, None))(state.key, jnp.uint32(stream))
    return jax.device_put(state._replace(key=keys), state_shardings(prog, state))


def _all_finite(tree) -> jax.Array:
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in jax.tree_util.tree_leaves(tree)]))


def update(prog: Program, ts: TrainState) -> tuple[TrainState, dict[str, jax.Array], jax.Array]:
    """One PPO update of one seed on this device's environments (inside shard_map and the seed vmap):
    (state, metrics, the key of this update's pool refresh). The pool is renewed after it (`renew_pool`)."""
    cfg, env, network = prog.cfg, prog.env, prog.network
    key, k_roll, k_epochs, k_pool = jax.random.split(ts.key, 4)
    env_ids = _local_env_ids(cfg, jax.lax.axis_index(ENV_AXIS))

    quota = curriculum.sample_quota(ts.hyper.curriculum, cfg.num_envs)
    rollout, traj, last_value, stats = ppo.rollout(env, network, ts.params, ts.hyper.network, ts.env_params,
                                                   ts.rollout, k_roll, env_ids, cfg.ppo, ts.hyper.ppo, quota)
    advantages, targets = ppo.gae(traj.reward, traj.value, traj.done, last_value, ts.hyper.ppo.gamma,
                                  ts.hyper.ppo.gae_lambda)
    params, opt_state, losses = ppo.update_epochs(network, prog.optimizer, ts.params, ts.hyper.network,
                                                  ts.opt_state, ts.rollout.carry, traj, advantages, targets, k_epochs,
                                                  cfg.ppo, ts.hyper.ppo, axis_name=ENV_AXIS)
    stats = jax.lax.psum(stats, ENV_AXIS)

    stage = ts.env_params.stage
    cur, next_stage, decided = curriculum.decide(ts.curriculum, stage, stats["sample_episodes"],
                                                 stats["sample_successes"], ts.hyper.curriculum, cfg.num_envs)
    # A new sample: episodes running now started before the decision and do not count; those that
    # start with the next rollout (`start`) do.
    rollout = rollout._replace(sample_armed=jnp.where(decided, rollout.start, rollout.sample_armed),
                               sampled=jnp.where(decided, 0, rollout.sampled))
    metrics = {**stats, **losses, "stage": stage, "next_stage": next_stage,
               "finite": _all_finite(params) & jnp.isfinite(losses["loss"])}
    new = ts._replace(params=params, opt_state=opt_state, rollout=rollout, curriculum=cur, key=key,
                      update=ts.update + 1)
    return new, metrics, k_pool


def switch_keys(key: jax.Array) -> jax.Array:
    """A seed's keys at a stage switch, `[3, 2]`: its next key, the pool rebuild's, the restart's."""
    return jax.random.split(key, 3)


def renew_pool(prog: Program, ts: TrainState, refresh_key: jax.Array, switched: jax.Array,
               next_stage: jax.Array) -> tuple[TrainState, jax.Array]:
    """One seed's pool after an update: `curriculum.refresh_levels` fresh levels of its stage (round
    robin), or at a stage switch the whole pool rebuilt for `next_stage`. Both go through one
    `level_pool.replace_levels` loop, so the program holds a single copy of level generation.
    Returns (state, the key that restarts the episodes of a switched seed)."""
    cfg, env_params = prog.cfg, ts.env_params
    size, count = cfg.env.pool_size, cfg.curriculum.refresh_levels
    key, k_rebuild, k_restart = switch_keys(ts.key)
    rebuild_keys = jax.random.split(k_rebuild, size)
    refresh_keys = jnp.concatenate([jax.random.split(refresh_key, count), rebuild_keys[count:]])  # padding unused
    pool = level_pool.replace_levels(
        env_params.pool, jnp.where(switched, rebuild_keys, refresh_keys), jnp.where(switched, size, count),
        jnp.where(switched, 0, env_params.pool.cursor), prog.env.config, env_lib.level_numbers(env_params),
        jnp.where(switched, next_stage, env_params.stage), batch=count or min(size, level_pool.GENERATION_BATCH))
    env_params = env_params._replace(pool=pool, stage=jnp.where(switched, next_stage, env_params.stage))
    return ts._replace(env_params=env_params, key=jnp.where(switched, key, ts.key)), k_restart


def _over_seeds(fn):
    """`jax.vmap(fn)` over the leading seed axis; with a single seed, `fn` on that seed's slice.

    One seed (the default) skips the vmap: batching the many while loops of level generation and the
    laser would make tracing and compiling slower and wrap every loop in selects for a batch of one."""
    def one_seed(*args):
        out = fn(*jax.tree_util.tree_map(lambda x: x[0], args))
        return jax.tree_util.tree_map(lambda x: x[None], out)

    def mapped(*args):
        seeds = jax.tree_util.tree_leaves(args)[0].shape[0]
        return one_seed(*args) if seeds == 1 else jax.vmap(fn)(*args)
    return mapped


def update_seeds(prog: Program, ts: TrainState) -> tuple[TrainState, dict[str, jax.Array]]:
    """One update of every seed (leading axis S), its pool renewal, and the restart of every episode of
    the seeds that switched stage.

    Restarting is costly, so it runs only when some seed switches: under the seed vmap a cond on a
    per-seed flag would become a select and restart every update.
    """
    ts, metrics, refresh_keys = _over_seeds(lambda s: update(prog, s))(ts)
    switched = metrics["next_stage"] != metrics["stage"]
    ts, restart_keys = _over_seeds(lambda s, k, sw, st: renew_pool(prog, s, k, sw, st))(
        ts, refresh_keys, switched, metrics["next_stage"])
    metrics["invalid_levels"] = jnp.sum(~ts.env_params.pool.levels.valid, axis=1)
    return _restart_switched(prog, ts, switched, restart_keys), metrics


def _per_seed_where(flags: jax.Array, new, old):
    """Per seed (leading axis), `new` where `flags` is set, else `old` (trees of the same structure)."""
    return jax.tree_util.tree_map(lambda a, b: jnp.where(flags.reshape(flags.shape + (1,) * (a.ndim - 1)), a, b),
                                  new, old)


def _restart_switched(prog: Program, ts: TrainState, switched: jax.Array, restart_keys: jax.Array) -> TrainState:
    """`ts` with every episode of the seeds that `switched` restarted (fresh environments on their new
    pool, zero LSTM carries, an armed sample); the other seeds' rollouts unchanged."""
    def restart(ts):
        return ts._replace(rollout=_per_seed_where(switched, _fresh_rollouts(prog, ts, restart_keys), ts.rollout))

    return jax.lax.cond(jnp.any(switched), restart, lambda ts: ts, ts)


def _fresh_rollouts(prog: Program, ts: TrainState, restart_keys: jax.Array) -> RolloutState:
    """Every seed's environments of this device (inside shard_map) restarted on the seed's pool: episode
    starts, zero LSTM carries, an armed sample."""
    env_ids = _local_env_ids(prog.cfg, jax.lax.axis_index(ENV_AXIS))
    return _over_seeds(lambda p, k: ppo.initial_rollout_state(prog.env, p, prog.cfg.network, k, env_ids))(
        ts.env_params, restart_keys)


def move_to_stage(prog: Program, ts: TrainState, pools: level_pool.LevelPool, stage: jax.Array) -> TrainState:
    """`ts` (stacked over seeds, inside shard_map) with every seed moved to `stage` as a curriculum
    switch moves it: `pools` (stacked over seeds: `stage_move_pools`) in place of the level pool, every
    episode restarted, the curriculum's sample begun anew, the key moved on as a switch moves it.
    Parameters, optimizer and update count stay."""
    key, _, restart_keys = jnp.moveaxis(jax.vmap(switch_keys)(ts.key), 1, 0)
    target = jnp.broadcast_to(stage, ts.env_params.stage.shape).astype(jnp.int32)
    moved = ts._replace(env_params=ts.env_params._replace(pool=pools, stage=target), key=key)
    moved = moved._replace(rollout=_fresh_rollouts(prog, moved, restart_keys))
    return moved._replace(curriculum=jax.tree_util.tree_map(jnp.zeros_like, moved.curriculum))


def stage_move_pools(prog: Program, ts: TrainState, stage: int) -> level_pool.LevelPool:
    """Every seed's new pool for a move to `stage` (stacked over seeds): the levels a curriculum switch of
    that seed would draw now (`renew_pool`'s rebuild keys), from the state's stage table and map settings.
    Made by the environment's compiled pool builder one seed at a time, as `build_pools` makes the first
    pools, so a move compiles no level generation of its own. The state's key and numbers are replicated,
    so every process reads them whole."""
    builder = env_lib.pool_builder(prog.env.config)
    keys = np.asarray(ts.key)
    numbers = jax.tree_util.tree_map(np.asarray, env_lib.level_numbers(ts.env_params))
    pools = [builder(switch_keys(keys[s])[1], jax.tree_util.tree_map(lambda x: x[s], numbers),
                     jnp.int32(stage)) for s in range(keys.shape[0])]
    return jax.tree_util.tree_map(lambda *seeds: jnp.stack(seeds), *pools)


def make_stage_move(prog: Program, example: TrainState):
    """`(TrainState, stage) -> TrainState`: every seed moved to `stage` (what `init_stage=` does at an
    init_from start). A seed already in `stage` is moved too, so numbers that `adopt_numbers` changed (a
    stage's map kind, say) make its levels at once rather than as `curriculum.refresh_levels` renews them.
    The pools come from `stage_move_pools`, the rest from one jitted program over all devices (the stage
    an argument, so it serves every stage). One per process for programs alike (`_shared`)."""
    def build():
        specs = state_specs(example)
        sharded = jax.shard_map(lambda ts, pools, stage: move_to_stage(prog, ts, pools, stage), mesh=prog.mesh,
                                in_specs=(specs, P(), P()), out_specs=specs)
        restart = jax.jit(sharded, out_shardings=state_shardings(prog, example))
        return lambda ts, stage: restart(ts, stage_move_pools(prog, ts, int(stage)), np.int32(stage))

    return _shared("stage move", prog, example, build)


def state_specs(state: TrainState) -> TrainState:
    """PartitionSpecs of a seed-stacked TrainState: environments split over devices, the rest replicated."""
    replicated = jax.tree_util.tree_map(lambda _: P(), state)
    return replicated._replace(rollout=jax.tree_util.tree_map(lambda _: P(None, ENV_AXIS), state.rollout))


def state_shardings(prog: Program, state: TrainState):
    return jax.tree_util.tree_map(lambda spec: NamedSharding(prog.mesh, spec), state_specs(state))


def init_program(prog: Program):
    """(jitted init, the config's numbers): `jitted(keys[S], pools[S], numbers)` is the TrainState stacked
    over seeds, placed with its shardings, with `pools` from `build_pools`. The numbers are an argument,
    so configs that differ only in numbers share one compiled init (and, in one process, one traced
    init: `_shared`)."""
    # lax.map, not vmap: under vmap the orthogonal initialiser's QR becomes a batched LAPACK call, and on
    # jaxlib 0.10.2's CPU backend two batched QRs running at once can deadlock the intra-op thread pool
    # (each waits in ParallelBatchMap for work queued behind the other; experiments/repro_batched_qr_deadlock.py).
    def per_seed(keys, pools, numbers):
        return jax.lax.map(lambda seed: init_seed(prog, seed[0], seed[1], numbers), (keys, pools))

    numbers = init_numbers(prog)

    def build():
        keys = jax.random.split(jax.random.PRNGKey(0), 1)
        abstract = jax.eval_shape(per_seed, keys, jax.eval_shape(lambda k: build_pools(prog, k), keys), numbers)
        return jax.jit(per_seed, out_shardings=jax.tree_util.tree_map(lambda s: NamedSharding(prog.mesh, s),
                                                                       state_specs(abstract)))

    return _shared("init", prog, numbers, build), numbers


def make_init(prog: Program):
    """`keys[S] -> TrainState` stacked over seeds, placed with its shardings: `build_pools`, then the
    jitted init."""
    jitted, numbers = init_program(prog)
    return lambda keys: jitted(keys, build_pools(prog, keys), numbers)


def make_chunk(prog: Program, example: TrainState):
    """jitted `TrainState -> (TrainState, metrics[S, K])`: K updates of every seed. One per process for
    programs alike (`_shared`)."""
    k = prog.cfg.updates_per_chunk

    def per_device(state):
        state, metrics = jax.lax.scan(lambda s, _: update_seeds(prog, s), state, None, length=k)
        return state, jax.tree_util.tree_map(lambda m: jnp.swapaxes(m, 0, 1), metrics)  # [K, S] -> [S, K]

    def build():
        specs = state_specs(example)
        sharded = jax.shard_map(per_device, mesh=prog.mesh, in_specs=(specs,), out_specs=(specs, P()))
        # No buffer donation: the host loop keeps the last completed state to checkpoint it on Ctrl-C.
        return jax.jit(sharded, out_shardings=(state_shardings(prog, example), None))

    return _shared("chunk", prog, example, build)
