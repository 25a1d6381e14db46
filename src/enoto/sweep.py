"""Experiment grids: datasets × seeds × variants, pre-trained once per offline configuration,
resumable and idempotent, run by a local process pool or as Ray tasks. The seeds of one
variant on one dataset are one task: they train together in one process, vmapped over seeds
(as ``enoto run --seeds``), which pays compilation once and shares the per-step overhead.

A sweep file (YAML)::

    preset: cpu
    seeds: [0, 1, 2]
    datasets:
      - {dataset: hopper-medium-v5, env: Hopper-v5}
    online_steps: 20000          # optional, also offline_steps
    set: {eval_episodes: 5}      # optional, settings for every variant (a variant's own set wins)
    figures: {rules: [MinQ, REM]}  # optional, groups of labels that ``enoto plot`` also draws alone
    states: [ENOTO, MinQ]        # optional, labels whose online states ``enoto plot`` draws (t-SNE)
    variants:
      - {label: ENOTO, method: enoto-cql}
      - {label: MinQ, method: cqln-sacn}
      - {label: REM, method: cqln-sacn, set: {online.target_rule: rem}}
      - {label: ENOTO (zoo), method: enoto-cql, pretrained: "zoo:cql10-{dataset}-seed{seed}"}

A variant's ``pretrained`` names the checkpoint each of its runs fine-tunes instead of a
pre-training of the grid's own: ``zoo:NAME`` or a path, with ``{dataset}`` (the dataset's file
stem), ``{env}`` and ``{seed}`` filled in per run; the runs take the checkpoint's network sizes,
as ``enoto finetune`` does, and the plots its offline curve.

Layout of ``DIR``::

    pretrained/<key>/     one ``enoto pretrain`` folder per (offline config, dataset, seed)
    runs/<label>/<dataset>/seed<k>/   one fine-tuning folder per run
    runs/<label>/<env>/seed<k>/       a run that does not read the dataset: one per environment
    summary.json          every run: method, label, dataset, seed, status, pretrained, final score
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import sys
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from multiprocessing import get_context
from pathlib import Path
from typing import Any, cast

from enoto.errors import EnotoError, did_you_mean, write_text
from enoto.machine.cores import usable_cores
from enoto.run.folder import RunFolder
from enoto.run.methods import RunConfig, build_run_config, run_config_from_json
from enoto.views.plotting import plot_run


@dataclasses.dataclass(frozen=True)
class Variant:
    label: str
    method: str
    overrides: tuple[tuple[str, Any], ...] = ()
    pretrained: str | None = None
    """The checkpoint each run fine-tunes (``zoo:NAME`` or a path, ``{dataset}``, ``{env}`` and
    ``{seed}`` filled in), instead of a pre-training of the grid's own."""


@dataclasses.dataclass(frozen=True)
class SweepSpec:
    preset: str
    seeds: tuple[int, ...]
    datasets: tuple[tuple[str, str], ...]  # (dataset, env_id)
    variants: tuple[Variant, ...]
    offline_steps: int | None = None
    online_steps: int | None = None
    figures: tuple[tuple[str, tuple[str, ...]], ...] = ()
    """Named groups of labels that ``enoto plot`` draws on figures of their own."""
    states: tuple[str, ...] = ()
    """Labels whose online states ``enoto plot`` draws against the dataset's (``--states``)."""


@dataclasses.dataclass
class Task:
    """One unit of work, picklable: the seeds of one pre-training or one fine-tuning, trained
    together in one process (vmapped over seeds, as ``enoto run --seeds``), one folder each."""

    kind: str  # "pretrain" or "finetune"
    runs: list[dict]
    outs: list[str]
    checkpoints: list[str | None]


