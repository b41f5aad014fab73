"""`python -m holonav_jax.train agent=1 seed=0 total_steps=... num_envs=... key=value ...`

Trains one agent of the paper (or `num_seeds` seeds of it side by side) with PPO-LSTM and the
curriculum, the whole navigation stack inside the loop. The jitted program (`trainer.py`) runs K
updates per call; this host loop around it writes the run folder:

    runs/<name>/config.yaml          the resolved configuration
    runs/<name>/metrics.csv          one row per update and seed
    runs/<name>/stage_history.csv    every curriculum switch
    runs/<name>/checkpoints/<update> orbax checkpoints (every `checkpoint_every` chunks, on Ctrl-C, at the end)

`resume=runs/<name>` continues from the latest checkpoint (only `total_steps` and `progress` may be
given with it; a new `total_steps` is written to the run's config.yaml). `init_from=runs/<name>` (or
`runs/<name>/checkpoints/<update>`) starts a new run, `name=` required, from that run's latest (or that)
checkpoint with the source's config and the numbers given here: e.g. the same policy trained on from
update 248 with another stage table; `init_stage=N` moves it to stage N at its start (as a curriculum
switch would), `init_stream=N` trains on with another random stream than the checkpoint's own (a second
training of the same setting from it). The new folder begins with the source's metrics and stage history
up to the checkpoint.
`--help` lists every key with its default. Bad input exits with status 2 and names the key.

Multi-host: with `JAX_COORDINATOR_ADDRESS` set, `jax.distributed.initialize` runs first (the process
count and index from `JAX_NUM_PROCESSES` / `JAX_PROCESS_ID`, or from a cluster JAX detects, e.g.
SLURM). Every process trains its share of the environments and saves checkpoints (orbax); only process
0 writes the run folder's other files. The run folder must be on a file system all hosts share.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import io
import math
import os
import shutil
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any, Sequence

from holonav_jax import cli, run_folder
from holonav_jax.cli import UsageError
from holonav_jax.rewards import TERMS
from holonav_jax.run_csv import read_whole_rows
from holonav_jax.run_folder import CHECKPOINT_DIR, CONFIG_FILE, saved_checkpoints
from holonav_jax.train_config import PRESETS, RUN_BOOKKEEPING, TrainConfig, check_name, validate

RESUME_KEYS = ("total_steps", "progress", "resume")
# What a run started from another's checkpoint cannot set: they decide the state it takes over.
INIT_FROM_FIXED_KEYS = ("agent", "seed", "num_seeds", "preset", "resume")
# ... and what it cannot change: the checkpoint's stage goes on (a stage switch is the curriculum's), and
# annealing on or off is another optimizer state.
INIT_FROM_KEPT_KEYS = ("curriculum.start_stage", "ppo.anneal_learning_rate")
# With annealing on, the schedule's position is the optimizer's step count, taken over from the source:
# other optimizer steps per update would put it elsewhere (fewer epochs: the rate would already be 0).
INIT_FROM_ANNEALED_KEYS = ("ppo.epochs", "ppo.num_minibatches")
# Settings that are not part of what a run computes: left out of the "changed settings" a start reports
# (the bookkeeping but the seed; init_*: the start reports its own line).
NOT_COMPUTED_KEYS = tuple(key for key in RUN_BOOKKEEPING if key != "seed")
METRICS_FILE, STAGES_FILE = "metrics.csv", "stage_history.csv"
STAGE_COLUMNS = ["seed", "update", "env_steps", "from_stage", "to_stage"]
LOCK_FILE = ".lock"  # held (flock) by the process training into the folder

METRIC_COLUMNS = (
    ["seed", "update", "env_steps", "stage", "episodes", "success_rate", "collision_rate", "timeout_rate",
     "mean_return", "mean_length"]
    + [f"reward_{t}" for t in TERMS]
    + ["replans_per_step", "loss", "policy_loss", "value_loss", "entropy", "approx_kl", "clip_fraction", "grad_norm",
       "steps_per_s"])


def usage() -> str:
    lines = [__doc__.strip(), "", "Keys (key=value; lists as [a,b]):"]
    derived = {"env.agent": "(not a key: set by agent=)", "env.stage": "(not a key: set by curriculum.start_stage=)"}
    for key, kind, default in cli.describe(TrainConfig):
        lines.append(f"  {key:<40} {kind:<6} {derived.get(key, repr(default))}")
    lines.append("\ntotal_steps is rounded up to whole chunks (updates_per_chunk x num_envs x ppo.rollout_steps "
                 "steps); num_envs must divide by the device count x ppo.num_minibatches.")
    lines.append(f"\nPresets (preset=NAME sets these defaults): {PRESETS}")
    return "\n".join(lines)


# ------------------------------------------------------------------------------------------ configuration
def resolve(argv: Sequence[str], device_count: int) -> tuple[TrainConfig, Path, bool]:
    """(config, run folder, resuming) from the command line; UsageError names the offending key."""
    pairs = dict(arg.split("=", 1) if "=" in arg else (arg, None) for arg in argv)
    for arg, value in pairs.items():
        if value is None:
            raise UsageError(f"argument {arg!r} is not key=value (see --help)")
    if pairs.get("init_from"):
        cfg, run_dir = _resolve_init_from(pairs)
    elif pairs.get("resume"):
        run_dir = Path(pairs["resume"])
        if not cli.path_is_file(run_dir / CONFIG_FILE, "resume"):
            raise UsageError(f"resume: {run_dir} is not a run folder (no {CONFIG_FILE})")
        extra = sorted(set(pairs) - set(RESUME_KEYS))
        if extra:
            raise UsageError(f"{extra[0]}: cannot change when resuming (only {', '.join(RESUME_KEYS[:-1])} can)")
        try:
            cfg = cli.from_yaml(TrainConfig, (run_dir / CONFIG_FILE).read_text())
        except Exception as err:  # noqa: BLE001 - any parse failure means the same thing here
            raise UsageError(f"resume: cannot read {run_dir / CONFIG_FILE}: {err}") from None
        saved = cfg
        overrides = {k: v for k, v in pairs.items() if k != "resume"}
        cfg = cli.parse(TrainConfig, [f"{k}={v}" for k, v in overrides.items()], defaults=cfg)
        cfg = dataclasses.replace(cfg, resume=str(run_dir))
        if cfg.total_steps != saved.total_steps and cfg.ppo.anneal_learning_rate:
            raise UsageError("total_steps: cannot change when resuming a run with ppo.anneal_learning_rate "
                             f"(its learning-rate schedule spans the original {saved.total_steps:,} steps)")
    else:
        preset = pairs.get("preset", TrainConfig.preset)
        if preset not in PRESETS:
            raise UsageError(f"preset: must be one of {sorted(PRESETS)}, got {preset!r}")
        for key in ("env.agent", "env.stage"):
            if key in pairs:
                raise UsageError(f"{key}: set agent= / curriculum.start_stage= instead")
        cfg = cli.parse(TrainConfig, list(argv), defaults=PRESETS[preset]).with_env_resolved()
        try:
            check_name(cfg.name)  # before the folder it names is looked at
        except ValueError as err:
            raise UsageError(str(err)) from None
        run_dir = Path(cfg.runs_dir) / cfg.run_name
        problem = cli.unwritable_folder(cfg.runs_dir)
        if problem:
            raise UsageError(f"runs_dir: {problem}")
        problem = cli.unwritable_folder(run_dir)  # e.g. a name longer than the file system takes
        if problem:
            raise UsageError(f"name: {problem}")
        if run_dir.exists():
            raise UsageError(f"name: run folder {run_dir} exists; continue it with resume={run_dir} "
                             "or pick another name=")
    try:
        validate(cfg, device_count)
    except ValueError as err:
        raise UsageError(str(err)) from None
    return cfg, run_dir, bool(pairs.get("resume"))


def checkpoint_source(value: str) -> tuple[Path, int | None]:
    """`init_from`'s (run folder, checkpoint update or None for its latest); UsageError if it is neither a
    run folder nor one of its checkpoints."""
    path = Path(value)
    found = run_folder.locate(path)
    if found is not None:
        return found
    raise UsageError(f"init_from: {path} is neither a run folder (with {CONFIG_FILE}) nor one of its checkpoints "
                     f"(runs/<name>/{CHECKPOINT_DIR}/<update>)")


def _resolve_init_from(pairs: dict[str, str]) -> tuple[TrainConfig, Path]:
    source, _ = checkpoint_source(pairs["init_from"])
    for key in INIT_FROM_FIXED_KEYS:
        if key in pairs:
            raise UsageError(f"{key}: cannot be given with init_from (the new run takes over the checkpoint's "
                             f"{'run' if key == 'resume' else 'state'}; {key} stays the source run's)")
    if "name" not in pairs:
        raise UsageError("name: init_from starts a new run folder: give it a name=")
    try:
        saved = cli.from_yaml(TrainConfig, (source / CONFIG_FILE).read_text())
    except Exception as err:  # noqa: BLE001 - any parse failure means the same thing here
        raise UsageError(f"init_from: cannot read {source / CONFIG_FILE}: {err}") from None
    for key in ("env.agent", "env.stage"):
        if key in pairs:
            raise UsageError(f"{key}: cannot be given with init_from (set by the source run)")
    base = dataclasses.replace(saved, resume="", init_stage=0, init_stream=0)  # the source's start is not this run's
    cfg = cli.parse(TrainConfig, [f"{k}={v}" for k, v in pairs.items()], defaults=base).with_env_resolved()
    before, after = _flatten(saved), _flatten(cfg)
    for key in INIT_FROM_KEPT_KEYS + (INIT_FROM_ANNEALED_KEYS if saved.ppo.anneal_learning_rate else ()):
        if after[key] != before[key]:
            why = {"curriculum.start_stage": "the run goes on in the checkpoint's stage; init_stage= moves it",
                   "ppo.anneal_learning_rate": "it changes the optimizer state's structure"}.get(
                key, "with ppo.anneal_learning_rate the schedule counts the source's optimizer steps")
            raise UsageError(f"{key}: cannot change with init_from ({why}; the source run has {before[key]})")
    run_dir = Path(cfg.runs_dir) / cfg.run_name
    problem = cli.unwritable_folder(cfg.runs_dir)  # also the source's runs_dir when none is given
    if problem:
        raise UsageError(f"runs_dir: {problem}")
    problem = cli.unwritable_folder(run_dir)
    if problem:
        raise UsageError(f"name: {problem}")
    if run_dir.exists():
        raise UsageError(f"name: run folder {run_dir} exists; pick another name=")
    return cfg, run_dir


def changed_settings(before: TrainConfig, after: TrainConfig) -> list[str]:
    """The dotted keys whose values differ between two configs, leaving out `NOT_COMPUTED_KEYS`."""
    a, b = _flatten(before), _flatten(after)
    return sorted(k for k in a if a[k] != b[k] and k not in NOT_COMPUTED_KEYS)


def _flatten(cfg: Any, prefix: str = "") -> dict[str, Any]:
    """{dotted key: value} of every leaf of a config."""
    out = {}
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        if dataclasses.is_dataclass(value):
            out.update(_flatten(value, f"{prefix}{f.name}."))
        else:
            out[prefix + f.name] = value
    return out


# ------------------------------------------------------------------------------------------ run folder files
class CsvLog:
    """An append-only CSV file; on resume, rows past the checkpoint are dropped first."""

    def __init__(self, path: Path, columns: Sequence[str], keep_until_update: int | None):
        self.path, self.columns = path, list(columns)
        if keep_until_update is not None and path.exists():
            rows = [r for r in read_whole_rows(path).rows if int(r["update"]) <= keep_until_update]
            tmp = path.with_suffix(".tmp")
            with tmp.open("w", newline="") as f:
                w = csv.DictWriter(f, self.columns)
                w.writeheader()
                w.writerows(rows)
            tmp.replace(path)
        elif not path.exists():
            with path.open("w", newline="") as f:
                csv.writer(f).writerow(self.columns)

    def append(self, rows: list[dict[str, Any]]) -> None:
        text = io.StringIO(newline="")
        csv.DictWriter(text, self.columns).writerows(rows)
        with self.path.open("a", newline="") as f:  # one write: a kill leaves at most one partial row
            f.write(text.getvalue())


def _per_episode(episodes: float, total: float) -> float:
    return total / episodes if episodes else math.nan


def metric_rows(cfg: TrainConfig, metrics: dict[str, Any], first_update: int, steps_per_s: float) -> list[dict]:
    """One row per (seed, update) of a chunk's metrics ([S, K] arrays)."""
    rows = []
    seeds, updates = metrics["episodes"].shape
    for s in range(seeds):
        for k in range(updates):
            m = {name: float(v[s, k]) for name, v in metrics.items()}
            episodes = m["episodes"]
            steps = cfg.num_envs * cfg.ppo.rollout_steps
            update = first_update + k + 1
            rows.append({
                "seed": cfg.seed + s, "update": update, "env_steps": update * steps, "stage": int(m["stage"]),
                "episodes": int(episodes), "success_rate": _per_episode(episodes, m["successes"]),
                "collision_rate": _per_episode(episodes, m["collisions"]),
                "timeout_rate": _per_episode(episodes, m["timeouts"]),
                "mean_return": _per_episode(episodes, m["return_sum"]),
                "mean_length": _per_episode(episodes, m["length_sum"]),
                **{f"reward_{t}": m[f"reward_{t}"] / steps for t in TERMS},
                "replans_per_step": m["replans"] / steps,
                **{name: m[name] for name in ("loss", "policy_loss", "value_loss", "entropy", "approx_kl",
                                             "clip_fraction", "grad_norm")},
                "steps_per_s": steps_per_s})
    return rows


