"""Every learner's online replay survives a save and a resume: the resumed replay holds the saved
columns and contents (Cal-QL's returns-to-go, SUNRISE's masks, Balanced Replay's priorities, a
learner's own statistics) and goes on as the uninterrupted one does."""

import numpy as np
import pytest

from enoto import data
from enoto.agents import learner as learners
from enoto.run.folder import RunFolder
from enoto.run.methods import METHODS, build_run_config
from enoto.run.replay_files import load_replay, save_replay

CASES = [(name, {}) for name in METHODS] + [
    ("scratch", {"online.bootstrap_masks": "true"}),
    ("calql", {"online.cql_lower_bound": "returns_to_go"}),
]


def _feed(replay, rng, steps: int, episode: int = 9) -> None:
    """``steps`` environment steps, an episode ending every ``episode`` steps (a termination every
    other end, a truncation otherwise), ending on an episode end; every few steps a batch is drawn
    and its update's feedback returned."""
    for t in range(1, steps + 1):
        end = t % episode == 0
        replay.add(
            rng.normal(size=11),
            rng.uniform(-1, 1, 3),
            float(rng.normal()),
            rng.normal(size=11),
            end and (t // episode) % 2 == 0,
        )
        if end:
            replay.end_episode()
        if t % 5 == 0 and replay.ready():
            batch, handle = replay.sample(8)
            assert len(batch["rewards"]) == 8
            replay.feedback(handle, {k: rng.uniform(0.5, 2.0, 8).astype(np.float32) for k in replay.feedback_keys})


def _flat(state: dict) -> dict[str, np.ndarray]:
    return {f"{part}/{key}": np.asarray(v) for part, arrays in state.items() for key, v in arrays.items()}


@pytest.mark.parametrize("method,overrides", CASES, ids=[c[0] + "".join(f"-{k}" for k in c[1]) for c in CASES])
def test_a_resumed_replay_holds_what_was_saved_and_goes_on_as_the_uninterrupted_one(
    method, overrides, hopper_file, tmp_path
):
    ds = data.load(hopper_file)
    run = build_run_config(
        method, "Hopper-v5", str(hopper_file), preset="smoke", overrides={"buffer_capacity": 60, **overrides}
    )  # 60: the ring wraps around
    learner = learners.learner_for(run.online)
    config = learner.prepare(run.online, ds)
    arrays = learner.dataset_arrays(config, ds)
    replay = learner.make_replay(config, run, 11, 3, arrays, np.random.default_rng(0), None)
    _feed(replay, np.random.default_rng(1), 81)
    folder = RunFolder(tmp_path)
    (tmp_path / "checkpoints").mkdir()
    save_replay(folder, replay)
    saved = _flat(replay.state_dict())
    resumed = learner.make_replay(config, run, 11, 3, arrays, np.random.default_rng(2), load_replay(folder))
    loaded = _flat(resumed.state_dict())
    assert sorted(loaded) == sorted(saved)
    for key in saved:
        np.testing.assert_array_equal(loaded[key], saved[key], err_msg=key)
    if getattr(config, "cql_lower_bound", None) == "returns_to_go":  # Cal-QL calibrated online
        assert "buffer/returns_to_go" in saved
    if "online.bootstrap_masks" in overrides:
        assert "buffer/masks" in saved
    # the same steps after the resume leave both replays holding the same transitions (the
    # masks are drawn from each replay's own stream, so only their shapes must agree)
    for r in (replay, resumed):
        r.rng = np.random.default_rng(3)
        _feed(r, np.random.default_rng(4), 27)
    after, after_resumed = _flat(replay.state_dict()), _flat(resumed.state_dict())
    assert sorted(after) == sorted(after_resumed)
    for key in after:
        if key.endswith("masks"):
            assert after[key].shape == after_resumed[key].shape
        else:
            np.testing.assert_array_equal(after_resumed[key], after[key], err_msg=key)


def test_the_ring_overwrites_its_oldest_rows_once_full_by_add_and_by_extend():
    from enoto.replay.buffer import ReplayBuffer

    buffer = ReplayBuffer(capacity=5, observation_dim=1, action_dim=1)
    for t in range(8):  # transitions 0..7 into 5 rows: rows 0, 1, 2 now hold 5, 6, 7
        buffer.add([t], [0.0], float(t), [t + 1], False)
    assert len(buffer) == 5 and buffer.cursor == 3
    assert buffer.arrays["rewards"].tolist() == [5.0, 6.0, 7.0, 3.0, 4.0]
    buffer.extend(
        {
            "observations": np.arange(3, dtype=np.float32)[:, None] + 10,
            "actions": np.zeros((3, 1), np.float32),
            "rewards": np.asarray([10.0, 11.0, 12.0], np.float32),
            "next_observations": np.zeros((3, 1), np.float32),
            "terminals": np.zeros(3, np.float32),
        }
    )
    assert buffer.arrays["rewards"].tolist() == [12.0, 6.0, 7.0, 10.0, 11.0] and buffer.cursor == 1