@dataclasses.dataclass(frozen=True)
class Selection:
    """The part of a grid to run (``--only``, ``--only-datasets``, ``--only-seeds``): the runs of
    these labels, datasets and seeds, and the pre-trainings they start from. An empty field
    selects all; the runs left out stay in summary.json as ``excluded``."""

    labels: tuple[str, ...] = ()
    datasets: tuple[str, ...] = ()
    """Datasets as the grid names them, or their file names without the suffix."""
    seeds: tuple[int, ...] = ()

    def __bool__(self) -> bool:
        return bool(self.labels or self.datasets or self.seeds)

    def check(self, spec: SweepSpec) -> None:
        """Refuse, in one line, a label, dataset or seed the grid does not have."""
        for flag, noun, given, known in (
            ("--only", "labels", self.labels, [v.label for v in spec.variants]),
            ("--only-datasets", "datasets", self.datasets, [Path(d).stem for d, _ in spec.datasets]),
            ("--only-seeds", "seeds", self.seeds, list(spec.seeds)),
        ):
            names = {str(k) for k in known} | ({d for d, _ in spec.datasets} if noun == "datasets" else set())
            unknown = [str(g) for g in given if str(g) not in names]
            if unknown:
                raise EnotoError(
                    f"{flag}: {', '.join(unknown)} not in the grid, whose {noun} are {', '.join(str(k) for k in known)}"
                )

    def picks(self, label: str, dataset: str, seed: int) -> bool:
        return (
            (not self.labels or label in self.labels)
            and (not self.datasets or dataset in self.datasets or Path(dataset).stem in self.datasets)
            and (not self.seeds or seed in self.seeds)
        )


def load_spec(path: str | os.PathLike) -> SweepSpec:
    """A sweep file, its keys checked (each refused in one line with the closest real one)."""
    raw = _read_mapping(path)
    _known_keys(path, "at the top level", raw, GRID_KEYS)
    for key in ("seeds", "datasets", "variants"):
        if key not in raw:
            raise EnotoError(f"sweep file '{path}': missing key '{key}'")
    seeds = raw["seeds"]
    seeds = tuple(range(seeds)) if isinstance(seeds, int) else tuple(int(s) for s in seeds)
    datasets = []
    for d in raw["datasets"]:
        if isinstance(d, str):
            datasets.append((d, infer_env(d)))
        else:
            _known_keys(path, "in a dataset", d, DATASET_KEYS)
            datasets.append((str(d["dataset"]), str(d.get("env") or infer_env(d["dataset"]))))
    variants = _variants(path, raw)
    figures, states = _views(path, raw, {v.label for v in variants})
    return SweepSpec(
        str(raw.get("preset", "cpu")),
        seeds,
        tuple(datasets),
        tuple(variants),
        raw.get("offline_steps"),
        raw.get("online_steps"),
        figures,
        states,
    )


def _read_mapping(path: str | os.PathLike) -> dict:
    import yaml

    try:
        raw = yaml.safe_load(Path(path).read_text())
    except (OSError, yaml.YAMLError) as e:
        raise EnotoError(
            f"sweep file '{path}' cannot be read ({e.__class__.__name__}); expected a YAML mapping"
        ) from None
    if not isinstance(raw, dict):
        raise EnotoError(f"sweep file '{path}': expected a YAML mapping with preset, seeds, datasets, variants")
    return raw


def _variants(path: str | os.PathLike, raw: dict) -> list[Variant]:
    """The file's variants, each with the top-level ``set`` under its own."""
    common = raw.get("set") or {}
    if not isinstance(common, dict):
        raise EnotoError(f"sweep file '{path}': 'set' must map settings to values, e.g. {{online_eval_interval: 1000}}")
    variants = []
    for v in raw["variants"]:
        if not isinstance(v, dict) or "method" not in v:
            raise EnotoError(f"sweep file '{path}': variant {v} has no 'method'")
        _known_keys(path, "in a variant", v, VARIANT_KEYS)
        overrides = {**common, **(v.get("set") or {})}
        variants.append(
            Variant(
                str(v.get("label", v["method"])),
                str(v["method"]),
                tuple(sorted((str(k), val) for k, val in overrides.items())),
                None if v.get("pretrained") is None else str(v["pretrained"]),
            )
        )
    return variants


