"""Training figures from run folders.

    python -m holonav_jax.plots runs/agent1_seed0 runs/agent2_seed0 [--out figures/] [--smooth 10]

Writes `training_success.png` (the paper's training figure: success rate over environment steps, one
line per run and seed, curriculum stage switches marked), `training_stage.png` (the curriculum stage over
environment steps, one step line per run and seed: who gets where first) and `reward_terms.png` (the mean
of every reward term per step over time, one panel per term) into `--out`. One colour per run folder, or with
`--color-by agent` per agent (several runs of one agent, e.g. seeds); one line style per seed.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from holonav_jax import cli
from holonav_jax.rewards import TERMS
from holonav_jax.run_csv import read_whole_rows


class RunFolderError(ValueError):
    """A folder that cannot be plotted: raised with a message that names it."""


def read_run(run_dir: Path, warn=None) -> dict[int, dict[str, np.ndarray]]:
    """seed -> column -> values (float, NaN where empty) of a run's metrics.csv. Rows cut short (a run
    killed while writing, or still training) are left out, with a note to `warn`."""
    path = Path(run_dir) / "metrics.csv"
    if not path.is_file():
        raise RunFolderError(f"{run_dir} is not a run folder (no metrics.csv)")
    read = read_whole_rows(path)
    if read.cut_short and warn:
        warn(f"note: {path}: left out {read.cut_short} row(s) cut short (a run killed while writing, or still "
             "training)")
    missing = [c for c in ("seed", "env_steps", "stage", "episodes", "success_rate") if c not in read.columns]
    if missing:
        raise RunFolderError(f"{path}: no {', '.join(missing)} column(s); is it a training run's metrics.csv?")
    if not read.rows:
        raise RunFolderError(f"{path} has no rows yet (nothing to plot)")
    by_seed: dict[int, dict[str, list[float]]] = {}
    for line, row in enumerate(read.rows, start=2):
        try:
            seed = int(row["seed"])
        except ValueError:
            raise RunFolderError(f"{path} line {line}: seed is {row['seed']!r}, not a whole number") from None
        cols = by_seed.setdefault(seed, {k: [] for k in row})
        for k, v in row.items():
            try:
                cols[k].append(float(v) if v != "" else np.nan)
            except ValueError:
                raise RunFolderError(f"{path} line {line}: {k} is {v!r}, not a number") from None
    return {s: {k: np.asarray(v) for k, v in cols.items()} for s, cols in by_seed.items()}


def read_agent(run_dir: Path) -> int:
    """The agent number (paper Table I) a run folder was trained as, from its config.yaml (the `agent`
    key alone, so a folder written by another version of the trainer reads too)."""
    import yaml

    path = Path(run_dir) / "config.yaml"
    if not path.is_file():
        raise RunFolderError(f"{run_dir} is not a run folder (no config.yaml)")
    try:
        agent = (yaml.safe_load(path.read_text()) or {}).get("agent")
    except (yaml.YAMLError, AttributeError) as err:  # AttributeError: a YAML text that is not a mapping
        raise RunFolderError(f"{path}: not a run's config ({str(err).splitlines()[0]})") from None
    if not isinstance(agent, int):
        raise RunFolderError(f"{path}: no agent number (agent: {agent!r})")
    return agent


def run_labels(run_dirs: list[str]) -> list[str]:
    """A label per run folder for the legends and the summary: its name, or the path as given where two
    folders share a name (runs/a1 and docs/runs/a1). A folder listed twice is an error."""
    resolved = [Path(r).resolve() for r in run_dirs]
    for i, path in enumerate(resolved):
        if path in resolved[:i]:
            raise RunFolderError(f"{run_dirs[i]} is listed twice")
    names = [path.name for path in resolved]
    return [name if names.count(name) == 1 else str(Path(given)) for name, given in zip(names, run_dirs)]


def smoothed_success(cols: dict[str, np.ndarray], window: int) -> np.ndarray:
    """Success rate over the last `window` updates, weighted by the episodes each finished."""
    episodes = np.nan_to_num(cols["episodes"])
    successes = np.nan_to_num(cols["success_rate"]) * episodes
    kernel = np.ones(max(window, 1))
    num = np.convolve(successes, kernel)[: len(successes)]
    den = np.convolve(episodes, kernel)[: len(episodes)]
    return np.where(den > 0, num / np.maximum(den, 1e-9), np.nan)


def trailing_mean(values: np.ndarray, window: int) -> np.ndarray:
    """Mean over the last `window` entries (fewer at the start)."""
    kernel = np.ones(max(window, 1))
    total = np.convolve(values, kernel)[: len(values)]
    count = np.convolve(np.ones_like(values), kernel)[: len(values)]
    return total / count


def stage_curve(cols: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """(env steps, stage) as a step function from env step 0, for `drawstyle="steps-pre"`: the stage
    between x[i-1] and x[i] is y[i]. A metrics row's env_steps count the steps after its update, so the
    update trained in `stage[i]` covers the steps from `env_steps[i-1]` (0 for the first) to `env_steps[i]`."""
    stage = cols["stage"]
    return np.concatenate([[0.0], cols["env_steps"]]), np.concatenate([stage[:1], stage])


def stage_switches(cols: dict[str, np.ndarray]) -> list[tuple[float, int]]:
    """(env steps, new stage) of every curriculum switch: at the end of the last update of the old stage,
    i.e. `env_steps[i-1]` for the first row `i` of the new stage (as in stage_history.csv)."""
    stage, steps = cols["stage"], cols["env_steps"]
    return [(float(steps[i - 1]), int(stage[i])) for i in np.nonzero(np.diff(stage) != 0)[0] + 1]


SEED_STYLES = ["-", "--", "-.", (0, (1, 1))]
# The stage numbers above the success figure: two closer than this (a fraction of the x axis) go in
# different rows, each row this much higher (a fraction of the axes' height), at most this many rows.
SWITCH_LABEL_GAP = 0.025
SWITCH_LABEL_ROW_HEIGHT = 0.045
SWITCH_LABEL_ROWS = 4


def label_rows(positions: list[float]) -> list[int]:
    """A row (0 = lowest) for each label at `positions` (fractions of the axis), so that labels closer
    than SWITCH_LABEL_GAP share no row: each label takes the lowest row whose last label is far enough
    left of it (the top row when none is)."""
    last_in_row: list[float] = []
    rows = [0] * len(positions)
    for i in sorted(range(len(positions)), key=lambda k: positions[k]):
        row = next((r for r, x in enumerate(last_in_row) if positions[i] - x >= SWITCH_LABEL_GAP),
                   len(last_in_row))
        row = min(row, SWITCH_LABEL_ROWS - 1)
        if row == len(last_in_row):
            last_in_row.append(positions[i])
        last_in_row[row] = positions[i]
        rows[i] = row
    return rows
STAGE_LINE_SPREAD = 0.36  # total vertical spread of the stage lines (in stages), so equal stages stay visible


def line_styles(runs: dict[str, dict], groups: dict[str, object]) -> dict[tuple[str, int], tuple[str, object]]:
    """(run label, seed) -> (colour, line style): one colour per group (a run, or an agent over several
    runs), one line style per seed within the group, in order."""
    import matplotlib.pyplot as plt

    palette = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    colours = {g: palette[i % len(palette)] for i, g in enumerate(dict.fromkeys(groups[label] for label in runs))}
    used: dict[object, int] = {}
    styles = {}
    for label, seeds in runs.items():
        group = groups[label]
        for seed in seeds:
            styles[(label, seed)] = (colours[group], SEED_STYLES[used.get(group, 0) % len(SEED_STYLES)])
            used[group] = used.get(group, 0) + 1
    return styles


def plot_success(runs: dict[str, dict], out: Path, window: int, styles: dict | None = None) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    styles = styles or line_styles(runs, {label: label for label in runs})
    fig, ax = plt.subplots(figsize=(9, 4.8))
    switches = []  # (env steps, new stage, colour) of every run's switches
    for label, seeds in runs.items():
        for seed, cols in seeds.items():
            color, style = styles[(label, seed)]
            steps = cols["env_steps"]
            name = label if len(seeds) == 1 else f"{label} seed {seed}"
            ax.plot(steps, smoothed_success(cols, window), color=color, ls=style, label=name, lw=1.4)
            for at, stage in stage_switches(cols):
                ax.axvline(at, color=color, lw=0.6, ls=":", alpha=0.7)
                switches.append((at, stage, color))
    x_max = max(float(cols["env_steps"][-1]) for seeds in runs.values() for cols in seeds.values())
    rows = label_rows([at / x_max if x_max > 0 else 0.0 for at, _, _ in switches])
    for (at, stage, color), row in zip(switches, rows):
        ax.annotate(f"{stage}", (at, 1.01 + SWITCH_LABEL_ROW_HEIGHT * row), color=color, fontsize=8, ha="center",
                    xycoords=("data", "axes fraction"))
    ax.set_xlabel("environment steps")
    ax.set_ylabel(f"success rate ({window}-update window)")
    ax.set_ylim(0, 1)
    ax.set_title("Training success; dotted lines: curriculum stage switches (number = new stage)", fontsize=10,
                 pad=14 + 11 * max(rows, default=0))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    path = out / "training_success.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_stage(runs: dict[str, dict], out: Path, styles: dict | None = None) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    styles = styles or line_styles(runs, {label: label for label in runs})
    lines = [(label, seed, cols) for label, seeds in runs.items() for seed, cols in seeds.items()]
    offsets = np.linspace(-0.5, 0.5, len(lines)) * STAGE_LINE_SPREAD if len(lines) > 1 else [0.0]
    fig, ax = plt.subplots(figsize=(9, 4.2))
    for (label, seed, cols), offset in zip(lines, offsets):
        color, style = styles[(label, seed)]
        x, y = stage_curve(cols)
        name = label if len(runs[label]) == 1 else f"{label} seed {seed}"
        ax.plot(x, y + offset, color=color, ls=style, lw=1.4, drawstyle="steps-pre", label=name)
    stages = sorted({int(s) for _, _, cols in lines for s in cols["stage"]})
    ax.set_yticks(range(stages[0], stages[-1] + 1))
    ax.set_xlabel("environment steps")
    ax.set_ylabel("curriculum stage")
    ax.set_title("Curriculum stage (lines offset slightly so that equal stages stay apart)", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right", ncol=2)
    fig.tight_layout()
    path = out / "training_stage.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_reward_terms(runs: dict[str, dict], out: Path, window: int, styles: dict | None = None) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    styles = styles or line_styles(runs, {label: label for label in runs})
    cols_n = 4
    rows_n = int(np.ceil(len(TERMS) / cols_n))
    fig, axes = plt.subplots(rows_n, cols_n, figsize=(14, 3 * rows_n), squeeze=False)
    for ax, term in zip(axes.flat, TERMS):
        for label, seeds in runs.items():
            for seed, cols in seeds.items():
                color, style = styles[(label, seed)]
                y = trailing_mean(np.nan_to_num(cols[f"reward_{term}"]), window)
                name = label if len(seeds) == 1 else f"{label} s{seed}"
                ax.plot(cols["env_steps"], y, color=color, ls=style, lw=1, label=name)
        ax.set_title(term, fontsize=10)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(TERMS):]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=7)
    fig.supxlabel("environment steps")
    fig.supylabel("mean reward per step")
    fig.tight_layout()
    path = out / "reward_terms.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def summary_table(runs: dict[str, dict], window: int) -> str:
    """Markdown: per run and seed, the env steps at which each stage was first trained on, and the
    success rate over the last `window` updates (episode-weighted)."""
    stages = sorted({int(s) for seeds in runs.values() for cols in seeds.values() for s in cols["stage"]})
    lines = ["| run | seed | " + " | ".join(f"stage {s} from" for s in stages) + " | env steps | final success |",
             "|---|---|" + "---|" * len(stages) + "---|---|"]
    for label, seeds in runs.items():
        for seed, cols in seeds.items():
            steps, stage = cols["env_steps"], cols["stage"].astype(int)
            first = []
            for s in stages:
                hit = np.nonzero(stage == s)[0]
                # A row's env_steps count the steps after its update; the stage began before it.
                started = steps[hit[0] - 1] if len(hit) and hit[0] > 0 else 0
                first.append(f"{int(started):,}" if len(hit) else "–")
            final = smoothed_success(cols, window)[-1]
            lines.append(f"| {label} | {seed} | " + " | ".join(first) + f" | {int(steps[-1]):,} | {final:.2f} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("runs", nargs="+", help="run folders (runs/<name>)")
    ap.add_argument("--out", default=".", help="folder for the PNGs")
    ap.add_argument("--smooth", type=int, default=10, help="updates in the smoothing window")
    ap.add_argument("--summary", action="store_true", help="also print when each stage was reached (markdown)")
    ap.add_argument("--color-by", choices=("run", "agent"), default="run",
                    help="one colour per run folder, or per agent (runs of one agent share it)")
    args = ap.parse_args(argv)
    if args.smooth < 1:
        print(f"error: --smooth: must be >= 1 update, got {args.smooth}", file=sys.stderr)
        return 2
    try:
        labels = run_labels(args.runs)
        runs = {label: read_run(Path(r), warn=lambda msg: print(msg, file=sys.stderr))
                for label, r in zip(labels, args.runs)}
        groups = {label: (read_agent(Path(r)) if args.color_by == "agent" else label)
                  for label, r in zip(labels, args.runs)}
    except RunFolderError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    problem = cli.unwritable_folder(args.out)
    if problem:
        print(f"error: --out: {problem}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    styles = line_styles(runs, groups)
    for path in (plot_success(runs, out, args.smooth, styles), plot_stage(runs, out, styles),
                 plot_reward_terms(runs, out, args.smooth, styles)):
        print(f"wrote {path}")
    if args.summary:
        print(summary_table(runs, args.smooth))
    return 0


if __name__ == "__main__":
    sys.exit(main())
