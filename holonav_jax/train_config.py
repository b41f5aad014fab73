"""Trainer settings (network, PPO, curriculum, run) as frozen dataclasses, presets and validation.

The environment's settings live in `config.EnvConfig` (nested here as `env`). `TrainConfig.agent` is the
one place the agent is chosen; `curriculum.start_stage` the stage training starts in (both are copied
into `env` by `resolved_env`). Every number that does not change an array shape or a loop length could
change without recompiling; the ones here are mostly static (sizes, counts) by nature.

Sources: "arena" = arena-rosnav's PPO settings (reference/arena-rosnav.md), "paper" = Kästner et al.,
"chosen" = ours, with the measurement behind it in the issue notes.
"""

from __future__ import annotations

import dataclasses
import math
import os

from holonav_jax.config import NUM_STAGES, EnvConfig, check_finite

# The settings of a run's bookkeeping: where it writes and logs, how often it saves, which keys it starts
# from, where it starts. No compiled program reads them (tests/test_train.py lowers the chunk and the init
# of a config changed in every one of them), so runs in one process whose configs differ in them only share
# one traced and compiled copy of each program (`trainer._shared`).
RUN_BOOKKEEPING = ("seed", "total_steps", "checkpoint_every", "keep_checkpoints", "runs_dir", "name", "resume",
                   "init_from", "init_stage", "init_stream", "progress")


@dataclasses.dataclass(frozen=True)
class NetworkConfig:
    """CNN body over the scan (grouped dense = non-overlapping convolutions), LSTM, two heads."""

    scan_groups: tuple[int, ...] = (8, 3)  # beams (then vectors) per group, layer by layer: 360 -> 45 -> 15
    scan_channels: tuple[int, ...] = (16, 32)  # features per group output, layer by layer
    scan_features: int = 64  # dense layer after the flattened groups
    scan_encoder: str = "dense"  # "dense" (reshape + matmul, fast on CPU) or "conv" (nn.Conv, same function)
    joint_features: int = 64  # after joining the scan features with the planner features
    lstm_size: int = 64
    head_size: int = 64  # hidden layer of the actor and of the critic head
    initial_log_std: float = -0.5  # of the Gaussian in normalised action units
    # Orthogonal-initialisation gains of the output layers (the usual PPO choice): a near-zero actor mean
    # starts every action near the middle of its range; the critic starts at the scale of the returns.
    actor_init_scale: float = 0.01
    critic_init_scale: float = 1.0
    distance_scale: float = 10.0  # m: rho and plan length are divided by this before the network


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    rollout_steps: int = 64  # T: steps per environment per update (also the LSTM's backprop length)
    gamma: float = 0.99  # arena
    gae_lambda: float = 0.95  # arena
    learning_rate: float = 3e-4  # arena
    # Linear decay to 0 over the run's optimizer steps (num_updates x epochs x num_minibatches); the
    # schedule is part of the compiled program, so total_steps cannot change on resume while it is on.
    # A run started from a checkpoint (init_from) takes over the optimizer's step count: its rate is the
    # new schedule's (over its total_steps) at that count.
    anneal_learning_rate: bool = False
    adam_eps: float = 1e-5  # Adam's epsilon (the common PPO choice; optax's default is 1e-8)
    clip_epsilon: float = 0.22  # arena
    entropy_coef: float = 0.005  # arena
    # arena's 0.22, on a value loss of 0.5 x MSE (stable-baselines3, which arena trains with, has no 0.5:
    # the weight is half of arena's)
    value_coef: float = 0.22
    max_grad_norm: float = 0.5  # arena
    epochs: int = 3  # arena
    # Minibatches of whole environment sequences per epoch: 16 x 32 sequences x 64 steps = 2,048 samples
    # (arena's ~20 were too few; with 4 of 8,192 no run passed curriculum stage 2 in 30 M steps: README).
    num_minibatches: int = 16
    normalize_advantages: bool = True
    # The rewards PPO learns from are multiplied by this (values and value loss are in scaled units;
    # metrics.csv keeps the environment's rewards). 0.1 brings the paper's +45 / -50 returns near 1, so
    # the value loss no longer dominates the shared LSTM's gradient (chosen, README "Training results").
    reward_scale: float = 0.1


