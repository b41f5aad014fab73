"""What a training run's folder holds, by name: read without importing jax or orbax (so a command line
that names a run can be checked at once).

    runs/<name>/config.yaml              the resolved TrainConfig
    runs/<name>/checkpoints/<update>/    orbax checkpoints, one folder per update
"""

from __future__ import annotations

from pathlib import Path

CONFIG_FILE = "config.yaml"
CHECKPOINT_DIR = "checkpoints"


def locate(path: Path) -> tuple[Path, int | None] | None:
    """(run folder, checkpoint update or None for the latest) that `path` names: a run folder (one that
    holds `config.yaml`) or one of its checkpoints (`<run>/checkpoints/<update>`, kept or not); None if
    neither (a path the file system cannot look at, e.g. a name too long, included)."""
    try:
        if (path / CONFIG_FILE).is_file():
            return path, None
        if path.name.isdigit() and path.parent.name == CHECKPOINT_DIR and (path.parent.parent / CONFIG_FILE).is_file():
            return path.parent.parent, int(path.name)
    except OSError:
        pass
    return None


def saved_checkpoints(run_dir: Path) -> list[int]:
    """The updates of the complete checkpoints in a run folder, oldest first (orbax writes a checkpoint
    under a temporary name and renames it to its step when complete)."""
    folder = run_dir / CHECKPOINT_DIR
    return sorted(int(p.name) for p in folder.iterdir() if p.name.isdigit()) if folder.is_dir() else []