def _views(path: str | os.PathLike, raw: dict, labels: set[str]) -> tuple[tuple, tuple[str, ...]]:
    """(figures, states) of the file: the label groups ``enoto plot`` draws apart, and the labels
    whose online states it draws."""
    figures = []
    for name, group in (raw.get("figures") or {}).items():
        unknown = [label for label in group or [] if label not in labels]
        if unknown or not group:
            raise EnotoError(
                f"sweep file '{path}': figure '{name}' names unknown labels {unknown or '(none)'}; "
                f"expected labels of the variants"
            )
        figures.append((_slug(str(name)), tuple(str(label) for label in group)))
    states = raw.get("states") or []
    unknown_states = [label for label in states if str(label) not in labels] if isinstance(states, list) else None
    if unknown_states is None or unknown_states:
        raise EnotoError(
            f"sweep file '{path}': 'states' must list labels of the variants, e.g. [ENOTO, CQL-CQL]"
            + (f"; unknown labels {unknown_states}" if unknown_states else "")
        )
    return tuple(figures), tuple(dict.fromkeys(str(label) for label in states))


GRID_KEYS = ("preset", "seeds", "datasets", "offline_steps", "online_steps", "set", "figures", "states", "variants")
"""The keys of a sweep file's top level; the keys of each variant and of a dataset mapping follow."""
VARIANT_KEYS = ("label", "method", "set", "pretrained")
DATASET_KEYS = ("dataset", "env")


def _known_keys(path, where: str, mapping: dict, known: tuple[str, ...]) -> None:
    """A misspelled key (``sett:``, ``online_step:``) refused with the closest known one, never
    run with the defaults."""
    for key in mapping:
        if key not in known:
            raise EnotoError(
                f"sweep file '{path}': unknown key '{key}' {where}{did_you_mean(str(key), known)} "
                f"(known: {', '.join(known)})"
            )


def spec_from_flags(
    methods: str,
    datasets: str,
    seeds: int | tuple[int, ...],
    preset: str,
    offline_steps=None,
    online_steps=None,
    env: str | None = None,
    overrides: dict[str, str] | None = None,
) -> SweepSpec:
    """The short form: ``seeds`` a count (0..K-1) or the seeds themselves; ``env`` names the
    environment of every dataset (inferred from each dataset's name when None); ``overrides``
    (``--set``) apply to every method, as a grid file's top-level ``set``."""
    seeds = tuple(range(seeds)) if isinstance(seeds, int) else tuple(seeds)
    common = tuple(sorted((overrides or {}).items()))
    return SweepSpec(
        preset,
        seeds,
        tuple((d, env or infer_env(d)) for d in datasets.split(",") if d),
        tuple(Variant(m, m, common) for m in methods.split(",") if m),
        offline_steps,
        online_steps,
    )


def infer_env(dataset: str) -> str:
    """The environment of a dataset: the task its D4RL-style name starts with, else the one its
    file's metadata names (enoto's maze files, Minari datasets)."""
    from enoto import data

    named = data.env_from_name(dataset)
    if named:
        return named
    try:
        guessed = data.guess_env(str(dataset), data.load(dataset))
    except EnotoError:
        guessed = None
    if guessed:
        return guessed
    raise EnotoError(
        f"cannot tell the environment of dataset '{dataset}'; give it as {{dataset: ..., env: ...}} "
        "in a sweep file, or pass --env"
    )


def _slug(label: str) -> str:
    """A folder name for a label: letters, digits, '.', '_' and '-' kept, the rest '_'."""
    return "".join(c if c.isascii() and (c.isalnum() or c in "._-") else "_" for c in label).strip("_") or "label"


OFFLINE_FIELDS = (
    "offline",
    "dataset",
    "env_id",
    "seed",
    "offline_steps",
    "offline_eval_interval",
    "eval_episodes",
    "eval_seed_stride",
    "log_interval",
    "preset",
)
"""The RunConfig fields a pre-training depends on: runs equal in these share one."""


