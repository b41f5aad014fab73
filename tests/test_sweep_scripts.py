"""experiments/sweep_agents.sh and experiments/reproduce_paper.sh, driven with a stand-in `python` that
records its arguments (nothing trains): what each agent is started with, that a rerun resumes the
agents whose folders exist, and that settings the plots and the evaluation could not follow are refused."""

import subprocess
from pathlib import Path

EXPERIMENTS = Path(__file__).resolve().parents[1] / "experiments"
# Records each call's arguments, one call per line; as `-m holonav_jax.train` it makes the run folder.
FAKE_PYTHON = """#!/bin/bash
echo "$*" >> "$CALLS"
if [[ "$1 $2" == "-m holonav_jax.train" ]]; then
  runs_dir=runs; name=""
  for arg in "$@"; do
    case "$arg" in runs_dir=*) runs_dir=${arg#runs_dir=} ;; name=*) name=${arg#name=} ;; esac
  done
  [[ -z "$name" ]] || mkdir -p "$runs_dir/$name"
fi
"""


def _run(script, *args, cwd: Path, env_extra=None):
    bin_dir = cwd / "bin"
    bin_dir.mkdir(exist_ok=True)
    (bin_dir / "python").write_text(FAKE_PYTHON)
    (bin_dir / "python").chmod(0o755)
    env = {"PATH": f"{bin_dir}:/usr/bin:/bin", "CALLS": str(cwd / "calls.txt"), **(env_extra or {})}
    got = subprocess.run(["bash", str(EXPERIMENTS / script), *args], cwd=cwd, capture_output=True, text=True,
                         env=env, timeout=60)
    calls = (cwd / "calls.txt").read_text().splitlines() if (cwd / "calls.txt").exists() else []
    return got, calls


def test_the_sweep_trains_each_agent_and_a_rerun_resumes_the_existing_folders(tmp_path):
    got, calls = _run("sweep_agents.sh", "total_steps=1000", "seed=3", "num_envs=8", "runs_dir=out",
                      cwd=tmp_path, env_extra={"AGENTS": "1 2"})
    assert got.returncode == 0, got.stderr
    assert calls == ["-m holonav_jax.train agent=1 name=agent1_seed3 total_steps=1000 seed=3 num_envs=8 runs_dir=out",
                     "-m holonav_jax.train agent=2 name=agent2_seed3 total_steps=1000 seed=3 num_envs=8 runs_dir=out"]
    (tmp_path / "calls.txt").unlink()
    got, calls = _run("sweep_agents.sh", "total_steps=2000", "seed=3", "num_envs=8", "runs_dir=out",
                      "progress=log", cwd=tmp_path, env_extra={"AGENTS": "1 2 3"})
    assert got.returncode == 0, got.stderr
    assert calls == ["-m holonav_jax.train resume=out/agent1_seed3 total_steps=2000 progress=log",
                     "-m holonav_jax.train resume=out/agent2_seed3 total_steps=2000 progress=log",
                     "-m holonav_jax.train agent=3 name=agent3_seed3 total_steps=2000 seed=3 num_envs=8 "
                     "runs_dir=out progress=log"]
    assert "out/agent1_seed3 exists; resuming it" in got.stdout


def test_the_sweep_refuses_settings_it_chooses_itself(tmp_path):
    for arg in ("agent=2", "resume=runs/x", "init_from=runs/x"):
        got, calls = _run("sweep_agents.sh", arg, cwd=tmp_path)
        assert got.returncode == 2 and f"do not pass {arg.split('=')[0]}=" in got.stderr
        assert calls == []


def test_reproduce_paper_refuses_a_seed_or_folder_its_plots_would_not_find(tmp_path):
    for arg in ("seed=1", "name=x", "runs_dir=elsewhere"):
        got, calls = _run("reproduce_paper.sh", arg, cwd=tmp_path)
        assert got.returncode == 2 and f"do not pass {arg.split('=')[0]}=" in got.stderr
        assert "set SEED= or OUT= instead" in got.stderr
        assert calls == [] and not (tmp_path / "paper").exists()


def test_reproduce_paper_trains_plots_and_evaluates_the_same_folders(tmp_path):
    got, calls = _run("reproduce_paper.sh", "num_envs=8", cwd=tmp_path,
                      env_extra={"AGENTS": "1 2", "OUT": "quick", "SEED": "2", "TOTAL_STEPS": "1000", "EPISODES": "3"})
    assert got.returncode == 0, got.stderr
    assert calls == [
        "-m holonav_jax.train agent=1 name=agent1_seed2 total_steps=1000 seed=2 runs_dir=quick/runs num_envs=8",
        "-m holonav_jax.train agent=2 name=agent2_seed2 total_steps=1000 seed=2 runs_dir=quick/runs num_envs=8",
        "-m holonav_jax.plots quick/runs/agent1_seed2 quick/runs/agent2_seed2 --out quick/figures",
        "-m holonav_jax.evaluate planners=quick/runs/agent1_seed2,quick/runs/agent2_seed2,dwa,mppi,teb "
        "scenarios=all episodes=3 out=quick/evaluation overwrite=true"]