def stage_rows(cfg: TrainConfig, metrics: dict[str, Any], first_update: int) -> list[dict]:
    rows = []
    seeds, updates = metrics["stage"].shape
    for s in range(seeds):
        for k in range(updates):
            before, after = int(metrics["stage"][s, k]), int(metrics["next_stage"][s, k])
            if before != after:
                update = first_update + k + 1
                rows.append({"seed": cfg.seed + s, "update": update,
                             "env_steps": update * cfg.num_envs * cfg.ppo.rollout_steps,
                             "from_stage": before, "to_stage": after})
    return rows


class NoLog:
    """Stands in for a `CsvLog` on the processes that do not write the run folder (multi-host)."""

    def append(self, rows: list[dict[str, Any]]) -> None:
        pass


def _make_run_folder(run_dir: Path) -> str | None:
    """Create the new run's folder; why it could not be made (None if it was): another run of the same
    name may have made it since the command line was checked."""
    try:
        run_dir.mkdir(parents=True)
    except FileExistsError:
        return f"name: run folder {run_dir} was made meanwhile (another run of that name?); pick another name="
    except OSError as err:
        return f"runs_dir: cannot make {run_dir}: {err.strerror or err}"
    return None


def _record_total_steps(run_dir: Path, total_steps: int) -> None:
    """A resume's new `total_steps` into the run's config.yaml (atomically), so the next plain resume
    trains to it too."""
    path = run_dir / CONFIG_FILE
    saved = cli.from_yaml(TrainConfig, path.read_text())
    if saved.total_steps != total_steps:
        tmp = path.with_suffix(".tmp")
        tmp.write_text(cli.to_yaml(dataclasses.replace(saved, total_steps=total_steps)))
        tmp.replace(path)