def _offline_key(run: RunConfig) -> str:
    fields = {k: getattr(run, k) for k in OFFLINE_FIELDS}
    blob = json.dumps(
        {k: (dataclasses.asdict(cast(Any, v)) if dataclasses.is_dataclass(v) else v) for k, v in fields.items()},
        sort_keys=True,
    )
    return hashlib.sha1(blob.encode()).hexdigest()[:12]


def _existing_pretraining(out_dir: Path, run: RunConfig, prefix: str) -> Path | None:
    """A pre-training folder already in the sweep whose run equals this one on the fields a
    pre-training depends on, under another key: a folder of an older format hashes differently but
    reads, upgraded (:mod:`enoto.run.migration`), as the same pre-training, so it is reused, not
    trained again. None when there is none."""
    key = _offline_key(run)
    if (out_dir / "pretrained" / f"{prefix}-{key}").exists():
        return None  # the folder of this very key
    for folder in sorted((out_dir / "pretrained").glob(f"{prefix}-*")):
        if not folder.name[len(prefix) + 1 :].isalnum():
            continue
        stored = RunFolder(folder).stored_run()
        if stored is not None and all(getattr(stored, k) == getattr(run, k) for k in OFFLINE_FIELDS):
            return folder
    return None


def uses_dataset(run: RunConfig) -> bool:
    """Whether training reads the dataset: pre-training, a seeded buffer or mixed batches. A run
    that does not (``scratch``, ``sac``) gives the same result on every dataset of its
    environment, so a sweep runs it once per environment."""
    return run.pretrained or run.online_buffer == "offline" or run.offline_ratio > 0


def plan(
    spec: SweepSpec, out_dir: Path, selection: Selection = Selection()
) -> tuple[list[Task], list[Task], list[dict]]:
    """(pre-training tasks, fine-tuning tasks, summary rows): a row for every run of the grid, the
    tasks for the runs ``selection`` picks (a run left out is not planned: a pre-trained checkpoint
    it names need not exist yet). A task holds the seeds of one configuration on one dataset."""
    pretrains: dict[str, Task] = {}  # by offline key without the seed
    finetunes: dict[tuple, Task] = {}
    rows = []
    labels: dict[str, str] = {}
    first_dataset: dict[str, str] = {}
    for dataset, env_id in spec.datasets:
        first_dataset.setdefault(env_id, dataset)
    for variant in spec.variants:
        if labels.setdefault(variant.label, variant.method) != variant.method:
            raise EnotoError(f"label '{variant.label}' is used by two variants; labels must be unique")
    for dataset, env_id in spec.datasets:
        for variant in spec.variants:
            for seed in spec.seeds:
                row = {
                    "label": variant.label,
                    "method": variant.method,
                    "dataset": dataset,
                    "env_id": env_id,
                    "seed": seed,
                }
                picked = selection.picks(variant.label, dataset, seed)
                if variant.pretrained and not picked:
                    # left out: its checkpoint is not looked up (a zoo entry still to come)
                    out = out_dir / "runs" / _slug(variant.label) / Path(dataset).stem / f"seed{seed}"
                    rows.append({**row, "out": str(out), "pretrained": None, "run_dataset": dataset})
                    continue
                given = _given_checkpoint(variant, dataset, env_id, seed)
                run, run_dir = _run_of(spec, variant, dataset, env_id, seed, given, first_dataset[env_id], out_dir)
                checkpoint, pre_dir = None, None
                if given:
                    checkpoint, pre_dir = str(given[0]), _run_folder_of(given[0])
                elif run.pretrained:
                    pre_dir = (
                        _existing_pretraining(out_dir, run, f"{Path(dataset).stem}-seed{seed}")
                        or out_dir / "pretrained" / f"{Path(dataset).stem}-seed{seed}-{_offline_key(run)}"
                    )
                    if picked:  # the seeds of one offline configuration are one task
                        _add(pretrains, _offline_key(dataclasses.replace(run, seed=0)), "pretrain", run, pre_dir, None)
                    checkpoint = str(RunFolder(pre_dir).checkpoint("offline_final"))
                rows.append(
                    {
                        **row,
                        "out": str(run_dir),
                        "pretrained": str(pre_dir) if pre_dir else None,
                        "run_dataset": run.dataset,
                    }
                )
                if picked:
                    _add(finetunes, (str(run_dir.parent), variant.label), "finetune", run, run_dir, checkpoint)
    return list(pretrains.values()), list(finetunes.values()), rows