@dataclasses.dataclass(frozen=True)
class CurriculumConfig:
    start_stage: int = 1
    advance_success: float = 0.8  # paper / arena: next stage at >= 80 % success
    # A decision waits for ceil(min_episodes / num_envs) episodes from every environment, started after the
    # last decision (curriculum.py: a fair sample); 200 with 512 environments = one episode each.
    min_episodes: int = 200
    step_back: bool = False  # arena's optional fall-back
    step_back_success: float = 0.6  # arena
    refresh_levels: int = 2  # pool levels replaced by fresh ones after every update, static


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    agent: int = 1  # paper Table I
    seed: int = 0
    num_seeds: int = 1  # independent seeds trained side by side in one program (vmap)
    total_steps: int = 30_000_000  # environment steps per seed (paper: ~30 M), rounded up to whole chunks
    num_envs: int = 512  # environments per seed, split over all devices
    updates_per_chunk: int = 8  # K: PPO updates in one jitted lax.scan between host-side logging
    checkpoint_every: int = 5  # chunks between checkpoints (also saved at the end and on Ctrl-C)
    keep_checkpoints: int = 3
    runs_dir: str = "runs"
    name: str = ""  # run folder name; default agent<agent>_seed<seed>
    resume: str = ""  # a run folder to continue from its latest checkpoint
    # A checkpoint to start a new run from: a run folder (its latest) or runs/<name>/checkpoints/<update>. The
    # parameters, optimizer, environments, level pool, stage and update count come from it; every number
    # of this config (stage table, rewards, PPO, curriculum) replaces the checkpoint's, except
    # curriculum.start_stage and ppo.anneal_learning_rate, which must stay the source's (train.py); the
    # stage goes on unless init_stage moves it.
    init_from: str = ""
    # With init_from: the stage the new run starts in, moved there at its start as a curriculum switch
    # moves a run (the level pool rebuilt for it from this config's stage table, every episode restarted,
    # the curriculum's sample begun anew; a seed already in it too); 0 (the default) goes on in the
    # checkpoint's stage and pool.
    init_stage: int = 0
    # With init_from: the random stream the new run goes on with, its checkpoint's key folded with this
    # number (0, the default: the checkpoint's own key, so an unchanged config trains on bit for bit as the
    # source did). Two runs from one checkpoint with other streams are two trainings of the same setting.
    # Folded once, at the start (before init_stage's move); a resume goes on with the checkpointed key.
    init_stream: int = 0
    preset: str = "cpu"  # "cpu" or "gpu": the defaults of `network` and `num_envs` (see PRESETS)
    progress: str = "auto"  # "auto" (a bar on a terminal), "bar" or "log"
    network: NetworkConfig = NetworkConfig()
    ppo: PPOConfig = PPOConfig()
    curriculum: CurriculumConfig = CurriculumConfig()
    env: EnvConfig = EnvConfig()

    @property
    def run_name(self) -> str:
        return self.name or f"agent{self.agent}_seed{self.seed}"

    @property
    def steps_per_update(self) -> int:
        """Environment steps per update and seed."""
        return self.num_envs * self.ppo.rollout_steps

    @property
    def num_updates(self) -> int:
        """Updates per seed, rounded up to whole chunks."""
        chunks = math.ceil(self.total_steps / (self.steps_per_update * self.updates_per_chunk))
        return max(chunks, 1) * self.updates_per_chunk

    def resolved_env(self) -> EnvConfig:
        return dataclasses.replace(self.env, agent=self.agent, stage=self.curriculum.start_stage)

    def with_env_resolved(self) -> "TrainConfig":
        """This config with `env.agent` / `env.stage` copied from `agent` / `curriculum.start_stage`."""
        return dataclasses.replace(self, env=self.resolved_env())

    def pool_reserve(self) -> int:
        """Pool slots next in line for a refresh that resets never pick: an episode started now ends
        before its level is replaced (refresh_levels per update, episodes up to episode_steps)."""
        updates_per_episode = math.ceil(self.env.episode_steps / self.ppo.rollout_steps) + 1
        return self.curriculum.refresh_levels * updates_per_episode


