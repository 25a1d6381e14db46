"""`enoto plot --states`: the online part of a saved replay, the nearest-neighbour distances
against brute force, and the t-SNE figure and tables on a tiny sweep written by hand (run
folders with a config.json, an evaluation line and a small final online replay; no training)."""

import csv
import json
import sys
from pathlib import Path

import numpy as np
import pytest
from helpers import cli_main

from enoto.errors import EnotoError
from enoto.replay.buffer import ReplayBuffer, buffer_columns
from enoto.views import state_coverage as sc


def _brute_nearest(queries, reference, exclude_self=False):
    """Every pairwise distance, the smallest per query row (the diagonal left out with exclude_self)."""
    pairs = np.linalg.norm(queries[:, None, :] - reference[None, :, :], axis=-1)  # (K, R)
    if exclude_self:
        np.fill_diagonal(pairs, np.inf)
    return pairs.min(1)


def test_nearest_distances_are_brute_force_nearest_neighbours():
    rng = np.random.default_rng(3)
    reference, queries = rng.normal(size=(40, 5)), rng.normal(1.0, 1.0, size=(25, 5))
    reference[7] = reference[30]  # a duplicate: each one's nearest other point is the other, at 0
    assert np.allclose(sc.nearest_distances(queries, reference), _brute_nearest(queries, reference))
    own = sc.nearest_distances(reference, reference, exclude_self=True)
    assert np.allclose(own, _brute_nearest(reference, reference, exclude_self=True))
    assert own[7] == own[30] == 0.0 and (np.delete(own, [7, 30]) > 0).all()
    d = sc.coverage_distances(reference, queries)
    assert d["online_nn_distance"] == pytest.approx(_brute_nearest(queries, reference).mean())
    assert d["offline_nn_distance"] == pytest.approx(_brute_nearest(reference, reference, True).mean())
    assert d["ratio"] == pytest.approx(d["online_nn_distance"] / d["offline_nn_distance"])


def test_states_are_standardised_by_the_offline_data_and_sampled_reproducibly():
    rng = np.random.default_rng(0)
    offline = np.column_stack([rng.normal(5.0, 2.0, 500), np.full(500, 3.0)])  # the second dimension constant
    mean, std = sc.standardiser(offline)
    z = sc.standardise(offline, mean, std)
    assert np.allclose(z[:, 0].mean(), 0) and np.allclose(z[:, 0].std(), 1) and std[1] == 1.0 and (z[:, 1] == 0).all()
    a = sc.sample_rows(offline, 50, "ENOTO")
    assert np.array_equal(a, sc.sample_rows(offline, 50, "ENOTO"))  # a fixed seed
    assert len({tuple(r) for r in a}) == 50 and not np.array_equal(a, sc.sample_rows(offline, 50, "CQL"))
    assert sc.effective_perplexity(3000) == 30.0 and sc.effective_perplexity(31) == 10.0


def _saved_buffer(capacity, dataset_rows, online_rows, seeded):
    """A real ReplayBuffer's saved state: the dataset's rows (observation −1 − i) first when
    ``seeded``, as ``replay.new_buffer`` seeds it, then the online rows (observation +1 + j)."""
    buffer = ReplayBuffer.from_columns(capacity, buffer_columns(2, 1))
    if seeded:
        obs = -1.0 - np.arange(dataset_rows, dtype=np.float32)[:, None].repeat(2, 1)
        buffer.extend(
            {
                "observations": obs,
                "actions": np.zeros((dataset_rows, 1)),
                "rewards": np.zeros(dataset_rows),
                "next_observations": obs,
                "terminals": np.zeros(dataset_rows),
            }
        )
    for j in range(online_rows):
        buffer.add(np.full(2, 1.0 + j), np.zeros(1), 0.0, np.full(2, 1.0 + j), False)
    return buffer.state_dict()


@pytest.mark.parametrize(
    "capacity,dataset_rows,online_rows,seeded",
    [
        (50, 0, 30, False),
        (50, 0, 80, False),  # empty start, not full and wrapped
        (50, 20, 10, True),
        (50, 20, 45, True),
        (50, 20, 120, True),  # seeded: not full, wrapped, wrapped twice
        (50, 70, 30, True),
        (50, 50, 0, True),  # a dataset larger than the buffer; no online step
    ],
)
def test_the_online_rows_of_a_saved_buffer_are_those_online_steps_wrote(capacity, dataset_rows, online_rows, seeded):
    state = _saved_buffer(capacity, dataset_rows, online_rows, seeded)
    rows = sc.online_indices(
        int(state["size"]),
        int(state["cursor"]),
        capacity,
        seeded,
        dataset_rows,
        online_steps=online_rows if online_rows < capacity else 10 * capacity,
    )
    kept = min(online_rows, capacity)  # the oldest online rows are overwritten past the capacity
    assert state["observations"][rows, 0].tolist() == [1.0 + j for j in range(online_rows - kept, online_rows)]


