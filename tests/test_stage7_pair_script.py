"""experiments/stage7_map_kind_pair.sh refuses, before it trains or writes anything, a folder that is
not a trained run and outputs that exist."""

import subprocess
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "experiments" / "stage7_map_kind_pair.sh"


def _run(*args, cwd, env_extra=None):
    return subprocess.run(["bash", str(SCRIPT), *args], cwd=cwd, capture_output=True, text=True,
                          env={"PATH": "/usr/bin:/bin", **(env_extra or {})}, timeout=60)


def _listing(root):
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


def test_a_folder_without_a_config_is_refused(tmp_path):
    (tmp_path / "runs" / "a1").mkdir(parents=True)
    got = _run("runs/a1", cwd=tmp_path)
    assert got.returncode == 2
    assert "runs/a1/config.yaml not found" in got.stderr
    assert _listing(tmp_path) == ["runs", "runs/a1"]


def test_an_existing_output_is_refused_and_nothing_is_written(tmp_path):
    run = tmp_path / "runs" / "a6_s2"
    run.mkdir(parents=True)
    (run / "config.yaml").write_text("agent: 6\nseed: 2\nnum_seeds: 1\ntotal_steps: 8000000\n")
    (tmp_path / "runs" / "a6_s2_s7mixed").mkdir()
    before = _listing(tmp_path)
    got = _run("runs/a6_s2/", cwd=tmp_path)
    assert got.returncode == 2
    assert "runs/a6_s2_s7mixed exists; nothing was started" in got.stderr
    assert _listing(tmp_path) == before
    # the evaluation folders are named from the run's agent, seed and TOTAL_STEPS
    (tmp_path / "runs" / "a6_s2_s7mixed").rmdir()
    (tmp_path / "out" / "eval_office_40m_agent6_12M_stage7_map_kind_seed2").mkdir(parents=True)
    got = _run("runs/a6_s2", cwd=tmp_path, env_extra={"TOTAL_STEPS": "12000000", "DOCS": "out"})
    assert got.returncode == 2
    assert "out/eval_office_40m_agent6_12M_stage7_map_kind_seed2 exists" in got.stderr
    assert not (tmp_path / "runs" / "a6_s2_12M").exists()


def test_a_tag_ends_every_output_name_and_a_bad_tag_is_refused(tmp_path):
    """TAG=r1 (a second pair from the same run): the runs, logs and evaluation folders all end in _r1, so
    the first pair's outputs do not stop it and its own existing ones do."""
    run = tmp_path / "runs" / "a3_s2"
    run.mkdir(parents=True)
    (run / "config.yaml").write_text("agent: 3\nseed: 2\nnum_seeds: 1\ntotal_steps: 8000000\n")
    for first in ("runs/a3_s2_12M", "runs/a3_s2_s7mixed", "docs/eval_12M_stage7_map_kind_agent3_seed2"):
        (tmp_path / first).mkdir(parents=True)
    env = {"TOTAL_STEPS": "12000000", "TAG": "r1"}
    for output in ("runs/a3_s2_12M_r1", "runs/a3_s2_s7mixed_r1", "runs/a3_s2_12M_r1.log", "runs/a3_s2_s7mixed_r1.log",
                   "docs/eval_12M_stage7_map_kind_agent3_seed2_r1",
                   "docs/eval_office_40m_agent3_12M_stage7_map_kind_seed2_r1"):
        (tmp_path / output).mkdir(parents=True)
        before = _listing(tmp_path)
        got = _run("runs/a3_s2", cwd=tmp_path, env_extra=env)
        assert got.returncode == 2 and f"{output} exists; nothing was started" in got.stderr, got.stderr
        assert _listing(tmp_path) == before
        (tmp_path / output).rmdir()
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    (bin_dir / "python").write_text("#!/bin/sh\nexit 1\n")  # a python that cannot import jax
    (bin_dir / "python").chmod(0o755)
    got = _run("runs/a3_s2", cwd=tmp_path, env_extra={**env, "PATH": f"{bin_dir}:/usr/bin:/bin"})
    assert got.returncode == 2 and "exists" not in got.stderr and "cannot import jax" in got.stderr, got.stderr
    got = _run("runs/a3_s2", cwd=tmp_path, env_extra={**env, "TAG": "r/1"})
    assert got.returncode == 2 and "TAG=r/1 must be letters, digits and _ only" in got.stderr


def test_an_existing_log_or_a_fraction_of_a_million_steps_is_refused(tmp_path):
    run = tmp_path / "runs" / "a1_s0"
    run.mkdir(parents=True)
    (run / "config.yaml").write_text("agent: 1\nseed: 0\nnum_seeds: 1\ntotal_steps: 8000000\n")
    (tmp_path / "runs" / "a1_s0_16M.log").write_text("an earlier training's log\n")
    before = _listing(tmp_path)
    got = _run("runs/a1_s0", cwd=tmp_path)
    assert got.returncode == 2 and "runs/a1_s0_16M.log exists; nothing was started" in got.stderr
    got = _run("runs/a1_s0", cwd=tmp_path, env_extra={"TOTAL_STEPS": "12500000"})  # would be named _12M
    assert got.returncode == 2 and "TOTAL_STEPS=12500000 must be a whole number of millions" in got.stderr
    (run / "config.yaml").write_text("agent: 1\nseed: 0\nnum_seeds: 2\ntotal_steps: 8000000\n")
    got = _run("runs/a1_s0", cwd=tmp_path)
    assert got.returncode == 2 and "runs/a1_s0 trains several seeds (num_seeds)" in got.stderr
    assert _listing(tmp_path) == before


