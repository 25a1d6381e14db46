"""Where each method's online states lie against the offline dataset's states (the paper's
"Visualization and Analysis"): one t-SNE embedding per dataset of equal-size samples of the
dataset's states and of the states each label visited online, and a number that does not
depend on t-SNE's layout, the mean nearest-neighbour distance from a label's online states to
the offline states against the offline states' own (``enoto plot --states``).

Definitions, all in the offline dataset's standardised state space z = (s − μ) / σ (μ, σ the
per-dimension mean and standard deviation of the dataset's observations, σ = 1 where a
dimension is constant):

- a label's online states: the ``observations`` of the online rows of the replay each of its
  fine-tuning runs saved beside its final checkpoint (``checkpoints/online_final_buffer.npz``),
  pooled over its seeds (:func:`online_indices` for a buffer seeded with the dataset);
- the samples: n states drawn uniformly without replacement from the dataset's observations
  (the source "offline") and from each label's pooled online states, the same n for every
  source, n = min(``sample_size``, the smallest source's state count); source ``name`` draws from
  ``numpy.random.default_rng([seed, crc32(name)])``, so its sample depends on n and the seed only;
- a label's distance: the mean over its n sampled states z of min over the n offline sample
  points o of ‖z − o‖ (Euclidean);
- the offline scale: the mean over the n offline sample points o_i of min over j ≠ i of
  ‖o_i − o_j‖, the offline sample's own nearest-neighbour distance;
- the ratio: the label's distance over the offline scale. States drawn from the offline data's
  own distribution give ≈ 1 (n points against n − 1 others at the same density); larger means
  the online states lie further from the offline data than the offline states lie from each other.

Nearest neighbours use ``scipy.spatial.cKDTree`` (no extra needed); the embedding needs the
``tsne`` extra (openTSNE: 2.5× faster than scikit-learn's TSNE on 3,000 points of 11 dimensions
here), with a fixed seed, so the figure is reproducible.
"""

from __future__ import annotations

import csv
import json
import textwrap
import time
import zlib
from pathlib import Path
from typing import Any, Callable

import numpy as np

from enoto.errors import EnotoError
from enoto.run.folder import RunFolder

SAMPLE_SIZE = 1000
"""States sampled per source (the offline data and each label), fewer when a source has fewer."""
PERPLEXITY = 30.0
"""t-SNE's perplexity (openTSNE's and scikit-learn's default), lowered to (P − 1) / 3 for P points."""
SEED = 0
"""The seed of the samples and of the embedding."""
OFFLINE = "offline"
"""The offline dataset's source name."""
CSV_FIELDS = (
    "dataset",
    "label",
    "seeds",
    "online_states",
    "sample",
    "online_nn_distance",
    "offline_nn_distance",
    "ratio",
    "perplexity",
    "seed",
)
"""states.csv's columns: the label's seeds with a saved buffer, its pooled online states, the
states sampled per source, the label's distance, the offline scale, their ratio, t-SNE's
perplexity and the seed."""
EXTRA = "pip install 'enoto[tsne]'"


# --- the online part of a saved replay ----------------------------------------------------------


def online_indices(
    size: int, cursor: int, capacity: int, seeded: bool, dataset_rows: int, online_steps: int
) -> np.ndarray:
    """The rows of a saved :class:`~enoto.replay.buffer.ReplayBuffer` (``size`` rows, its ``cursor``)
    that online steps wrote, oldest first, (K,) int.

    A ring buffer's rows in writing order are 0 … size − 1 until it is full, then cursor …
    size − 1, 0 … cursor − 1. An empty-start buffer holds online rows only (K = size). A buffer
    seeded with the dataset (``online_buffer: offline``) holds its last min(M, C) transitions
    first (M = ``dataset_rows``, C = ``capacity``), then one row per online step; the saved file
    marks neither, so the count follows from the writing position: with T = min(M, C) + K rows
    written, cursor = T mod C, hence K = (cursor − min(M, C)) mod C, exact while the run's
    ``online_steps`` < C (with more, every row is online: K = size).
    """
    order = np.arange(size) if size < capacity else (cursor + np.arange(size)) % size
    if not seeded or online_steps >= capacity:
        return order
    k = min(size, (cursor - min(dataset_rows, capacity)) % capacity)
    return order[size - k :]