# --- a tiny sweep ----------------------------------------------------------------------------


def _fine_tuning(path: Path, method: str, dataset: Path, seed: int, online_obs: np.ndarray, capacity: int) -> dict:
    """A finished fine-tuning folder: config.json, two online evaluations and the final replay
    (seeded with the dataset first for a method whose buffer starts with it); its summary row."""
    from enoto import data
    from enoto.replay.buffer import new_buffer
    from enoto.run.methods import build_run_config

    run = build_run_config(
        method,
        "Hopper-v5",
        str(dataset),
        seed=seed,
        preset="smoke",
        online_steps=len(online_obs),
        overrides={"buffer_capacity": capacity},
    )
    (path / "checkpoints").mkdir(parents=True)
    (path / "config.json").write_text(json.dumps({"run": run.to_json()}))
    (path / "metrics.jsonl").write_text(
        "".join(
            json.dumps(
                {
                    "kind": "eval",
                    "phase": "online",
                    "step": s,
                    "total_step": s,
                    "return": 1.0,
                    "normalized_score": 10.0 + s,
                }
            )
            + "\n"
            for s in (100, 200)
        )
    )
    d = data.load(dataset)
    buffer = new_buffer(run, d.observation_dim, d.action_dim, d.transitions(), np.random.default_rng(0))
    for o in online_obs:
        buffer.add(o, d.actions[0], 0.0, o, False)
    np.savez(path / "checkpoints" / "online_final_buffer.npz", **buffer.state_dict())
    return {"label": None, "dataset": str(dataset), "seed": seed, "out": str(path), "pretrained": None}


@pytest.fixture
def tiny_sweep(tmp_path, hopper_file):
    """Two labels × two seeds on the 400-transition Hopper file: "near" visits dataset states
    with a little noise (an empty-start buffer), "far" states shifted by 3 σ (a buffer seeded with
    the dataset, capacity 420: it wraps, so the writing order matters)."""
    from enoto import data

    obs = data.load(hopper_file).observations
    std = obs.std(0)
    rng = np.random.default_rng(1)
    rows = []
    for seed in (0, 1):
        near = obs[rng.choice(len(obs), 30)] + 0.05 * std * rng.normal(size=(30, obs.shape[1]))
        far = obs[rng.choice(len(obs), 40)] + 3.0 * std
        rows.append(
            {
                **_fine_tuning(
                    tmp_path / "sweep" / "near" / f"seed{seed}",
                    "enoto-cql",
                    hopper_file,
                    seed,
                    near.astype(np.float32),
                    1000,
                ),
                "label": "near",
            }
        )
        rows.append(
            {
                **_fine_tuning(
                    tmp_path / "sweep" / "far" / f"seed{seed}", "iql", hopper_file, seed, far.astype(np.float32), 420
                ),
                "label": "far",
            }
        )
    (tmp_path / "sweep" / "summary.json").write_text(
        json.dumps({"spec": {"figures": [], "states": ["near", "far"]}, "runs": rows})
    )
    return tmp_path / "sweep", hopper_file


@pytest.fixture
def scatters(monkeypatch):
    """Each states-* figure saved while the test runs: (legend texts, points per scatter)."""
    from matplotlib.figure import Figure

    seen, original = {}, Figure.savefig

    def spy(fig, fname, **kwargs):
        if Path(fname).name.startswith("states-"):
            ax = fig.axes[0]
            seen[Path(fname).name] = (
                [t.get_text() for t in ax.get_legend().get_texts()],
                [len(c.get_offsets()) for c in ax.collections],
                " ".join(t.get_text() for t in ax.texts),
            )
        return original(fig, fname, **kwargs)

    monkeypatch.setattr(Figure, "savefig", spy)
    return seen