def test_a_python_without_the_project_is_refused_before_anything_is_copied(tmp_path):
    """Started outside the virtualenv, both trainings would fail after the run was copied, and the copy
    would block the next try."""
    run = tmp_path / "runs" / "a1_s0"
    run.mkdir(parents=True)
    (run / "config.yaml").write_text("agent: 1\nseed: 0\nnum_seeds: 1\ntotal_steps: 8000000\n")
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    (bin_dir / "python").write_text("#!/bin/sh\nexit 1\n")  # a python that cannot import jax
    (bin_dir / "python").chmod(0o755)
    before = _listing(tmp_path)
    got = _run("runs/a1_s0", cwd=tmp_path, env_extra={"PATH": f"{bin_dir}:/usr/bin:/bin"})
    assert got.returncode == 2 and "cannot import jax and holonav_jax" in got.stderr
    assert _listing(tmp_path) == before


def test_a_run_without_a_checkpoint_is_refused_before_anything_is_written(tmp_path):
    """The pair starts both trainings from the source's latest checkpoint: a run folder without one
    (a training stopped before its first save) is refused, and not even the office map is written."""
    import sys

    run = tmp_path / "runs" / "a1_s0"
    (run / "checkpoints" / "8.orbax-checkpoint-tmp-1").mkdir(parents=True)  # an unfinished save
    (run / "config.yaml").write_text("agent: 1\nseed: 0\nnum_seeds: 1\ntotal_steps: 8000000\n")
    before = _listing(tmp_path)
    python_dir = str(Path(sys.executable).parent)  # the virtualenv's python, which imports the project
    got = _run("runs/a1_s0", cwd=tmp_path, env_extra={"PATH": f"{python_dir}:/usr/bin:/bin"})
    assert got.returncode == 2 and "runs/a1_s0 has no checkpoint; nothing was started" in got.stderr
    assert _listing(tmp_path) == before


def test_a_named_checkpoint_the_run_does_not_keep_is_refused(tmp_path):
    """`runs/<run>/checkpoints/<update>` pairs from that checkpoint instead of the latest: one the run
    does not keep (complete), or a name that is no update, is refused before anything is written, and
    the outputs are still named from the run's agent and seed."""
    import sys

    run = tmp_path / "runs" / "a6_s0"
    for name in ("200", "240", "248", "256.orbax-checkpoint-tmp-3"):
        (run / "checkpoints" / name).mkdir(parents=True)
    (run / "config.yaml").write_text("agent: 6\nseed: 0\nnum_seeds: 1\ntotal_steps: 8000000\n")
    before = _listing(tmp_path)
    env = {"PATH": f"{Path(sys.executable).parent}:/usr/bin:/bin"}
    for update in ("256", "244"):
        got = _run(f"runs/a6_s0/checkpoints/{update}/", "init_stage=7", cwd=tmp_path, env_extra=env)
        assert got.returncode == 2, got.stderr
        assert f"runs/a6_s0 has no complete checkpoint {update} (it keeps: 200 240 248)" in got.stderr
    got = _run("runs/a6_s0/checkpoints/latest", cwd=tmp_path, env_extra=env)
    assert got.returncode == 2 and "runs/a6_s0/checkpoints/latest is not a checkpoint" in got.stderr
    (tmp_path / "docs" / "eval_16M_stage7_map_kind_agent6_seed0").mkdir(parents=True)
    got = _run("runs/a6_s0/checkpoints/240", cwd=tmp_path, env_extra=env)
    assert got.returncode == 2 and "docs/eval_16M_stage7_map_kind_agent6_seed0 exists" in got.stderr
    assert _listing(tmp_path) == sorted(before + ["docs", "docs/eval_16M_stage7_map_kind_agent6_seed0"])


