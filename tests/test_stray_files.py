"""Nothing is written outside the output folder and enoto's caches: MuJoCo's log file and
gymnasium-robotics' maze model files."""

import glob
import os
import subprocess
import sys

import pytest

from enoto import envs

SCRIPT = """
from enoto.envs import make_env
for env_id in {env_ids!r}:
    env = make_env(env_id, seed=0)
    env.step(env.action_space.sample())
    env.close()
if {maze!r}:  # the maze recipe's controller stream (enoto data make pointmaze-*)
    import numpy as np
    from enoto.generation.maze import collect
    collect("PointMaze_UMaze-v3", 20, np.zeros(2), 10, seed=0, progress=False)
"""


def test_environments_leave_no_file_in_the_working_directory_or_tmp(tmp_path):
    env_ids, maze = ["HalfCheetah-v5", "Hopper-v5"], False
    try:
        import gymnasium_robotics  # noqa: F401

        env_ids, maze = env_ids + ["PointMaze_UMaze-v3", "AntMaze_UMaze-v4"], True
    except ImportError:
        pass
    # the subprocess's own temporary folder: another test process's mazes cannot show up in it
    private_tmp, cwd = tmp_path / "tmp", tmp_path / "cwd"
    private_tmp.mkdir(), cwd.mkdir()
    proc = subprocess.run(
        [sys.executable, "-W", "always", "-c", SCRIPT.format(env_ids=env_ids, maze=maze)],
        cwd=cwd,
        env={**os.environ, "TMPDIR": str(private_tmp)},
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert list(cwd.iterdir()) == []  # no MUJOCO_LOG.TXT
    assert "settotalmass" not in proc.stdout + proc.stderr  # Gymnasium's own model, nothing the user can act on
    assert glob.glob(str(private_tmp / "ant_maze*.xml")) == []


def test_other_mujoco_warnings_reach_pythons_warnings():
    with pytest.warns(RuntimeWarning, match="MuJoCo: Nan, Inf or huge value in QACC"):
        envs._mujoco_warning("Nan, Inf or huge value in QACC at DOF 0. The simulation is unstable.")