def test_the_figure_draws_every_source_and_the_distances_are_nearest_neighbours(tiny_sweep, tmp_path, scatters):
    pytest.importorskip("openTSNE", reason="the tsne extra is not installed")
    from enoto import data
    from enoto.views.plotting import plot_sweep

    sweep, dataset = tiny_sweep
    result = plot_sweep(sweep, tmp_path / "plots")  # the labels of the sweep file's `states:`
    stem = Path(dataset).stem
    assert (
        f"states-{stem}.png" in {Path(f).name for f in result["files"]} and (tmp_path / "plots" / "states.csv").exists()
    )
    legend, points, caption = scatters[f"states-{stem}.png"]
    n = 60  # the smaller label's pooled online states: 2 seeds × 30
    assert [t.split(" (")[0] for t in legend] == ["offline", "near", "far"] and points == [n, n, n]
    assert f"{n} states per source" in caption and "perplexity" in caption and "seed 0" in caption

    # the distances by their definition, from the files: brute force on the same samples
    obs = data.load(dataset).observations
    mean, std = obs.mean(0, dtype=np.float64), obs.std(0, dtype=np.float64)  # no constant dimension here
    offline = (sc.sample_rows(obs, n, "offline") - mean) / std
    rows = {r["label"]: r for r in csv.DictReader(open(tmp_path / "plots" / "states.csv"))}
    for label, capacity in (("near", 1000), ("far", 420)):
        online = []
        for seed in (0, 1):
            saved = np.load(sweep / label / f"seed{seed}" / "checkpoints" / "online_final_buffer.npz")
            size, k = int(saved["size"]), 30 if label == "near" else 40
            order = np.arange(size) if size < capacity else (int(saved["cursor"]) + np.arange(size)) % size
            online.append(saved["observations"][order[-k:]])  # the last k rows written
        online = (sc.sample_rows(np.concatenate(online), n, label) - mean) / std
        row = rows[label]
        assert int(row["seeds"]) == 2 and int(row["sample"]) == n
        assert float(row["online_nn_distance"]) == pytest.approx(_brute_nearest(online, offline).mean())
        assert float(row["offline_nn_distance"]) == pytest.approx(_brute_nearest(offline, offline, True).mean())
    assert int(rows["far"]["online_states"]) == 80 and int(rows["near"]["online_states"]) == 60
    assert float(rows["far"]["ratio"]) > 2 and 0.5 < float(rows["near"]["ratio"]) < float(rows["far"]["ratio"])

    # scores.md: the scores table as before, then a blank line, a heading and the distances
    text = (tmp_path / "plots" / "scores.md").read_text()
    before, section = text.split("\n\n## Online states against the offline data\n", 1)
    table = before.split("\n\n")[0]  # the scores' table (the probability of improvement follows it)
    assert all(
        line.startswith("| ") and line.split(" | ")[0].strip("| ") in ("label", "near", "far")
        for line in table.splitlines()[2:]
    )
    assert f"| {stem} | far | 2 | {n} (80) | {float(rows['far']['online_nn_distance']):.3f} |" in section

    # reproducible: the same numbers and the same embedding again; --states picks the labels
    plot_sweep(sweep, tmp_path / "again")
    assert (tmp_path / "again" / "states.csv").read_text() == (tmp_path / "plots" / "states.csv").read_text()
    first = sc.dataset_coverage(obs, {"near": obs[:50] + 0.1}, sample_size=40)
    assert np.array_equal(
        first["embedding"], sc.dataset_coverage(obs, {"near": obs[:50] + 0.1}, sample_size=40)["embedding"]
    )
    assert plot_sweep(sweep, tmp_path / "far", states=["far"])["states"][0]["sample"] == 80
    assert scatters[f"states-{stem}.png"][1] == [80, 80]  # the offline sample and far's 80 states alone


def test_states_are_refused_in_one_line_without_the_extra_or_for_unknown_labels(
    tiny_sweep, tmp_path, capsys, monkeypatch
):
    from enoto.views.plotting import plot_sweep

    sweep, _ = tiny_sweep
    with pytest.raises(EnotoError, match="unknown label.*nope"):
        plot_sweep(sweep, tmp_path / "p", states=["near", "nope"])
    monkeypatch.setitem(sys.modules, "openTSNE", None)  # as if the extra were not installed
    code, _, err = cli_main(capsys, "plot", sweep, "--out", tmp_path / "q", "--states", "near,far")
    assert code == 2 and len(err.strip().splitlines()) == 1 and "pip install 'enoto[tsne]'" in err
    assert not (tmp_path / "q").exists()  # refused before anything is written


def test_a_grid_file_lists_the_labels_whose_states_are_drawn(tmp_path):
    from enoto.sweep import load_spec

    grid = (
        "seeds: 1\ndatasets: [{dataset: hopper-medium-v5, env: Hopper-v5}]\n"
        "variants: [{label: ENOTO, method: enoto-cql}, {label: CQL-CQL, method: cql-cql}]\n"
    )
    (tmp_path / "g.yaml").write_text(grid + "states: [ENOTO, CQL-CQL]\n")
    assert load_spec(tmp_path / "g.yaml").states == ("ENOTO", "CQL-CQL")
    (tmp_path / "g.yaml").write_text(grid)
    assert load_spec(tmp_path / "g.yaml").states == ()
    for bad in ("states: [ENOTO, SAC]", "states: {a: [ENOTO]}"):
        (tmp_path / "g.yaml").write_text(grid + bad + "\n")
        with pytest.raises(EnotoError, match="'states' must list labels"):
            load_spec(tmp_path / "g.yaml")