def read_online_states(run_dir: str | Path, dataset_rows: int) -> np.ndarray | None:
    """The online states (K, obs_dim) of the replay a fine-tuning run saved beside its
    ``online_final`` checkpoint (:func:`online_indices`); None when it saved none."""
    folder = RunFolder(run_dir)
    path, run = folder.replay_file("buffer", "final"), folder.stored_json() or {}
    if not path.exists():
        return None
    with np.load(path) as saved:
        observations, size, cursor = saved["observations"], int(saved["size"]), int(saved["cursor"])
    capacity = int(run.get("buffer_capacity", size))
    rows = online_indices(
        size,
        cursor,
        max(capacity, size),
        run.get("online_buffer", "empty") == "offline",
        dataset_rows,
        int(run.get("online_steps", size)),
    )
    return observations[rows]


def pooled_online_states(run_dirs: list[str | Path], dataset_rows: int) -> tuple[np.ndarray | None, int]:
    """(the online states of every run that saved a final replay, concatenated (K, obs_dim),
    or None when none did; how many runs did)."""
    parts = [s for s in (read_online_states(d, dataset_rows) for d in run_dirs) if s is not None]
    return (np.concatenate(parts) if parts else None), len(parts)


# --- samples, standardisation, nearest neighbours ------------------------------------------------