def _add(tasks: dict, key: Any, kind: str, run: RunConfig, out: Path, checkpoint: str | None) -> None:
    """Add one run to the task of ``key`` (made on first use), once per output folder."""
    task = tasks.setdefault(key, Task(kind, [], [], []))
    if str(out) not in task.outs:
        task.runs.append(run.to_json())
        task.outs.append(str(out))
        task.checkpoints.append(checkpoint)


def _run_of(
    spec: SweepSpec, variant: Variant, dataset: str, env_id: str, seed: int, given, first_dataset: str, out_dir: Path
) -> tuple[RunConfig, Path]:
    """(the run, its folder) of one grid cell. A run that reads no dataset is one run per
    environment, listed under every dataset; the environment's first dataset still gives it its
    score reference and its diagnostics (Q and action distance on dataset samples)."""
    run = build_run_config(
        variant.method,
        env_id,
        dataset,
        seed=seed,
        preset=spec.preset,
        offline_steps=0 if given else spec.offline_steps,
        online_steps=spec.online_steps,
        overrides=dict(variant.overrides),
        checkpoint=given and given[1],
    )
    if not uses_dataset(run):
        return (
            dataclasses.replace(run, dataset=first_dataset),
            out_dir / "runs" / _slug(variant.label) / _slug(env_id) / f"seed{seed}",
        )
    return run, out_dir / "runs" / _slug(variant.label) / Path(dataset).stem / f"seed{seed}"


def _given_checkpoint(variant: Variant, dataset: str, env_id: str, seed: int):
    """(checkpoint path, the settings it fixes) of a variant's ``pretrained`` for one run, or None."""
    if variant.pretrained is None:
        return None
    from enoto import zoo
    from enoto.run import checkpoints
    from enoto.run.methods import checkpoint_settings

    name = variant.pretrained.format(dataset=Path(dataset).stem, env=env_id, seed=seed)
    path = zoo.resolve(name)
    if not path.exists():
        raise EnotoError(f"variant '{variant.label}': its pre-trained checkpoint '{name}' does not exist")
    return path, checkpoint_settings(checkpoints.origin(path), variant.method)


def _run_folder_of(checkpoint: Path) -> Path:
    from enoto.run import checkpoints

    return checkpoints.run_folder_of(checkpoint)


def status_of(kind: str, run_json: dict, out: str | Path) -> str:
    """done, partial (resumable) or new; raises when the folder holds another configuration (a
    pre-training is compared on the fields it depends on only)."""
    phase = "offline" if kind == "pretrain" else "online"
    return RunFolder(out).status(run_config_from_json(run_json), phase, OFFLINE_FIELDS if kind == "pretrain" else None)