def test_a_named_checkpoint_is_where_both_trainings_start(tmp_path):
    """A kept checkpoint (also written 0240, or with a trailing slash) is the `init_from` of both
    trainings, which get the extra arguments (a stand-in python records the trainer's arguments and
    fails, so the script stops before any evaluation)."""
    import sys

    run = tmp_path / "runs" / "a6_s0"
    for name in ("200", "240", "248"):
        (run / "checkpoints" / name).mkdir(parents=True)
    (run / "config.yaml").write_text("agent: 6\nseed: 0\nnum_seeds: 1\ntotal_steps: 8000000\n")
    (tmp_path / "office.yaml").write_text("a map\n")
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    (bin_dir / "python").write_text(
        f'#!/bin/sh\nif [ "$1 $2" = "-m holonav_jax.train" ]; then echo "$@" >> "{tmp_path}/trainer_args"; exit 3; fi\n'
        f'exec "{sys.executable}" "$@"\n')
    (bin_dir / "python").chmod(0o755)
    env = {"PATH": f"{bin_dir}:/usr/bin:/bin", "OFFICE_MAP": "office.yaml"}
    for given in ("runs/a6_s0/checkpoints/0240/", "runs/a6_s0/checkpoints/240"):
        got = _run(given, "init_stage=7", cwd=tmp_path, env_extra=env)
        assert got.returncode == 3 and "== runs/a6_s0 (agent 6, seed 0, update 240)" in got.stdout, got.stderr
        args = (tmp_path / "trainer_args").read_text().splitlines()
        assert len(args) == 2 and all("init_from=runs/a6_s0/checkpoints/240 " in a for a in args)
        assert all(a.endswith(" init_stage=7") for a in args) and sum("env.stages.map_kind" in a for a in args) == 1
        for leftover in ("trainer_args", "runs/a6_s0_16M.log", "runs/a6_s0_s7mixed.log"):
            (tmp_path / leftover).unlink()


EVAL_SCRIPT = SCRIPT.parent / "stage7_pair_eval.sh"


def test_the_evaluation_half_refuses_what_it_cannot_evaluate_and_writes_nothing(tmp_path):
    """stage7_pair_eval.sh: a start that is not a checkpoint, output folders that exist, a missing
    office map and a run that kept no checkpoint after the start, all before any evaluation."""
    import sys

    env = {"PATH": f"{Path(sys.executable).parent}:/usr/bin:/bin"}
    for name, updates in (("src", [248]), ("a", [248, 280, 312]), ("b", [248])):
        run = tmp_path / "runs" / name
        for u in updates:
            (run / "checkpoints" / str(u)).mkdir(parents=True)
        (run / "config.yaml").write_text("agent: 1\nseed: 0\nnum_seeds: 1\n"
                                         + ("init_from: runs/src/checkpoints/248\n" if name != "src" else ""))
    (tmp_path / "maps").mkdir()
    before = _listing(tmp_path)

    def run(*args):
        return subprocess.run(["bash", str(EVAL_SCRIPT), *args], cwd=tmp_path, capture_output=True, text=True,
                              env=env, timeout=60)

    got = run("runs/src/checkpoints/248", "runs/a")
    assert got.returncode == 2 and "usage: stage7_pair_eval.sh" in got.stderr
    got = run("runs/src", "runs/a", "runs/b", "out/s", "out/o")
    assert got.returncode == 2 and "runs/src is not a run's checkpoint" in got.stderr
    got = run("runs/src/checkpoints/248", "runs/a", "runs/b", "out/s", "out/o")
    assert got.returncode == 2 and "maps/office.yaml not found" in got.stderr
    (tmp_path / "maps" / "office.yaml").write_text("image: office.pgm\n")
    got = run("runs/src/checkpoints/248", "runs/a", "runs/b", "out/s", "out/o")
    assert got.returncode == 2 and "runs/b kept no checkpoint after update 248; nothing was evaluated" in got.stderr
    (tmp_path / "out" / "o").mkdir(parents=True)
    got = run("runs/src/checkpoints/248", "runs/a", "runs/a", "out/s", "out/o")
    assert got.returncode == 2 and "out/o exists; nothing was evaluated" in got.stderr
    (tmp_path / "out" / "o").rename(tmp_path / "out" / "s")
    got = run("runs/src/checkpoints/248", "runs/a", "runs/a", "out/s", "out/o")
    assert got.returncode == 2 and "out/s exists; nothing was evaluated" in got.stderr
    (tmp_path / "out" / "s").rmdir()
    (tmp_path / "out").rmdir()
    got = run("runs/src/checkpoints/248", "runs/a", "elsewhere/b", "out/s", "out/o")
    assert got.returncode == 2 and "must be in one folder" in got.stderr
    got = run("runs/src/checkpoints/248", "runs/a", "runs/missing", "out/s", "out/o")
    assert got.returncode == 2 and "runs/missing/config.yaml not found" in got.stderr
    (tmp_path / "runs" / "b" / "config.yaml").write_text("agent: 1\nseed: 0\nnum_seeds: 2\n")
    got = run("runs/src/checkpoints/248", "runs/a", "runs/b", "out/s", "out/o")
    assert got.returncode == 2 and "runs/b trains several seeds" in got.stderr
    (tmp_path / "runs" / "b" / "config.yaml").write_text(
        "agent: 1\nseed: 0\nnum_seeds: 1\ninit_from: runs/a/checkpoints/248\n")
    got = run("runs/src/checkpoints/248", "runs/a", "runs/b", "out/s", "out/o")  # b started elsewhere: said
    assert got.returncode == 2
    assert "note: runs/b started from runs/a/checkpoints/248, not runs/src/checkpoints/248" in got.stderr
    assert "note: runs/a" not in got.stderr
    assert _listing(tmp_path) == sorted(before + ["maps/office.yaml"])
