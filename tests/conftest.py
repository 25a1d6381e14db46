import os
import tempfile

# XLA_FLAGS: LLVM's optimisation level 0 for the suite and its subprocesses. Compiling is most of a
# cold suite's time (an `enoto run` of the smoke preset: 17.3 s of its 26.5 s compiling at XLA's
# default level, 7.4 s of 15.5 s at 0); the numbers differ only in rounding (the smoke run's
# offline return 296.427758 against 296.427742). The whole suite, cold, on 2 cores of an AMD EPYC
# family 25 model 1 (Zen 3): 813 s at the default level, 639 s at 0 (2026-12-22). The update pins
# too compute at 0, within their tolerance of the pins written at the default (tests/test_update_pins.py).
# XLA_FLAGS set outside the suite win: `XLA_FLAGS= make test` runs everything at XLA's defaults.
TEST_XLA_FLAGS = "--xla_force_host_platform_device_count=1 --xla_backend_optimization_level=0"
os.environ.setdefault("XLA_FLAGS", TEST_XLA_FLAGS)
os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")
# One persistent compilation cache for the suite's subprocesses: the CLI and sweep tests compile the
# same smoke-sized programs again and again (an `enoto run` of the smoke preset measured 23 s cold,
# 10 s with the cache warm), and the two pytest-xdist workers' subprocesses share it (the workers
# inherit the controller's setting). Keys hash the programs, so a cache left by other code can
# only miss, never serve a wrong program.
os.environ.setdefault(
    "JAX_COMPILATION_CACHE_DIR", os.path.join(tempfile.gettempdir(), f"enoto-tests-jax-cache-{os.getuid()}")
)
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0")

import jax  # noqa: E402  (after the environment above, which JAX reads at import)
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from helpers import mappings  # noqa: E402

from enoto.data import write_hdf5  # noqa: E402

# The pytest workers themselves compile without the persistent cache; their subprocesses keep the
# folder above. In-process, jax's (de)serialisation of the offline loop's fused updates crashed a
# worker three times in test_training (a segmentation fault reading an entry, an abort writing one,
# both inside jax/_src/compilation_cache.py), and jit's in-memory cache serves a worker's repeats.
jax.config.update("jax_enable_compilation_cache", False)  # noqa: E402


@pytest.fixture(autouse=True)
def release_compiled_programs():
    """Every compiled program a worker keeps holds memory mappings of its own (one update of the
    update pins' learners: 450–1,000 of them), and Linux refuses a process's mapping beyond
    ``vm.max_map_count`` (65,530 here): a worker that had compiled every pin beside its other
    tests aborted inside XLA's compiler, and the next shared library it loaded failed to map.
    Past half the limit, jit's caches are emptied after the test, which gives the mappings back
    (1,640 → 696 after one CQL-N update); below it, tests go on sharing their programs."""
    yield
    count = mappings()
    if count is not None and count[0] > count[1] // 2:
        jax.clear_caches()


def rollout_arrays(env_id="Hopper-v5", steps=400, seed=0, max_len=60):
    """Random-policy steps in D4RL layout, episodes cut at ``max_len`` steps (timeouts)."""
    import gymnasium as gym

    env = gym.make(env_id)
    rng = np.random.default_rng(seed)
    rows = {k: [] for k in ("observations", "actions", "rewards", "next_observations", "terminals", "timeouts")}
    obs, _ = env.reset(seed=seed)
    t = 0
    for _ in range(steps):
        a = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
        nxt, r, term, trunc, _ = env.step(a)
        t += 1
        trunc = trunc or t >= max_len
        for k, v in zip(rows, (obs, a, r, nxt, term, trunc and not term)):
            rows[k].append(v)
        obs = nxt
        if term or trunc:
            obs, _ = env.reset()
            t = 0
    env.close()
    return {k: np.asarray(v) for k, v in rows.items()}


@pytest.fixture(scope="package")  # built once for the tests/ folder
def hopper_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("data") / "hopper-random-small.hdf5"
    write_hdf5(path, rollout_arrays(), {"env_id": "Hopper-v5"})
    return path


@pytest.fixture(scope="package")  # built once for the tests/ folder
def smoke_run(tmp_path_factory, hopper_file):
    """One ENOTO-CQL run of the smoke preset (with TensorBoard files), shared by the tests that
    only read its folder or copy its checkpoints."""
    import subprocess
    import sys

    out = tmp_path_factory.mktemp("runs") / "enoto"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "enoto.cli",
            "run",
            "--method",
            "enoto-cql",
            "--dataset",
            str(hopper_file),
            "--env",
            "Hopper-v5",
            "--seed",
            "0",
            "--out",
            str(out),
            "--preset",
            "smoke",
            "--no-progress",
            "--tensorboard",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    return out