def standardiser(states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(μ, σ), each (obs_dim,): the per-dimension mean and standard deviation of ``states``
    (M, obs_dim), σ = 1 where a dimension is constant (σ < 1e-8)."""
    states = np.asarray(states, np.float64)
    mean, std = states.mean(0), states.std(0)
    return mean, np.where(std < 1e-8, 1.0, std)


def standardise(states: np.ndarray, mean: np.ndarray, std: np.ndarray) -> np.ndarray:
    """(s − μ) / σ row by row: (K, obs_dim) -> (K, obs_dim) float64."""
    return (np.asarray(states, np.float64) - mean) / std


def sample_rows(states: np.ndarray, n: int, name: str, seed: int = SEED) -> np.ndarray:
    """n rows of ``states`` (K, d) drawn uniformly without replacement (n ≤ K) by
    ``default_rng([seed, crc32(name)])``: (n, d). A source's sample depends on n, the seed and
    its name only, not on which other sources are drawn beside it."""
    rng = np.random.default_rng([seed, zlib.crc32(name.encode())])
    return states[np.sort(rng.choice(len(states), size=n, replace=False))]


def nearest_distances(queries: np.ndarray, reference: np.ndarray, exclude_self: bool = False) -> np.ndarray:
    """Per query row, the Euclidean distance to its nearest row of ``reference``: (K, d), (R, d)
    -> (K,). With ``exclude_self`` the queries are the reference itself (K = R) and row i's
    nearest row is sought among the rows j ≠ i (a duplicate of row i elsewhere is at 0)."""
    from scipy.spatial import cKDTree

    tree = cKDTree(reference)
    if not exclude_self:
        return tree.query(queries, k=1)[0]
    if len(reference) < 2:
        raise ValueError("a nearest other point needs at least two points")
    distances, indices = tree.query(queries, k=2)  # (K, 2): itself first, unless a duplicate ties
    own_first = indices[:, 0] == np.arange(len(queries))
    return np.where(own_first, distances[:, 1], distances[:, 0])


def coverage_distances(offline: np.ndarray, online: np.ndarray) -> dict[str, float]:
    """The module docstring's numbers for one label: ``online_nn_distance`` (mean distance of the
    online sample (n, d) to its nearest point of the offline sample (n, d)),
    ``offline_nn_distance`` (the offline sample's mean distance to its nearest other point) and
    their ``ratio``."""
    online_nn = float(nearest_distances(online, offline).mean())
    offline_nn = float(nearest_distances(offline, offline, exclude_self=True).mean())
    return {
        "online_nn_distance": online_nn,
        "offline_nn_distance": offline_nn,
        "ratio": online_nn / offline_nn if offline_nn > 0 else float("inf"),
    }


# --- the embedding and the figure ----------------------------------------------------------------


def require_tsne() -> None:
    """Raise a one-line :class:`EnotoError` naming the extra when openTSNE is not installed."""
    try:
        import openTSNE  # noqa: F401
    except ImportError:
        raise EnotoError(f"--states draws a t-SNE embedding, which needs the tsne extra: {EXTRA}") from None


def effective_perplexity(points: int, perplexity: float = PERPLEXITY) -> float:
    """The perplexity t-SNE can use on ``points`` points: at most (points − 1) / 3 (openTSNE's bound)."""
    return float(min(perplexity, (points - 1) / 3))


def embed(points: np.ndarray, perplexity: float = PERPLEXITY, seed: int = SEED) -> np.ndarray:
    """openTSNE's 2-d t-SNE of ``points`` (P, d) -> (P, 2): PCA initialisation, exact
    neighbours and Barnes-Hut gradients below 10,000 points (openTSNE's "auto"), one thread,
    ``seed``; the same points give the same embedding."""
    require_tsne()
    from openTSNE import TSNE

    tsne = TSNE(
        n_components=2,
        perplexity=effective_perplexity(len(points), perplexity),
        initialization="pca",
        random_state=seed,
        n_jobs=1,
        verbose=False,
    )
    return np.asarray(tsne.fit(np.asarray(points, np.float64)))


def draw(
    path: str | Path,
    embedding: np.ndarray,
    sources: list[str],
    n: int,
    colors: dict[str, Any],
    title: str,
    caption: str,
    legend: dict[str, str] | None = None,
) -> Path:
    """Scatter the embedding (len(sources) · n, 2), source k's points at rows k·n … (k+1)·n − 1,
    the offline source in grey under the others, one colour per label (``colors``), the legend
    (``legend[source]`` beside each name) outside the axes and ``caption`` under them."""
    import matplotlib.pyplot as plt

    from enoto.views.style import legend_outside

    fig, ax = plt.subplots(figsize=(6.5, 5.5), dpi=110)
    for k, source in enumerate(sources):
        xy = embedding[k * n : (k + 1) * n]
        style = (
            dict(color="0.65", s=5, alpha=0.5, zorder=1)
            if source == OFFLINE
            else dict(color=colors.get(source, f"C{k}"), s=7, alpha=0.75, zorder=2)
        )
        ax.scatter(xy[:, 0], xy[:, 1], linewidths=0, label=f"{source}{(legend or {}).get(source, '')}", **style)
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(title, fontsize=10)
    for handle in legend_outside(ax, fontsize=8).legend_handles:
        handle.set_sizes([30])
    fig.tight_layout()
    wrapped = "\n".join(textwrap.fill(part, 105) for part in caption.split("\n"))
    ax.text(0.0, -0.02, wrapped, transform=ax.transAxes, ha="left", va="top", fontsize=7)  # kept by bbox "tight"
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)
    return Path(path)


# --- a sweep's figures and table -----------------------------------------------------------------


def check_labels(states: list[str], labels: list[str]) -> None:
    """Refuse, before anything is drawn, labels that are not the sweep's and a missing extra."""
    unknown = [label for label in states if label not in labels or label == OFFLINE]  # "offline" is the dataset's
    if unknown:
        raise EnotoError(
            f"--states: unknown label(s) {', '.join(unknown)}; expected labels of the runs drawn: {', '.join(labels)}"
        )
    require_tsne()


def sweep_file_states(dirs: list[Path]) -> list[str]:
    """The labels the sweep files' ``states`` lists name (summary.json's ``spec``), in order."""
    labels: list[str] = []
    for d in dirs:
        summary = Path(d) / "summary.json"
        if summary.exists():
            labels += [str(label) for label in json.loads(summary.read_text()).get("spec", {}).get("states") or []]
    return list(dict.fromkeys(labels))


def dataset_coverage(
    offline: np.ndarray,
    online: dict[str, np.ndarray],
    sample_size: int = SAMPLE_SIZE,
    perplexity: float = PERPLEXITY,
    seed: int = SEED,
) -> dict[str, Any]:
    """One dataset's samples, distances and embedding, from its observations ``offline`` (M, d)
    and each label's pooled online states ``online[label]`` (K_label, d): ``n``, ``sources``
    (offline first), ``distances`` per label (:func:`coverage_distances`), ``embedding``
    (len(sources) · n, 2) of the standardised samples stacked in source order, the
    ``perplexity`` used and the embedding's ``seconds``."""
    n = min(sample_size, len(offline), *(len(s) for s in online.values()))
    mean, std = standardiser(offline)
    sources = [OFFLINE, *online]
    samples = {
        name: standardise(sample_rows(states, n, name, seed), mean, std)
        for name, states in {OFFLINE: offline, **online}.items()
    }
    distances = {label: coverage_distances(samples[OFFLINE], samples[label]) for label in online}
    points = np.concatenate([samples[name] for name in sources])  # (len(sources) · n, d)
    start = time.perf_counter()
    embedding = embed(points, perplexity, seed)
    return {
        "n": n,
        "sources": sources,
        "distances": distances,
        "embedding": embedding,
        "perplexity": effective_perplexity(len(points), perplexity),
        "seconds": time.perf_counter() - start,
    }


def _legend_and_caption(result: dict, online: dict, seeds: dict, offline_states: int, seed: int):
    """The t-SNE figure's legend suffixes (each source's nearest-neighbour distance) and caption."""
    legend = {
        label: f" (NN distance {d['online_nn_distance']:.2f}, {d['ratio']:.2f}× offline's)"
        for label, d in result["distances"].items()
    }
    legend[OFFLINE] = f" (NN distance {result['distances'][next(iter(online))]['offline_nn_distance']:.2f})"
    caption = (
        f"{result['n']:,} states per source: the offline sample from {offline_states:,} dataset states; "
        + "; ".join(f"{label} from {len(s):,} online states of {seeds[label]} seed(s)" for label, s in online.items())
        + f".\nStates standardised by the dataset's mean and std; t-SNE (openTSNE), perplexity "
        f"{result['perplexity']:.4g}, seed {seed}. NN distance: mean distance to the nearest offline sample "
        "point (offline: to the nearest other one)."
    )
    return legend, caption


def state_figures(
    out: Path,
    fmt: str,
    datasets: list[str],
    labels: list[str],
    runs: dict[tuple[str, str], list[dict]],
    colors: dict[str, Any],
    load_dataset: Callable[[str], Any],
    sample_size: int = SAMPLE_SIZE,
    perplexity: float = PERPLEXITY,
    seed: int = SEED,
) -> tuple[list[str], list[dict]]:
    """Per dataset, ``states-<dataset>.<fmt>`` (the t-SNE of the offline sample and of each of
    ``labels`` that saved online states there; ``runs[(label, dataset)]`` are sweep summary rows)
    and the rows of ``states.csv`` (:data:`CSV_FIELDS`, written too; plus the embedding's
    ``seconds``, kept out of the file). Raises when no label saved a final online replay."""
    files, rows = [], []
    for dataset in datasets:
        groups = {label: runs.get((label, dataset), []) for label in labels}
        if not any(groups.values()) or not all(r.get("has_dataset", True) for g in groups.values() for r in g):
            continue  # a run folder without a dataset has no offline states to compare with
        observations = np.asarray(load_dataset(dataset).observations)
        online, seeds = {}, {}
        for label, group in groups.items():
            states, seeds[label] = pooled_online_states([r["out"] for r in group], len(observations))
            if states is not None and len(states):
                online[label] = states
        if not online:
            continue
        result = dataset_coverage(observations, online, sample_size, perplexity, seed)
        stem, n = Path(dataset).stem, result["n"]
        for label, d in result["distances"].items():
            rows.append(
                {
                    "dataset": stem,
                    "label": label,
                    "seeds": seeds[label],
                    "online_states": len(online[label]),
                    "sample": n,
                    **d,
                    "perplexity": result["perplexity"],
                    "seed": seed,
                    "seconds": result["seconds"],
                }
            )
        legend, caption = _legend_and_caption(result, online, seeds, len(observations), seed)
        path = draw(
            out / f"states-{stem}.{fmt}",
            result["embedding"],
            result["sources"],
            n,
            colors,
            f"{stem}: online states against the offline data (t-SNE)",
            caption,
            legend,
        )
        files.append(str(path))
    if not rows:
        raise EnotoError(
            f"--states {','.join(labels)}: no run of these labels saved its final online replay "
            "(checkpoints/online_final_buffer.npz, written when a fine-tuning finishes)"
        )
    with open(out / "states.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=CSV_FIELDS, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    return files + [str(out / "states.csv")], rows


def scores_section(rows: list[dict]) -> list[str]:
    """scores.md's section on the states (after a blank line and a heading, below the scores
    table): per dataset and label, the distances of :func:`coverage_distances`."""
    if not rows:
        return []
    lines = [
        "",
        "## Online states against the offline data",
        "",
        "Mean distance from each label's online states (pooled over seeds) to their nearest offline state, and "
        "the offline states' own mean distance to their nearest other offline state, in the dataset's "
        f"standardised state space, on equal random samples per source (seed {rows[0]['seed']}); a ratio "
        "near 1: as close to the offline data as its own states are to each other. The t-SNE pictures are "
        "states-DATASET.*; the numbers are in states.csv.",
        "",
        "| dataset | label | seeds | states sampled (of) | NN distance to offline | offline's own NN distance "
        "| ratio |",
        "|---|---|---|---|---|---|---|",
    ]
    lines += [
        f"| {r['dataset']} | {r['label']} | {r['seeds']} | {r['sample']:,} ({r['online_states']:,}) | "
        f"{r['online_nn_distance']:.3f} | {r['offline_nn_distance']:.3f} | {r['ratio']:.2f} |"
        for r in rows
    ]
    return lines