class Progress:
    """A tqdm bar on a terminal (or `progress=bar`), one log line per chunk otherwise; nothing if `quiet`."""

    def __init__(self, cfg: TrainConfig, done_steps: int, total_steps: int, quiet: bool = False):
        use_bar = not quiet and (cfg.progress == "bar" or (cfg.progress == "auto" and sys.stderr.isatty()))
        self.bar, self.quiet = None, quiet
        if use_bar:
            from tqdm import tqdm
            self.bar = tqdm(total=total_steps, initial=done_steps, unit="step", unit_scale=True, dynamic_ncols=True)
        self.total, self.start, self.num_seeds = total_steps, time.perf_counter(), cfg.num_seeds

    def update(self, steps: int, done: int, rows: list[dict], steps_per_s: float) -> None:
        """`steps`, `done`: env steps per seed (this chunk, so far); `steps_per_s`: of all seeds together."""
        if self.quiet:
            return
        stage = rows[-1]["stage"]  # (the last seed's, when there are several)
        episodes = sum(r["episodes"] for r in rows)
        success = sum(r["success_rate"] * r["episodes"] for r in rows if r["episodes"]) / max(episodes, 1)
        if self.bar is not None:
            self.bar.set_postfix(stage=stage, success=f"{success:.2f}", sps=f"{steps_per_s:,.0f}")
            self.bar.update(steps)
        else:
            eta = (self.total - done) * self.num_seeds / max(steps_per_s, 1e-9)  # every seed has them left
            print(f"[train] {done:>12,}/{self.total:,} steps  stage {stage}  success {success:.2f}  "
                  f"{steps_per_s:,.0f} steps/s  ETA {eta / 60:.1f} min", flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


# ------------------------------------------------------------------------------------------ the loop
class StopRequest:
    """The SIGINT / SIGTERM handler while the loop runs: the first signal asks the loop to stop at the next
    chunk boundary (after the chunk in flight and any checkpoint being written, which an exception raised
    inside orbax's threads would break); a second one interrupts at once."""

    def __init__(self) -> None:
        self.signal_name: str | None = None

    def __call__(self, signum, frame) -> None:
        if self.signal_name is not None:
            raise KeyboardInterrupt(signal.Signals(signum).name)
        self.signal_name = signal.Signals(signum).name
        print(f"\n[train] {self.signal_name}: stopping after the chunk in flight (send it again to stop at once)",
              file=sys.stderr, flush=True)


@contextlib.contextmanager
def stop_signals():
    """Inside, SIGTERM (`kill`, and what batch schedulers send before killing a job) and SIGINT (Ctrl-C;
    set too because shells start background jobs with SIGINT ignored) go to a `StopRequest`, which is
    yielded. Outside the main thread nothing is installed."""
    stop = StopRequest()
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return
    previous = {sig: signal.signal(sig, stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield stop
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def run(cfg: TrainConfig, run_dir: Path, resuming: bool) -> int:
    """Train into `run_dir`; the exit status: 0 done, 1 non-finite, 2 unusable resume, 130 stopped by a signal.

    The stop signals are caught from the start, so a run stopped while it builds its pools or compiles
    still stops cleanly, and it saves a checkpoint (of update 0 if need be): a stopped run stays
    resumable. A run whose loss or parameters turn non-finite saves nothing more (resumed from its last
    good state, the same numbers would diverge the same way)."""
    with stop_signals() as stop, contextlib.ExitStack() as held:
        try:
            return _run(cfg, run_dir, resuming, stop, held)
        except KeyboardInterrupt as why:  # a second signal before the loop (or while `init_from` saves)
            latest = saved_checkpoints(run_dir)
            if latest:
                print(f"\n[train] interrupted ({why or 'Ctrl-C'}); the latest checkpoint is update {latest[-1]}: "
                      f"continue with resume={run_dir}", file=sys.stderr)
            else:
                print(f"\n[train] interrupted ({why or 'Ctrl-C'}) before the training state existed",
                      file=sys.stderr)
                if not resuming and run_dir.exists():
                    print(f"[train] {run_dir} holds no checkpoint: remove it to start again", file=sys.stderr)
            return 130


class RunFolderBusy(RuntimeError):
    """Another process is training into the run folder."""


@contextlib.contextmanager
def hold_run_folder(run_dir: Path):
    """Inside, this process holds the run folder's lock (an exclusive `flock` on `LOCK_FILE`, released
    when the process ends however it ends); RunFolderBusy if another process holds it. Where the file
    system has no flock (some network file systems), the folder is used unlocked."""
    import fcntl

    with (run_dir / LOCK_FILE).open("a") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise RunFolderBusy(f"{run_dir} is in use by another training process (it holds "
                                f"{run_dir / LOCK_FILE}); wait for it to stop, or stop it first") from None
        except OSError:
            pass  # no locking on this file system
        yield


def _run(cfg: TrainConfig, run_dir: Path, resuming: bool, stop: StopRequest, held: contextlib.ExitStack) -> int:
    import jax
    import numpy as np

    from holonav_jax import checkpoint, trainer

    primary = jax.process_index() == 0  # writes the run folder's files (every process saves checkpoints)
    planned = cfg.num_updates * cfg.steps_per_update
    if planned != cfg.total_steps and primary:
        print(f"[train] note: total_steps {cfg.total_steps:,} is rounded up to {planned:,}, whole chunks of "
              f"updates_per_chunk x num_envs x ppo.rollout_steps = {cfg.updates_per_chunk * cfg.steps_per_update:,} "
              "steps", flush=True)
    if resuming and not saved_checkpoints(run_dir):  # before anything (the lock file too) is written there
        print(f"error: resume: no checkpoint in {run_dir / CHECKPOINT_DIR}: the run stopped before it could save, "
              "or the folder holds a run's logs only; there is nothing to continue", file=sys.stderr)
        return 2
    if resuming and primary:  # before anything reads or trims the folder's files
        try:
            held.enter_context(hold_run_folder(run_dir))
        except RunFolderBusy as err:
            print(f"error: resume: {err}", file=sys.stderr)
            return 2
    prog = trainer.make_program(cfg)
    init = trainer.make_init(prog)
    seed_keys = jax.vmap(jax.random.PRNGKey)(np.arange(cfg.seed, cfg.seed + cfg.num_seeds))
    abstract = jax.eval_shape(init, seed_keys)
    store = checkpoint.Store(run_dir / CHECKPOINT_DIR, cfg.keep_checkpoints)
    if resuming:
        try:
            state = store.restore_latest(abstract, trainer.state_shardings(prog, abstract),
                                         lacking=trainer.number_leaves(prog, cfg.num_seeds))
        except checkpoint.CheckpointError as err:
            print(f"error: resume: {err}", file=sys.stderr)
            return 2
        done_updates = int(np.asarray(state.update).max())
        if done_updates > cfg.num_updates:  # before the config is rewritten: a typo loses nothing
            print(f"error: total_steps: {cfg.total_steps:,} is below the {done_updates * cfg.steps_per_update:,} "
                  f"steps the run's latest checkpoint has done (update {done_updates}); give at least that",
                  file=sys.stderr)
            return 2
        if primary:
            _record_total_steps(run_dir, cfg.total_steps)
        print(f"[train] resumed {run_dir} at update {done_updates}", flush=True)
    elif cfg.init_from:
        started = _start_from_checkpoint(cfg, prog, abstract, run_dir, primary)
        if started is None:
            return 2
        state, cfg = started
        if primary:
            held.enter_context(hold_run_folder(run_dir))  # just created: no one else can hold it
        done_updates, resuming = int(np.asarray(state.update).max()), True
        store.save(done_updates, state)  # the new folder is resumable from its first moment
    else:
        problem = _make_run_folder(run_dir) if primary else None
        if problem:
            print(f"error: {problem}", file=sys.stderr)
            return 2
        if primary:
            held.enter_context(hold_run_folder(run_dir))
            (run_dir / CONFIG_FILE).write_text(cli.to_yaml(cfg))
        print(f"[train] {run_dir}: agent {cfg.agent}, {cfg.num_seeds} seed(s) x {cfg.num_envs} environments on "
              f"{jax.device_count()} {jax.devices()[0].platform} device(s); building level pools...", flush=True)
        state = None  # a second signal while init runs leaves nothing to save
        state = init(seed_keys)
        done_updates = 0
    keep_until = done_updates if resuming else None
    metrics_log = CsvLog(run_dir / METRICS_FILE, METRIC_COLUMNS, keep_until) if primary else NoLog()
    stages_log = CsvLog(run_dir / STAGES_FILE, STAGE_COLUMNS, keep_until) if primary else NoLog()

    progress = None
    unsaved, status, warned_invalid = not resuming, 0, False
    try:
        if stop.signal_name:  # asked to stop while the pools were built: save without compiling the chunk
            raise KeyboardInterrupt(stop.signal_name)
        steps_per_chunk = cfg.updates_per_chunk * cfg.steps_per_update
        if done_updates < cfg.num_updates:  # (a finished run resumed has nothing to train or compile)
            t0 = time.perf_counter()
            chunk = trainer.make_chunk(prog, state).lower(state).compile()
            print(f"[train] compiled the training chunk ({cfg.updates_per_chunk} updates) in "
                  f"{time.perf_counter() - t0:.1f} s", flush=True)
            progress = Progress(cfg, done_updates * cfg.steps_per_update, cfg.num_updates * cfg.steps_per_update,
                                quiet=not primary)
        chunks_since_save = 0
        while done_updates < cfg.num_updates:
            if stop.signal_name:
                raise KeyboardInterrupt(stop.signal_name)
            t0 = time.perf_counter()
            new_state, metrics = chunk(state)
            metrics = jax.device_get(metrics)
            elapsed = time.perf_counter() - t0
            if not np.all(metrics["finite"]):
                bad = done_updates + 1 + int(np.argmin(np.all(metrics["finite"], axis=0)))
                last = store.latest_step()
                kept = (f"no checkpoint was saved before it (remove {run_dir} to use its name again)" if last is None
                        else f"the last checkpoint (update {last}) in {run_dir / CHECKPOINT_DIR} is intact")
                print(f"error: non-finite loss or parameters at update {bad}; stopped, saving nothing more: {kept}. "
                      "Start a new run with other numbers (a lower ppo.learning_rate?)", file=sys.stderr)
                state = None  # not saved: resumed, it would diverge again
                return 1
            if np.any(metrics["invalid_levels"]) and not warned_invalid:
                print(f"warning: {int(np.max(metrics['invalid_levels']))} pool levels have no start reaching "
                      "their goal after map.max_generation_attempts redraws (resets skip them while the pool "
                      "has valid ones); the stage table asks for more than the map holds", file=sys.stderr)
                warned_invalid = True
            steps_per_s = cfg.num_seeds * steps_per_chunk / elapsed
            rows = metric_rows(cfg, metrics, done_updates, steps_per_s)
            metrics_log.append(rows)
            stages_log.append(stage_rows(cfg, metrics, done_updates))
            state, done_updates, unsaved = new_state, done_updates + cfg.updates_per_chunk, True
            progress.update(steps_per_chunk, done_updates * cfg.steps_per_update, rows, steps_per_s)
            chunks_since_save += 1
            if chunks_since_save >= cfg.checkpoint_every:
                store.save(done_updates, state)
                chunks_since_save, unsaved = 0, False
    except KeyboardInterrupt as why:
        print(f"\n[train] interrupted ({why or 'Ctrl-C'}): saving update {done_updates}", file=sys.stderr)
        status = 130
    finally:
        if progress is not None:
            progress.close()
        try:
            if state is not None and unsaved:
                store.save(done_updates, state)
        except KeyboardInterrupt as why:  # a second signal while the last checkpoint was written
            latest = saved_checkpoints(run_dir)
            kept = f"the latest complete one is update {latest[-1]}" if latest else "no checkpoint is complete"
            print(f"\n[train] interrupted again ({why}) while saving update {done_updates}: that save was cut "
                  f"short; {kept}", file=sys.stderr)
            status = 130
        finally:
            store.close()
    if status == 0:
        print(f"[train] done: {done_updates} updates, {done_updates * cfg.steps_per_update:,} steps per seed "
              f"-> {run_dir}")
    return status


def _start_from_checkpoint(cfg: TrainConfig, prog, abstract, run_dir: Path, primary: bool):
    """(state, config as recorded) of a run started from `cfg.init_from`, its folder created with the
    source's metrics and stage history up to the checkpoint; None after printing why it cannot start
    (nothing is created then)."""
    import jax
    import numpy as np

    from holonav_jax import checkpoint, trainer

    source, step = checkpoint_source(cfg.init_from)
    source_store = checkpoint.Store(source / CHECKPOINT_DIR, cfg.keep_checkpoints)
    source_cfg = cli.from_yaml(TrainConfig, (source / CONFIG_FILE).read_text())
    changed = changed_settings(source_cfg, cfg)
    try:
        step = source_store.latest_step() if step is None else step
        if step is None:
            raise checkpoint.CheckpointError(f"no checkpoint in {source / CHECKPOINT_DIR}")
        restored = source_store.restore(step, abstract, trainer.state_shardings(prog, abstract),
                                        lacking=trainer.number_leaves(prog, cfg.num_seeds))
    except checkpoint.CheckpointError as err:
        misfit = step is not None and step in saved_checkpoints(source)  # there, but not of this shape
        hint = (f" (settings changed from {source}: {', '.join(changed)}; one that changes a shape cannot)"
                if changed and misfit else "")
        print(f"error: init_from: {err}{hint}", file=sys.stderr)
        return None
    finally:
        source_store.close()
    state = trainer.reseed(prog, trainer.adopt_numbers(prog, restored), cfg.init_stream)
    moves = []
    if cfg.init_stage:  # every seed, those already in the stage too (their pool from this config's table)
        before = np.asarray(jax.device_get(state.env_params.stage))
        moves = [{"seed": cfg.seed + s, "update": step, "env_steps": step * cfg.steps_per_update,
                  "from_stage": int(stage), "to_stage": cfg.init_stage} for s, stage in enumerate(before)]
        state = trainer.make_stage_move(prog, state)(state, np.int32(cfg.init_stage))
    cfg = dataclasses.replace(cfg, init_from=str(source / CHECKPOINT_DIR / str(step)))
    problem = _make_run_folder(run_dir) if primary else None
    if problem:
        print(f"error: {problem}", file=sys.stderr)
        return None
    if primary:
        (run_dir / CONFIG_FILE).write_text(cli.to_yaml(cfg))
        for name in (METRICS_FILE, STAGES_FILE):  # `CsvLog` then drops the rows past the checkpoint
            if (source / name).is_file():
                shutil.copyfile(source / name, run_dir / name)
        switches = [m for m in moves if m["from_stage"] != m["to_stage"]]  # a restart in place is no switch
        CsvLog(run_dir / STAGES_FILE, STAGE_COLUMNS, keep_until_update=step).append(switches)
    print(f"[train] {run_dir}: started from {cfg.init_from} (update {step}, "
          f"{step * cfg.steps_per_update:,} steps per seed); settings changed: {', '.join(changed) or 'none'}",
          flush=True)
    if cfg.init_stream:
        print(f"[train] init_stream={cfg.init_stream}: the checkpoint's random key folded with {cfg.init_stream} "
              "(other rollouts, minibatches and levels from here on)", flush=True)
    if cfg.init_stage:
        moved = ", ".join(f"seed {m['seed']} {'within' if m['from_stage'] == m['to_stage'] else 'from'} stage "
                          f"{m['from_stage']}" for m in moves)
        print(f"[train] init_stage={cfg.init_stage}: moved {moved} (pool rebuilt for stage {cfg.init_stage}, "
              "episodes restarted)", flush=True)
    return state, cfg


MAX_CPU_DEVICES = 32  # 512 arenas / 32 devices = 16 per device, one per default minibatch


def cpu_device_count(cores: int) -> int:
    """XLA CPU devices for `cores` cores: the largest power of two <= cores, at most MAX_CPU_DEVICES, so
    the default 512 arenas and 16 minibatches split evenly (6 or 12 devices would not divide them)."""
    count = 1
    while count * 2 <= min(max(cores, 1), MAX_CPU_DEVICES):
        count *= 2
    return count


def use_cpu_cores() -> None:
    """About one XLA CPU device per core (`cpu_device_count`), so the environments split over the cores:
    XLA runs the environment's kernels single-threaded (measured: 2 devices double the steps per second
    on 2 cores). Only the host (CPU) platform is affected; `XLA_FLAGS` that already set a device count
    win. Call before JAX starts."""
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" not in flags:
        count = cpu_device_count(os.cpu_count() or 1)
        os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={count}".strip()


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if any(a in ("-h", "--help", "help") for a in argv):
        print(usage())
        return 0
    use_cpu_cores()
    import jax

    if os.environ.get("JAX_COORDINATOR_ADDRESS"):  # multi-host: one process per host
        jax.distributed.initialize(num_processes=_env_int("JAX_NUM_PROCESSES"), process_id=_env_int("JAX_PROCESS_ID"))
    try:
        cfg, run_dir, resuming = resolve(argv, jax.device_count())
    except UsageError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if jax.process_count() > 1:
        # Every process has checked the run folder before process 0 creates it (else a slower one would
        # find it existing and stop, leaving the others waiting in the first collective).
        from jax.experimental import multihost_utils
        multihost_utils.sync_global_devices("holonav_jax.train: configuration resolved")
    return run(cfg, run_dir, resuming)


def _env_int(name: str) -> int | None:
    value = os.environ.get(name)
    return int(value) if value else None


if __name__ == "__main__":
    sys.exit(main())