def execute(task: Task) -> list[dict]:
    """Run one task in this process (what each worker calls): its seeds that stopped at the same
    step (new ones and ones without a checkpoint alike) together, its finished seeds not at all.

    jit's caches are emptied when the task ends (this process's: a pool worker's, or with one
    worker the caller's own). A worker runs task after task, and every program
    it keeps compiled holds memory mappings of its own (one smoke-preset run of one method leaves
    1,300–1,700), where Linux refuses a process's mapping beyond ``vm.max_map_count`` (65,530 by
    default) and XLA aborts: a worker with a few dozen tasks behind it would die mid-grid. The
    next task rarely runs the same programs, and a worker's persistent compilation cache serves
    those it does."""
    import jax

    from enoto.run.experiment import run_experiments

    statuses = [status_of(task.kind, run, out) for run, out in zip(task.runs, task.outs)]
    batches: dict[tuple, list[int]] = {}
    for i, status in enumerate(statuses):
        if status != "done":
            point = tuple(sorted(RunFolder(task.outs[i]).resume_points().items()))
            batches.setdefault(point, []).append(i)
    phases = ("offline",) if task.kind == "pretrain" else ("online",)
    results: list[dict[str, Any]] = [{"out": out, "status": "skipped"} for out in task.outs]
    try:
        for members in batches.values():
            summaries = run_experiments(
                [run_config_from_json(task.runs[i]) for i in members],
                [task.outs[i] for i in members],
                phases=phases,
                checkpoint=[task.checkpoints[i] for i in members],
                resume=True,
                progress=False,
            )
            for i, summary in zip(members, summaries):
                plot_run(task.outs[i])
                results[i] = {
                    "out": task.outs[i],
                    "status": "resumed" if statuses[i] == "partial" else "ran",
                    "summary": summary,
                }
    finally:
        if batches:
            jax.clear_caches()
    return results


def worker_count(workers: int | None, tasks: int) -> int:
    """``workers``, or by default one local process per usable core (at most one per task with
    work left, so that a rerun of a finished grid only reads its folders, in this process).

    One process per core, each pinned to its core, is the default because it measured faster than
    one process vmapping more work: on 2 cores, K single-core processes ran SAC-N, IQL and LAPO-N
    1.5-2.1x faster than K seeds vmapped in one process (docs/benchmarks.md, "Grid throughput")."""
    if workers is not None:
        return workers
    return max(1, min(len(usable_cores()), tasks))


def worker_slots(workers: int, cores: list[int]) -> list[tuple[int, int | None]]:
    """Each local worker's (index, core): pinned to a core of its own where there are as many cores
    as workers (a pinned worker's XLA sizes its thread pool to that core, so two workers never share
    a core's time), else not pinned (None)."""
    pinned = workers <= len(cores) and hasattr(os, "sched_setaffinity")
    return [(i, cores[i] if pinned else None) for i in range(workers)]


def own_compilation_cache(index: int) -> None:
    """Move this process's persistent compilation cache to its own subfolder, ``worker-<index>``.
    jax writes a cache entry in place, without a lock or a rename, so two processes compiling the
    same program at once could each read the other's half-written file; a sweep's workers start the
    same programs together. Call before the first compilation."""
    from enoto.machine import compilation_cache

    folder = os.environ.get(compilation_cache.ENV)
    if not folder:  # the cache is off
        return
    own = os.path.join(folder, f"worker-{index}")
    os.environ[compilation_cache.ENV] = own
    import jax

    jax.config.update("jax_compilation_cache_dir", own)


def _start_worker(slots) -> None:
    """A local worker's initializer: take its (index, core), run on that core alone if it has one,
    and keep its own compilation cache."""
    index, core = slots.get()
    if core is not None:
        os.sched_setaffinity(0, {core})
    own_compilation_cache(index)