# Presets change defaults only; keys given on the command line override them.
PRESETS = {
    "cpu": {},
    "gpu": {"num_envs": 8192, "network.scan_channels": (32, 64), "network.scan_features": 256,
            "network.joint_features": 256, "network.lstm_size": 256, "network.head_size": 128},
}


def _fail(setting: str, message: str) -> None:
    raise ValueError(f"{setting}: {message}")


def check_name(name: str) -> None:
    """ValueError unless `name` (empty: the default) is a single folder name."""
    if name and (os.path.basename(name) != name or name in (".", "..")):
        _fail("name", f"must be a folder name (the run folder is runs_dir/name; set runs_dir= for another "
                      f"place), got {name!r}")


def validate(cfg: TrainConfig, device_count: int = 1) -> TrainConfig:
    """Raise ValueError naming the first setting that cannot work; return `cfg` otherwise."""
    check_finite(cfg)
    if (cfg.env.agent, cfg.env.stage) != (cfg.agent, cfg.curriculum.start_stage):
        _fail("env.agent/env.stage", "set agent= and curriculum.start_stage= instead (see `with_env_resolved`)")
    if not 1 <= cfg.agent <= 6:
        _fail("agent", f"must be in 1..6 (paper Table I), got {cfg.agent}")
    if cfg.preset not in PRESETS:
        _fail("preset", f"must be one of {sorted(PRESETS)}, got {cfg.preset!r}")
    if cfg.progress not in ("auto", "bar", "log"):
        _fail("progress", f"must be auto, bar or log, got {cfg.progress!r}")
    check_name(cfg.name)
    for name in ("num_seeds", "total_steps", "num_envs", "updates_per_chunk", "checkpoint_every", "keep_checkpoints"):
        if getattr(cfg, name) < 1:
            _fail(name, f"must be >= 1, got {getattr(cfg, name)}")
    if not 0 <= cfg.seed <= 2**32 - cfg.num_seeds:  # seeds seed .. seed + num_seeds - 1 key a uint32 each
        _fail("seed", f"must be in 0..{2**32 - cfg.num_seeds} (2**32 - num_seeds: one 32-bit key per seed), "
              f"got {cfg.seed}")
    p, n, c = cfg.ppo, cfg.network, cfg.curriculum
    if cfg.num_envs % device_count:
        _fail("num_envs", f"{cfg.num_envs} is not divisible by the {device_count} devices")
    local = cfg.num_envs // device_count
    if p.num_minibatches < 1 or local % p.num_minibatches:
        _fail("ppo.num_minibatches", f"{p.num_minibatches} must divide the environments per device ({local})")
    if p.rollout_steps < 1 or p.epochs < 1:
        _fail("ppo.rollout_steps/epochs", "must be >= 1")
    if not 0 < p.gamma <= 1 or not 0 <= p.gae_lambda <= 1:
        _fail("ppo.gamma/gae_lambda", f"need 0 < gamma <= 1 and 0 <= gae_lambda <= 1, got {p.gamma}, {p.gae_lambda}")
    if not p.learning_rate > 0:
        _fail("ppo.learning_rate", f"must be > 0, got {p.learning_rate}")
    if not p.reward_scale > 0:
        _fail("ppo.reward_scale", f"must be > 0, got {p.reward_scale}")
    if not 0 < p.clip_epsilon < 1:
        _fail("ppo.clip_epsilon", f"must be in (0, 1) (a probability-ratio band), got {p.clip_epsilon}")
    if not p.adam_eps > 0:
        _fail("ppo.adam_eps", f"must be > 0, got {p.adam_eps}")
    if not p.max_grad_norm > 0:
        _fail("ppo.max_grad_norm", f"must be > 0, got {p.max_grad_norm}")
    for name in ("entropy_coef", "value_coef"):
        if not getattr(p, name) >= 0:
            _fail(f"ppo.{name}", f"must be >= 0, got {getattr(p, name)}")
    if not n.distance_scale > 0:
        _fail("network.distance_scale", f"must be > 0 m, got {n.distance_scale}")
    if len(n.scan_groups) != len(n.scan_channels) or not n.scan_groups:
        _fail("network.scan_groups", "needs one entry per entry of network.scan_channels")
    for name in ("scan_groups", "scan_channels"):
        if min(getattr(n, name)) < 1:
            _fail(f"network.{name}", f"every entry must be >= 1, got {list(getattr(n, name))}")
    beams = cfg.env.laser.num_beams
    if beams % math.prod(n.scan_groups):  # named by the two keys: either may be the one typed
        _fail("network.scan_groups / env.laser.num_beams",
              f"the groups' product ({math.prod(n.scan_groups)}) must divide env.laser.num_beams ({beams}): "
              "change either")
    if n.scan_encoder not in ("dense", "conv"):
        _fail("network.scan_encoder", f"must be dense or conv, got {n.scan_encoder!r}")
    for name in ("scan_features", "joint_features", "lstm_size", "head_size"):
        if getattr(n, name) < 1:
            _fail(f"network.{name}", f"must be >= 1, got {getattr(n, name)}")
    if not 0 <= cfg.init_stage <= NUM_STAGES:
        _fail("init_stage", f"must be in 0..{NUM_STAGES} (0: the checkpoint's stage), got {cfg.init_stage}")
    if cfg.init_stage and not cfg.init_from:
        _fail("init_stage", "only with init_from (a new run starts in curriculum.start_stage)")
    if not 0 <= cfg.init_stream < 2**32:
        _fail("init_stream", f"must be in 0..{2**32 - 1} (0: the checkpoint's own key), got {cfg.init_stream}")
    if cfg.init_stream and not cfg.init_from:
        _fail("init_stream", "only with init_from (a new run's stream is its seed)")
    if not 1 <= c.start_stage <= NUM_STAGES:
        _fail("curriculum.start_stage", f"must be in 1..{NUM_STAGES}, got {c.start_stage}")
    if not 0 < c.advance_success <= 1:
        _fail("curriculum.advance_success", f"must be in (0, 1], got {c.advance_success}")
    if c.step_back and not 0 <= c.step_back_success < c.advance_success:  # unused while step_back is off
        _fail("curriculum.step_back_success", "with curriculum.step_back on, need 0 <= step_back_success < "
              f"advance_success, got {c.step_back_success} and {c.advance_success}")
    if not 1 <= c.min_episodes <= 2**30:  # counted in int32 inside the program
        _fail("curriculum.min_episodes", f"must be in 1..2**30, got {c.min_episodes}")
    if not 0 <= c.refresh_levels < cfg.env.pool_size:
        _fail("curriculum.refresh_levels", f"must be in 0..env.pool_size - 1, got {c.refresh_levels}")
    if cfg.pool_reserve() >= cfg.env.pool_size:
        _fail("curriculum.refresh_levels", f"{c.refresh_levels} levels per update keep {cfg.pool_reserve()} of "
              f"env.pool_size={cfg.env.pool_size} slots reserved (episodes of {cfg.env.episode_steps} steps span "
              "that many refreshes): lower it or enlarge the pool")
    try:
        env = cfg.resolved_env().validate()
    except ValueError as e:  # the environment names its own settings; on the command line they are env.*
        raise ValueError(f"env.{e}") from None
    if not env.robot.goal_radius < min(env.stages.goal_distance_min):
        _fail("env.robot.goal_radius", f"must be below every stage's start-goal distance (the smallest "
              f"stages.goal_distance_min is {min(env.stages.goal_distance_min):g} m): a start would be at the "
              f"goal; got {env.robot.goal_radius}")
    reach = env.episode_steps * env.robot.dt * env.robot.v_max
    farthest = max(env.stages.goal_distance_min) - env.robot.goal_radius
    if reach < farthest:
        _fail("env.episode_steps", f"{env.episode_steps} steps of {env.robot.dt:g} s at robot.v_max reach "
              f"{reach:g} m, short of the {farthest:g} m every episode of some stage needs at least (the largest "
              "stages.goal_distance_min less robot.goal_radius): that stage could never succeed")
    return cfg
