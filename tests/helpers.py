"""Small helpers the learner tests share."""

import jax.numpy as jnp

from enoto.bench import synthetic_data

METHOD_OF = {"sacn": "enoto-cql", "iql": "iql", "pex": "pex", "awac": "awac", "br": "br", "lapo": "enoto-lapo"}
"""Per registered learner, a method whose offline and online configs exercise it."""


def tiny_batch(seed: int = 0, size: int = 8) -> dict:
    """A batch of ``size`` synthetic transitions, observations 5-d and actions 2-d, as jax arrays."""
    return {k: jnp.asarray(v) for k, v in synthetic_data(size, 5, 2, seed).items()}


def cli_main(capsys, *args) -> tuple[int, str, str]:
    """`enoto ARGS` in this process: (exit code, stdout, stderr); ``capsys`` or ``capfd`` (the latter
    also takes what native code writes to the stderr file, as a subprocess's stderr would)."""
    import pytest

    from enoto.cli import main as cli

    with pytest.raises(SystemExit) as e:
        cli.main([str(a) for a in args])
        raise SystemExit(0)
    out = capsys.readouterr()
    return e.value.code, out.out, out.err


def crash_after_online_step(out, step: int = 150) -> dict:
    """Make the run folder ``out`` look like a run killed after its online checkpoint at ``step``
    (the smoke preset's only one before the end): everything written later is removed. Returns
    the replay saved beside that checkpoint (``training.load_replay``), to compare with the
    resumed run's."""
    import json

    from enoto.run.folder import RunFolder
    from enoto.run.logger import read_metrics
    from enoto.run.replay_files import load_replay

    folder = RunFolder(out)
    saved = load_replay(folder, "latest")
    folder.checkpoint("online_final").unlink()
    for name in folder.replay_names("final"):
        folder.replay_file(name, "final").unlink()
    kept = [r for r in read_metrics(out / "metrics.jsonl") if r["phase"] == "offline" or r["step"] <= step]
    (out / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in kept))
    return saved


def assert_resumed(out, saved: dict, online_steps: int = 300, step: int = 150, whole_episodes: bool = False) -> None:
    """The run in ``out``, resumed after :func:`crash_after_online_step`, completed without logging
    a step twice, and the replay it resumed with was ``saved``, column for column and row for row
    (a FIFO buffer that only grows here: the saved rows are the final buffer's first rows; one
    transition per online step, or, ``whole_episodes``, only ended episodes, as Cal-QL's bound stores them)."""
    import numpy as np

    from enoto.run.folder import RunFolder
    from enoto.run.logger import read_metrics
    from enoto.run.replay_files import load_replay

    resumed = read_metrics(out / "metrics.jsonl")
    keys = [(r["kind"], r["phase"], r["step"]) for r in resumed]
    assert len(keys) == len(set(keys)), "no step may be logged twice"
    assert max(r["step"] for r in resumed if r["phase"] == "online") == online_steps
    assert (out / "checkpoints" / "online_final.ckpt").exists()
    csv_rows = (out / "evaluations.csv").read_text().strip().splitlines()[1:]
    assert len(csv_rows) == sum(1 for r in resumed if r["kind"] == "eval")
    final = load_replay(RunFolder(out), "final")
    assert sorted(final) == sorted(saved) and "buffer" in saved
    assert sorted(final["buffer"]) == sorted(saved["buffer"])
    n, size = int(saved["buffer"]["size"]), int(final["buffer"]["size"])
    if whole_episodes:
        assert 0 < n <= size
    else:
        assert n >= step and size == n + online_steps - step
    for column, rows in saved["buffer"].items():
        if column not in ("size", "cursor"):
            np.testing.assert_array_equal(final["buffer"][column][:n], rows[:n], err_msg=column)


def random_episodes(env, episodes: int):
    """``episodes`` episodes of uniformly random actions in ``env`` (a Minari ``DataCollector``
    records them), episode k reset and its action space seeded with k; returns ``env``."""
    for k in range(episodes):
        env.reset(seed=k)
        env.action_space.seed(k)
        while not any(env.step(env.action_space.sample())[2:4]):  # until terminated or truncated
            pass
    return env


def mappings() -> tuple[int, int] | None:
    """(this process's memory mappings, the most Linux gives one: ``vm.max_map_count``), or None off Linux."""
    try:
        with open("/proc/self/maps", "rb") as maps, open("/proc/sys/vm/max_map_count") as limit:
            return maps.read().count(b"\n"), int(limit.read())
    except OSError:
        return None