def run_sweep(
    spec: SweepSpec,
    out_dir: str | Path,
    workers: int | None = None,
    ray_address: str | None = None,
    use_ray: bool = False,
    progress: bool = True,
    selection: Selection = Selection(),
) -> dict:
    """``workers``: local processes (None: one per usable core, see ``worker_count``).
    ``selection``: run only the runs it picks and the pre-trainings they start from;
    summary.json still lists the whole grid (the other rows as ``excluded``, with the scores
    their folders hold), so ``enoto plot`` draws every run done so far."""
    out_dir = Path(out_dir)
    selection.check(spec)
    pretrains, finetunes, rows = plan(spec, out_dir, selection)
    if use_ray:  # refused before the output folder exists: no extra, or no cluster at the address
        _require_ray()
        _check_reachable(ray_address)
    out_dir.mkdir(parents=True, exist_ok=True)
    left = 0  # tasks with a run not done: a finished grid's rerun starts no process pool
    for task in [*pretrains, *finetunes]:
        statuses = [status_of(task.kind, run, out) for run, out in zip(task.runs, task.outs)]  # refuse mixed
        left += any(status != "done" for status in statuses)  # configurations before any work
    results: dict[str, dict] = {}
    workers = worker_count(workers, left)
    for task_results in _schedule(pretrains, finetunes, workers, use_ray, ray_address, progress):
        for result in task_results:
            results[result["out"]] = result
            _say_done(result, out_dir)
    summary = {"spec": json.loads(json.dumps(dataclasses.asdict(spec), default=str)), "runs": []}

    for row in rows:
        final = RunFolder(row["out"]).summary().get("online", {})
        picked = selection.picks(row["label"], row["dataset"], row["seed"])
        status = results.get(row["out"], {}).get("status", "?") if picked else "excluded"
        summary["runs"].append(
            {
                **row,
                "status": status,
                "final_normalized_score": final.get("normalized_score"),
                "final_return": final.get("return"),
            }
        )
    write_text(out_dir / "summary.json", json.dumps(summary, indent=2))
    return summary


def run_line(result: dict, out_dir: Path) -> str:
    """One line per finished run of a sweep: its status, its folder under the sweep and its last
    evaluation (the online one for a fine-tuning, the offline one for a pre-training)."""
    folder = RunFolder(result["out"])
    summary = folder.summary()
    phase = "online" if "online" in summary else "offline"
    last = summary.get(phase)
    try:
        where = Path(result["out"]).resolve().relative_to(Path(out_dir).resolve())
    except ValueError:
        where = Path(result["out"])
    if last is None:
        return f"sweep: {result['status']:7} {where}: no evaluation"
    score = last["normalized_score"] if last.get("normalized_score") is not None else last["return"]
    kind = "score" if last.get("normalized_score") is not None else "return"
    return f"sweep: {result['status']:7} {where}: last {phase} {kind} {score:.1f} at step {last['step']}"


def _say_done(result: dict, out_dir: Path) -> None:
    """:func:`run_line` on stderr, above the sweep's progress bar when there is one."""
    if not sys.stderr.isatty():  # a log file: plain lines
        print(run_line(result, out_dir), file=sys.stderr, flush=True)
        return
    from tqdm.auto import tqdm

    tqdm.write(run_line(result, out_dir), file=sys.stderr)


def _work(task: Task) -> float:
    """A rough relative cost: seeds × steps × critics, times the batch the CQL penalty adds."""
    run = run_config_from_json(task.runs[0])
    learner, steps = (run.offline, run.offline_steps) if task.kind == "pretrain" else (run.online, run.online_steps)
    penalty = 1 + 3 * learner.cql_num_samples if getattr(learner, "conservative_weight", 0) > 0 else 1
    return len(task.runs) * steps * learner.num_critics * penalty


def _check_reachable(address: str | None, timeout: float = 5.0) -> None:
    """A cluster address (``HOST:PORT`` or ``ray://HOST:PORT``) that no server answers is one line
    within ``timeout`` seconds, where ``ray.init`` would wait for minutes; ``auto``, a local
    instance (None) and other forms are left to Ray."""
    import socket

    host, sep, port = (address or "").removeprefix("ray://").rpartition(":")
    if not sep or not host or not port.isdigit():
        return
    try:
        socket.create_connection((host, int(port)), timeout=timeout).close()
    except OSError as e:
        raise EnotoError(
            f"--ray: no Ray cluster answers at {address} ({type(e).__name__}: {e}); start one with "
            "`ray start --head` or leave out the address for a local instance"
        ) from None


def _require_ray():
    """The ``ray`` module, or the one line that says which extra brings it."""
    try:
        import ray
    except ImportError:
        raise EnotoError("--ray needs the ray extra: pip install 'enoto[ray]'") from None
    return ray


