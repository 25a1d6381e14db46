import h5py
import numpy as np
import pytest

from enoto import data
from enoto.envs import EnvSpec
from enoto.errors import EnotoError


def _write(path, **arrays):
    with h5py.File(path, "w") as f:
        for k, v in arrays.items():
            f[k] = v
    return path


def _episodes():
    """Two episodes of 3 and 4 steps: the first ends in a timeout, the second in a terminal,
    then a third episode of 2 steps cut by the end of the file. Observations encode
    (episode, step) so a crossing shows."""
    obs, term, tout = [], [], []
    for ep, length, end in ((0, 3, "timeout"), (1, 4, "terminal"), (2, 2, "cut")):
        for t in range(length):
            obs.append([ep, t])
            last = t == length - 1
            term.append(last and end == "terminal")
            tout.append(last and end == "timeout")
    obs = np.asarray(obs, np.float64)
    n = len(obs)
    return dict(
        observations=obs,
        actions=np.zeros((n, 1)),
        rewards=np.arange(n, dtype=np.float64)[:, None],
        terminals=np.asarray(term)[:, None],
        timeouts=np.asarray(tout),
    )


def test_without_next_observations_no_transition_crosses_an_episode(tmp_path):
    ds = data.load(_write(tmp_path / "v2.hdf5", **_episodes()))
    # timeout row (ep0, t2) and the file's last row (ep2, t1) have no successor: dropped
    assert len(ds) == 9 - 2
    same_episode = ds.observations[:, 0] == ds.next_observations[:, 0]
    assert np.all(same_episode)
    nonterminal = ds.terminals == 0
    assert np.all(ds.next_observations[nonterminal, 1] == ds.observations[nonterminal, 1] + 1)
    assert ds.terminals.sum() == 1 and ds.rewards.dtype == np.float32 and ds.rewards.shape == (7,)
    assert ds.num_episodes == 3 and list(ds.episode_lengths) == [3, 4, 2]
    assert ds.observations.dtype == np.float32


def test_with_next_observations_the_timeout_step_is_kept_and_bootstraps(tmp_path):
    arrays = _episodes()
    nxt = arrays["observations"].copy()
    nxt[:, 1] += 1  # true successors
    ds = data.load(_write(tmp_path / "next.hdf5", **arrays, next_observations=nxt))
    assert len(ds) == 9
    timeout_row = np.flatnonzero(ds.timeouts)[0]
    assert ds.terminals[timeout_row] == 0
    np.testing.assert_array_equal(ds.next_observations[timeout_row], [0, 3])


def test_v0_files_without_timeouts_cut_episodes_at_the_time_limit(tmp_path):
    n = 10
    obs = np.stack([np.arange(n) // 4, np.arange(n) % 4], 1).astype(np.float32)
    ds = data.load(
        _write(
            tmp_path / "v0.hdf5", observations=obs, actions=np.zeros((n, 1)), rewards=np.zeros(n), terminals=np.zeros(n)
        ),
        max_episode_steps=4,
    )
    assert np.all(ds.observations[:, 0] == ds.next_observations[:, 0])
    assert ds.num_episodes == 3


def test_shipped_writer_round_trips(tmp_path, hopper_file):
    ds = data.load(hopper_file)
    assert ds.observation_dim == 11 and ds.action_dim == 3 and ds.metadata["env_id"] == "Hopper-v5"
    card = data.summary(ds)
    assert card["transitions"] == len(ds) and card["reference"] == "d4rl"


@pytest.mark.parametrize(
    "case,message",
    [
        ("missing_key", "missing key 'rewards'"),
        ("lengths", "key 'rewards' has shape"),
        ("nan", "key 'observations' holds NaN"),
        ("not_hdf5", "cannot read as an HDF5"),
        ("missing_file", "not found"),
    ],
)
def test_bad_files_name_the_file_and_the_key(tmp_path, case, message):
    arrays = _episodes()
    path = tmp_path / f"{case}.hdf5"
    if case == "missing_key":
        arrays.pop("rewards")
        _write(path, **arrays)
    elif case == "lengths":
        arrays["rewards"] = arrays["rewards"][:-1]
        _write(path, **arrays)
    elif case == "nan":
        arrays["observations"][3, 0] = np.nan
        _write(path, **arrays)
    elif case == "not_hdf5":
        path.write_text("not a dataset")
    else:
        path = tmp_path / "nothing-here.hdf5"
    with pytest.raises(EnotoError, match=message) as e:
        data.load(path)
    assert str(path.name) in str(e.value) or case == "missing_file"


def test_dimensions_and_action_range_must_fit_the_environment(hopper_file):
    ds = data.load(hopper_file)
    spec = EnvSpec("Walker2d-v5", 17, 6, -np.ones(6, np.float32), np.ones(6, np.float32), 1000)
    with pytest.raises(EnotoError, match="'observations' has dimension 11, expected 17"):
        data.check_compatible(ds, spec)
    narrow = EnvSpec("Hopper-v5", 11, 3, -0.5 * np.ones(3, np.float32), 0.5 * np.ones(3, np.float32), 1000)
    with pytest.raises(EnotoError, match="action space"):
        data.check_compatible(ds, narrow)


def test_unknown_names_say_how_to_make_them(tmp_path, monkeypatch):
    monkeypatch.setenv("ENOTO_DATA_DIR", str(tmp_path))
    with pytest.raises(EnotoError, match="enoto data make walker2d-medium-v5"):
        data.load("walker2d-medium-v5")


def test_slice_keeps_whole_episodes_every_key_and_the_metadata(tmp_path, hopper_file):
    import h5py

    from enoto.data import slice_episodes

    out = tmp_path / "slice.hdf5"
    n = slice_episodes(hopper_file, out, 150)
    full, part = data.load(hopper_file), data.load(out)
    ends = np.flatnonzero(full.terminals.astype(bool) | full.timeouts.astype(bool)) + 1
    assert n == ends[ends <= 150].max() and part.num_episodes == int((ends <= 150).sum())
    with h5py.File(hopper_file) as src, h5py.File(out) as dst:
        for key in ("observations", "actions", "rewards", "next_observations", "terminals", "timeouts"):
            np.testing.assert_array_equal(dst[key][:], src[key][:n])
    assert part.metadata["sliced_from"] == hopper_file.name and part.metadata["env_id"] == "Hopper-v5"