def _execute_after(task: Task, *_pretrainings) -> list[dict]:
    """A Ray task that starts once the pre-trainings passed to it (object refs) are done."""
    return execute(task)


def _ray_started(ray_address: str | None):
    """The ray module, its instance started (or the cluster at ``ray_address`` joined), or one line."""
    ray = _require_ray()
    if not ray.is_initialized():
        _check_reachable(ray_address)
        if ray_address in (None, "local"):  # Ray starts its workers at nice 15 (its worker_niceness):
            # a local instance's workers are the grid itself, which any other process would starve
            os.environ.setdefault("RAY_worker_niceness", "0")
        try:
            ray.init(address=ray_address, include_dashboard=False, log_to_driver=False)
        except Exception as e:  # ray raises many kinds (ConnectionError, AuthenticationError, …)
            where = f"the Ray cluster at {ray_address}" if ray_address else "a local Ray instance"
            first = (str(e).strip().splitlines() or [type(e).__name__])[0]
            raise EnotoError(f"--ray: could not start or reach {where} ({type(e).__name__}: {first})") from None
    return ray


def local_pool(workers: int) -> ProcessPoolExecutor:
    """``workers`` spawned processes (see ``worker_slots`` and ``own_compilation_cache``)."""
    context = get_context("spawn")
    slots = context.Queue()
    for slot in worker_slots(workers, usable_cores()):
        slots.put(slot)
    return ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_start_worker, initargs=(slots,))


def _schedule(
    pretrains: list[Task], finetunes: list[Task], workers: int, use_ray: bool, ray_address: str | None, progress: bool
):
    """Yield each task's results. Longest tasks go first, and a fine-tuning starts as soon as the
    pre-trainings it loads are done, so no worker waits for a stage to end."""
    pretrains = sorted(pretrains, key=_work, reverse=True)
    finetunes = sorted(finetunes, key=_work, reverse=True)
    owner = {out: i for i, task in enumerate(pretrains) for out in task.outs}
    needs = [
        {owner[str(Path(c).parent.parent)] for c in task.checkpoints if c and str(Path(c).parent.parent) in owner}
        for task in finetunes
    ]  # a variant's given checkpoints (the zoo's) need no task
    from tqdm.auto import tqdm

    bar = tqdm(
        total=len(pretrains) + len(finetunes),
        desc="tasks (seeds of one run together)",
        disable=not progress or not sys.stderr.isatty(),
        dynamic_ncols=True,
    )  # a log file gets the run lines only
    if use_ray:
        ray = _ray_started(ray_address)
        pre_refs = [ray.remote(num_cpus=1)(execute).remote(t) for t in pretrains]
        after = ray.remote(num_cpus=1)(_execute_after)
        pending = pre_refs + [
            after.remote(t, *[pre_refs[i] for i in sorted(need)]) for t, need in zip(finetunes, needs)
        ]
        while pending:
            ready, pending = ray.wait(pending)
            for ref in ready:
                yield ray.get(ref)
                bar.update(1)
    elif workers <= 1:
        for task in [*pretrains, *finetunes]:
            yield execute(task)
            bar.update(1)
    else:
        with local_pool(workers) as pool:
            futures = {pool.submit(execute, t): i for i, t in enumerate(pretrains)}
            done_pretrains: set[int] = set()
            waiting = list(range(len(finetunes)))

            def submit_ready():
                for j in [j for j in waiting if needs[j] <= done_pretrains]:
                    waiting.remove(j)
                    futures[pool.submit(execute, finetunes[j])] = None

            submit_ready()
            while futures:
                finished, _ = wait(futures, return_when=FIRST_COMPLETED)
                for future in finished:
                    index = futures.pop(future)
                    yield future.result()
                    bar.update(1)
                    if index is not None:
                        done_pretrains.add(index)
                        submit_ready()
    bar.close()
