"""The ``enoto`` command line. Bad input ends with exit code 2 and one line naming the thing and
what was expected; a diverged run with exit code 3."""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import functools
import importlib
import json
import os
import signal
import sys
import typing
from pathlib import Path
from typing import Annotated, Any, Literal

import tyro

from enoto import choices
from enoto.cli.help import optional_arg, positional
from enoto.errors import EnotoError, WriteError, disk_full
from enoto.machine.compilation_cache import use_compilation_cache  # noqa: F401  (cli.use_compilation_cache, as before)

Overrides = Annotated[
    tuple[tuple[str, ...], ...],
    tyro.conf.UseAppendAction,
    tyro.conf.arg(
        name="set",
        help="KEY=VALUE settings, e.g. --set online.ucb_lambda=0 eval_episodes=3; repeated --set flags add up",
    ),
]
"""Each ``--set`` flag takes one or more KEY=VALUE items, and repeated flags accumulate (a later
flag used to replace an earlier one silently)."""


@dataclasses.dataclass(frozen=True)
class OnlineSwitches:
    """The online phase's three switches, as flags of their own (each also a `--set` key)."""

    exploration: Annotated[choices.Exploration | None, optional_arg(choices.Exploration)] = None
    """Online action selection (default: the method's)."""
    sunrise_weighting: Annotated[choices.SunriseWeighting | None, optional_arg(choices.SunriseWeighting)] = None
    """Online SUNRISE weighted backup (default: the method's)."""
    target_rule: Annotated[choices.TargetRuleName | None, optional_arg(choices.TargetRuleName)] = None
    """Online ensemble target rule (default: the method's)."""


@dataclasses.dataclass(frozen=True)
class Output:
    """How a run writes: resume, TensorBoard, Weights & Biases, progress bars."""

    resume: bool = False
    """Continue the run already in --out from its last checkpoint."""
    tensorboard: bool = False
    """Also write TensorBoard event files (OUT/tensorboard; the tensorboard extra)."""
    wandb: bool = False
    """Also log the same scalars and the run's config to Weights & Biases (the wandb extra;
    WANDB_MODE=offline keeps the run on disk, WANDB_PROJECT names the project)."""
    progress: bool = True
    """Show progress bars (on a terminal; lines in a log file). --no-progress prints one line per
    log interval and evaluation instead."""


def _writing(output: Output) -> dict:
    """run_experiments' keywords: --no-progress asks for lines, never for silence."""
    return {**dataclasses.asdict(output), "progress": True if output.progress else "lines"}


Switches = Annotated[OnlineSwitches, tyro.conf.OmitArgPrefixes]
Outputs = Annotated[Output, tyro.conf.OmitArgPrefixes]


def _build(
    method,
    env,
    dataset,
    seed,
    preset,
    offline_steps,
    online_steps,
    overrides,
    switches: OnlineSwitches = OnlineSwitches(),
    checkpoint: dict | None = None,
    print_config: bool = False,
):
    """The RunConfig a command line asks for, and the notes to print once it runs (a preset's
    bfloat16 on a CPU without bfloat16 instructions, :func:`enoto.machine.hardware.bfloat16_hint`);
    ``checkpoint``: the settings a pre-trained checkpoint fixes, which ``--set`` overrides
    (:func:`enoto.run.methods.resolve`).
    ``print_config``: print it with each value's source (:func:`enoto.run.methods.explained`) and stop."""
    from enoto.machine.hardware import bfloat16_hint
    from enoto.run.methods import explained, parse_overrides, resolve

    if env is None:  # the environment the dataset names
        from enoto import data

        env = data.guess_env(dataset, data.load(dataset)) if dataset else None
        if env is None:
            raise EnotoError(
                "--env is needed: "
                + ("no --dataset given" if not dataset else f"dataset {dataset!r} names no environment")
            )

    settings = parse_overrides([item for group in overrides for item in group])
    for field in dataclasses.fields(OnlineSwitches):
        if getattr(switches, field.name) is not None:
            settings[f"online.{field.name}"] = getattr(switches, field.name)
    run, sources = resolve(
        method,
        env,
        dataset,
        seed=seed,
        preset=preset,
        offline_steps=offline_steps,
        online_steps=online_steps,
        overrides=settings,
        checkpoint=checkpoint,
    )
    if print_config:
        print("\n".join(explained(run, sources)))
        raise _Printed
    hint = bfloat16_hint(run, sources)
    return run, [hint] if hint else []


class _Printed(Exception):
    """``--print-config`` printed the configuration: the command stops there (exit 0)."""


def _report(summary: dict) -> None:
    print(json.dumps(summary))


def _draw(outs) -> None:
    """Each run folder's curve.png (the pipeline leaves drawing to its hosts)."""
    from enoto.views.plotting import plot_run

    for out in outs:
        plot_run(out)


def run(
    method: str,
    out: Path,
    env: str | None = None,
    dataset: str | None = None,
    seed: int | None = None,
    preset: choices.RunPreset = "cpu",
    offline_steps: int | None = None,
    online_steps: int | None = None,
    overrides: Overrides = (),
    print_config: bool = False,
    switches: Switches = OnlineSwitches(),
    seeds: str | None = None,
    output: Outputs = Output(),
) -> None:
    """Pre-train offline, then fine-tune online (methods without an offline phase only fine-tune).

    Args:
        method: enoto-cql, cqln-sacn, cql-sac, cql-cql, scratch, sac, iql, awac, calql, pex, br, lapo or enoto-lapo.
        out: Output folder (config.json, metrics.jsonl, checkpoints/, curve.png).
        env: Gymnasium environment id, e.g. Hopper-v5 (default: the one the dataset names).
        dataset: D4RL-layout HDF5 file, or a dataset name (e.g. hopper-medium-v5-demo).
        seed: Random seed (default 0).
        preset: paper (GPU), cpu (this machine) or smoke (tests).
        offline_steps: Offline gradient steps (default: the preset's).
        online_steps: Online environment steps (default: the preset's).
        seeds: Several seeds trained together in this process (vmapped): a count K (seeds 0..K-1) or a list
            such as 0,1,2; writes OUT/seed<k>/.
        print_config: Print the merged configuration, each value with where it came from (preset, method,
            task, --set), and stop without running.
    """
    from enoto.run.experiment import run_experiments

    if seeds is not None and seed is not None:
        raise EnotoError("give --seed for one run or --seeds for several, not both")
    config, notes = _build(
        method,
        env,
        dataset,
        seed or 0,
        preset,
        offline_steps,
        online_steps,
        overrides,
        switches,
        print_config=print_config,
    )
    if seeds is None:
        runs, outs = [config], [out]
    else:
        seed_list = parse_seeds(seeds)
        runs, outs = [dataclasses.replace(config, seed=k) for k in seed_list], [out / f"seed{k}" for k in seed_list]
    for summary in run_experiments(runs, outs, **_writing(output), notes=notes):
        _report(summary)
    _draw(outs)


def parse_seeds(text: str, flag: str = "--seeds") -> list[int]:
    """``--seeds`` of `run` and `sweep` (and sweep's ``--only-seeds``): a count K means seeds
    0..K-1, a comma list (``0,1,2``, or ``5,`` for seed 5 alone) the seeds themselves."""
    try:
        if "," not in text:
            count = int(text)
            if count < 1:
                raise ValueError
            return list(range(count))
        seeds = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        seeds = []
    if not seeds or len(set(seeds)) != len(seeds):
        raise EnotoError(f"{flag} '{text}': expected a count such as 3 (seeds 0, 1, 2) or distinct seeds such as 0,1,2")
    return seeds


def pretrain(
    method: str,
    dataset: str,
    out: Path,
    env: str | None = None,
    seed: int = 0,
    preset: choices.RunPreset = "cpu",
    offline_steps: int | None = None,
    overrides: Overrides = (),
    print_config: bool = False,
    output: Outputs = Output(),
) -> None:
    """Offline phase only; writes checkpoints/offline_final.ckpt for ``enoto finetune``.

    Args:
        method: A method with an offline phase: any but scratch and sac.
        dataset: D4RL-layout HDF5 file, or a dataset name.
        out: Output folder.
        env: Gymnasium environment id used for evaluation (default: the one the dataset names).
        seed: Random seed.
        preset: paper, cpu or smoke.
        offline_steps: Offline gradient steps (default: the preset's).
        print_config: Print the merged configuration, each value with where it came from (preset, method,
            task, --set), and stop without running.
    """
    from enoto.run.experiment import run_experiment

    config, notes = _build(
        method, env, dataset, seed, preset, offline_steps, None, overrides, print_config=print_config
    )
    if not config.pretrained:
        raise EnotoError(f"method '{method}' has no offline phase; use `enoto run` for it")
    _report(run_experiment(config, out, phases=("offline",), **_writing(output), notes=notes))
    _draw([out])


def finetune(
    checkpoint: Path,
    out: Path,
    method: str | None = None,
    env: str | None = None,
    dataset: str | None = None,
    seed: int = 0,
    preset: choices.RunPreset | None = None,
    online_steps: int | None = None,
    overrides: Overrides = (),
    print_config: bool = False,
    switches: Switches = OnlineSwitches(),
    output: Outputs = Output(),
) -> None:
    """Online phase only, starting from a pre-trained checkpoint; what the checkpoint knows (its
    method, environment, preset, dataset and network sizes) is the default of each argument.

    Args:
        checkpoint: A checkpoint written by the offline phase (RUN/checkpoints/offline_final.ckpt), or
            zoo:NAME for a pre-training in the zoo (`enoto zoo list`).
        out: Output folder.
        method: The online learner's method: any method with an offline phase (default: the one that pre-trained it).
        env: Gymnasium environment id (default: the checkpoint's, else the one the dataset names).
        dataset: The offline dataset, for diagnostics, a seeded or mixed buffer (default: the checkpoint's, if found).
        seed: Random seed.
        preset: Loop settings (default: the checkpoint's run's); network sizes always come from the checkpoint.
        online_steps: Online environment steps (default: the preset's).
        print_config: Print the merged configuration, each value with where it came from (preset, method,
            task, --set), and stop without running.
    """
    from enoto import zoo
    from enoto.run.experiment import run_experiment

    checkpoint = zoo.resolve(checkpoint)
    method, env, dataset, preset, sizes = _checkpoint_defaults(checkpoint, method, env, dataset, preset)
    config, notes = _build(
        method,
        env,
        dataset,
        seed,
        preset,
        0,
        online_steps,
        overrides,
        switches,
        checkpoint=sizes,
        print_config=print_config,
    )
    _report(run_experiment(config, out, phases=("online",), checkpoint=checkpoint, **_writing(output), notes=notes))
    _draw([out])


def _checkpoint_defaults(checkpoint: Path, method, env, dataset, preset):
    """``finetune``'s method, environment, dataset and preset: those given, else the checkpoint's
    (:func:`enoto.run.checkpoints.origin`); and its network sizes as settings of both learners (which
    must match to load it), which ``--set`` still overrides."""
    from enoto import data
    from enoto.run import checkpoints
    from enoto.run.methods import checkpoint_settings

    known = checkpoints.origin(checkpoint)
    method = method or known.get("method")
    if method is None:
        raise EnotoError(
            f"checkpoint '{checkpoint}' does not say which method trained it (no run folder's config.json "
            "beside it); give --method"
        )
    from enoto.run.methods import METHODS

    if method in METHODS and METHODS[method].offline is None:
        raise EnotoError(
            f"method '{method}' has no offline phase, so it fine-tunes no pre-trained checkpoint; "
            f"`enoto run --method {method}` trains it from scratch"
        )
    if dataset is None and known.get("dataset"):
        try:
            if not str(known["dataset"]).startswith("minari:"):
                data.resolve(known["dataset"])
            dataset = known["dataset"]
        except EnotoError:
            print(
                f"enoto: note: the checkpoint's dataset '{known['dataset']}' is not found; fine-tuning without it "
                "(give --dataset if the method needs it)",
                file=sys.stderr,
            )
    sizes = checkpoint_settings(known, method)
    return method, env or known.get("env_id"), dataset, preset or known.get("preset", "cpu"), sizes


def demo(
    out: Path = Path("demo-run"),
    online_steps: int | None = None,
    pretrain: bool = False,
    offline_steps: int | None = None,
    progress: bool = True,
) -> None:
    """ENOTO-CQL fine-tuning the pre-trained CQL-N agent shipped with enoto on Hopper-v5 (about 3
    minutes on 2 cores): the switch, then SAC-N + WeightedMinPair + SUNRISE online. Prints the
    agent's score at the switch, the lowest online score and the final one, and draws curve.png.

    Args:
        out: Output folder (replaced if it holds an earlier demo).
        online_steps: Online environment steps (default 20,000, the `cpu` preset's).
        pretrain: Pre-train a CQL-N agent first, on the small hopper-medium-v5-demo dataset shipped
            with enoto, instead of starting from the shipped agent (its offline steps: --offline-steps).
        offline_steps: Offline gradient steps with --pretrain (default 1,500).
        progress: Show progress bars.
    """
    import shutil

    from enoto.run.experiment import run_experiment
    from enoto.run.folder import RunFolder
    from enoto.run.methods import build_run_config, checkpoint_settings

    if offline_steps is not None and not pretrain:
        raise EnotoError("--offline-steps is for --pretrain: the shipped agent is already pre-trained")
    folder = RunFolder(out)
    if folder.config.exists():
        command = json.loads(folder.config.read_text()).get("command") or []
        if command[1:2] != ["demo"]:
            raise EnotoError(
                f"output folder '{out}' holds a run that `enoto demo` did not write; the demo replaces "
                "only its own folders: choose another --out"
            )
        shutil.rmtree(out)
    steps = DEMO_ONLINE_STEPS if online_steps is None else online_steps
    if pretrain:
        config = build_run_config(
            "enoto-cql",
            "Hopper-v5",
            "hopper-medium-v5-demo",
            seed=0,
            preset="cpu",
            offline_steps=DEMO_OFFLINE_STEPS if offline_steps is None else offline_steps,
            online_steps=steps,
            overrides=DEMO_OVERRIDES,
        )
        summary = run_experiment(config, out, progress=True if progress else "lines")
        start, start_label = summary["offline"]["normalized_score"], "at the end of pre-training"
    else:
        from enoto.run import checkpoints

        agent = demo_agent()
        sizes = checkpoint_settings(checkpoints.origin(agent), "enoto-cql")
        config = build_run_config(
            "enoto-cql",
            "Hopper-v5",
            None,
            seed=0,
            preset="cpu",
            offline_steps=0,
            online_steps=steps,
            overrides=DEMO_OVERRIDES,
            checkpoint=sizes,
        )  # no data needed
        summary = run_experiment(
            config, out, phases=("online",), checkpoint=agent, progress=True if progress else "lines"
        )
        start, start_label = folder.records("eval")[0]["normalized_score"], "of the shipped agent at the switch"
    _draw([out])
    online = [r["normalized_score"] for r in folder.records("eval") if r["phase"] == "online" and r["step"] > 0]
    print(
        f"demo finished: metrics, checkpoints and curve.png in {out}/\n"
        f"  normalised score {start_label}: {start:.1f}\n"
        f"  lowest online:  {min(online):.1f}\n"
        f"  final online:   {online[-1]:.1f}"
    )
    _report(summary)


def demo_agent() -> Path:
    """The pre-trained CQL-N agent shipped with enoto (its run folder's checkpoint; CARD.md beside
    it says how it was made)."""
    from importlib import resources

    return Path(str(resources.files("enoto") / "assets" / "agents" / DEMO_AGENT / "checkpoints" / "offline_final.ckpt"))


DEMO_AGENT = "hopper-medium-v5-cqln-seed0"
"""The shipped agent's run folder under ``enoto/assets/agents/``."""
DEMO_OFFLINE_STEPS = 1500
DEMO_ONLINE_STEPS = 20_000  # the cpu preset's online steps
DEMO_OVERRIDES = {"offline_eval_interval": 500, "online_eval_interval": 1000, "log_interval": 250, "eval_episodes": 10}


def bench(
    algo: choices.BenchAlgo = "sac-n",
    num_critics: int = 10,
    steps: int = 100,
    batch_size: int = 256,
    hidden_dims: tuple[int, ...] = (256, 256, 256),
    observation_dim: int = 17,
    action_dim: int = 6,
    compute_dtype: Literal["float32", "bfloat16"] = "float32",
    fused: int = 1,
    seeds: int = 1,
) -> None:
    """Time ``steps`` updates on synthetic data after compiling; prints one JSON line, with XLA's
    count of floating-point operations and bytes per update.

    Args:
        algo: sac-n (WeightedMinPair + SUNRISE, the online learner), cql-n (the offline learner), or
            iql, awac, lapo-n, calql (their learners with this command's N, batch and layers).
        num_critics: N.
        steps: Timed updates.
        batch_size: Batch size.
        hidden_dims: Hidden layers of actor and critics.
        observation_dim: Observation dimension of the synthetic data.
        action_dim: Action dimension of the synthetic data.
        compute_dtype: float32 or bfloat16 matrix multiplies.
        fused: Updates fused per jitted call with lax.scan (1: one call per update, as online).
        seeds: Seeds vmapped in one process; the JSON line's seed_updates_per_sec is seeds × updates/s.
    """
    from enoto.bench import bench_updates

    print(
        json.dumps(
            bench_updates(
                algo,
                num_critics,
                steps,
                batch_size,
                hidden_dims,
                observation_dim,
                action_dim,
                compute_dtype,
                fused,
                seeds,
            )
        )
    )


def _labels(text: str) -> list[str]:
    """The labels of a comma-separated list (`--only`, `--states`), blanks dropped."""
    return [label.strip() for label in text.split(",") if label.strip()]


def _selection(only: str | None, only_datasets: str | None, only_seeds: str | None):
    """The part of a grid ``--only``, ``--only-datasets`` and ``--only-seeds`` name."""
    from enoto.sweep import Selection

    labels, names = tuple(_labels(only or "")), tuple(_labels(only_datasets or ""))
    if only is not None and not labels:
        raise EnotoError("--only: give comma-separated labels of the grid's variants, e.g. --only IQL,AWAC")
    if only_datasets is not None and not names:
        raise EnotoError(
            "--only-datasets: give comma-separated datasets of the grid, e.g. --only-datasets hopper-medium-v5"
        )
    return Selection(labels, names, tuple(_only_seeds(only_seeds)) if only_seeds is not None else ())


def _only_seeds(text: str) -> list[int]:
    """``--only-seeds``: the grid's seeds themselves, ``3`` for seed 3 and ``0,1,2`` for three
    (never a count, which would select seeds the user did not write)."""
    try:
        seeds = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        seeds = []
    if not seeds or len(set(seeds)) != len(seeds) or min(seeds) < 0:
        raise EnotoError(f"--only-seeds '{text}': expected distinct seeds of the grid, such as 3 or 0,1,2")
    return seeds


def sweep(
    file: tyro.conf.Positional[Path | None] = None,
    out: Path = Path("sweep"),
    methods: str | None = None,
    datasets: str | None = None,
    seeds: str = "3",
    preset: choices.RunPreset = "cpu",
    offline_steps: int | None = None,
    online_steps: int | None = None,
    env: str | None = None,
    overrides: Overrides = (),
    workers: int | None = None,
    ray: str | None = None,
    progress: bool = True,
    only: str | None = None,
    only_datasets: str | None = None,
    only_seeds: str | None = None,
) -> None:
    """Run a grid of methods × datasets × seeds; rerunning skips finished runs and resumes the rest.

    Args:
        file: Sweep YAML (datasets, seeds, preset, variants); or use --methods/--datasets/--seeds.
        out: Sweep folder (pretrained/, runs/, summary.json).
        methods: Short form: comma-separated methods (each its own label).
        datasets: Short form: comma-separated datasets (names or paths; env inferred from the name).
        seeds: Short form: a count K (seeds 0..K-1) or a list such as 0,1,2.
        preset: Short form: paper, cpu or smoke.
        offline_steps: Short form: offline gradient steps (default: the preset's).
        online_steps: Short form: online environment steps (default: the preset's).
        env: Short form: the Gymnasium environment of every dataset (default: inferred from each name).
        workers: Local worker processes (default: one per core this process may use, each pinned
            to its core, which measured faster than vmapping more seeds in one process).
        ray: Run the runs as Ray tasks (the ray extra): `--ray local` on a local instance,
            `--ray ADDRESS` on a cluster.
        progress: Show progress bars.
        only: Comma-separated labels: run only these variants of the grid (and the pre-trainings they
            start from); summary.json still lists every run, the others as excluded.
        only_datasets: Comma-separated datasets of the grid (as it names them, or without .hdf5): run
            only these, as --only does for labels.
        only_seeds: Seeds of the grid themselves (4 for seed 4, 0,1,2 for three; not a count): run only
            these, as --only does for labels.
    """
    from enoto import sweep as sweeps
    from enoto.run.methods import parse_overrides

    if file is not None and (methods or datasets or env or overrides):
        raise EnotoError(
            "enoto sweep: give a sweep FILE or the short form (--methods, --datasets, --env, --set), not both"
        )
    if file is not None:
        spec = sweeps.load_spec(file)
    elif methods and datasets:
        settings = parse_overrides([item for group in overrides for item in group])
        spec = sweeps.spec_from_flags(
            methods, datasets, tuple(parse_seeds(seeds)), preset, offline_steps, online_steps, env, settings
        )
    else:
        raise EnotoError("enoto sweep needs a sweep FILE.yaml, or --methods and --datasets")
    summary = sweeps.run_sweep(
        spec,
        out,
        workers=workers,
        use_ray=ray is not None,
        ray_address=None if ray in (None, "local") else ray,
        progress=progress,
        selection=_selection(only, only_datasets, only_seeds),
    )
    counts = collections.Counter(r["status"] for r in summary["runs"])
    print(json.dumps({"summary": str(out / "summary.json"), "runs": len(summary["runs"]), "status": counts}))


def plot(
    sweep_dirs: tyro.conf.Positional[tuple[Path, ...]],
    out: Path | None = None,
    format: Literal["png", "pdf", "svg"] = "png",
    states: Annotated[str | None, tyro.conf.arg(metavar="LABEL[,LABEL...]", help_behavior_hint="")] = None,
) -> None:
    """Paper-style figures and the table of final and best normalised scores for a sweep folder,
    a run folder or a --seeds folder (mean ± std over its seeds), or several drawn as one: their
    runs together (a run or --seeds folder labelled with its method, and its name where folders share
    one; folders that differ in their seed and dataset only are one label, their seeds pooled), figure
    groups of one name joined.

    Args:
        sweep_dirs: Folders written by `enoto sweep`, `enoto run` (with or without --seeds) or `enoto pretrain`.
        out: Where to write the figures, scores.md and scores.csv (default: FIRST_DIR/plots).
        format: The figures' file format (pdf and svg keep text and lines sharp on slides).
        states: Labels whose online states are drawn per dataset in one t-SNE against the dataset's,
            their distances to it in scores.md and states.csv (tsne extra; default: the grid file's
            `states:`, else none).
    """
    from enoto.views.plotting import plot_sweep

    labels = _labels(states) if states else None
    result = plot_sweep(list(sweep_dirs), out, fmt=format, states=labels)
    print(json.dumps({"files": result["files"]}))


def evaluate(
    checkpoint: tyro.conf.Positional[Annotated[Path, tyro.conf.arg(metavar="CHECKPOINT")]],
    episodes: int | None = None,
    video: Path | None = None,
    seed: int | None = None,
    env: str | None = None,
) -> None:
    """Evaluate a checkpoint as training does (the deterministic policy, the same episodes);
    prints one JSON line with the return's mean and std and the normalised score.

    Args:
        checkpoint: Any checkpoint enoto writes: a run folder's checkpoints/*.ckpt (offline_final,
            online_latest, ...), a run folder (its last checkpoint: online_final, else online_latest,
            offline_final, offline_latest), a file saved by the Python API's Agent.save, or zoo:NAME.
        episodes: Evaluation episodes (default: the run's eval_episodes).
        video: Record the first episode to this .mp4 (the video extra; MuJoCo renders off-screen,
            with MUJOCO_GL=egl unless set).
        seed: Reset seed of the first episode; episode e uses seed + e (default: the run's
            evaluation seed, as in training).
        env: Gymnasium environment to act in (default: the run's), of the same dimensions.
    """
    from enoto.api import Agent
    from enoto.views.video import require_writer

    if episodes is not None and episodes < 1:
        raise EnotoError(f"--episodes {episodes}: expected at least 1")
    if video is not None:
        if video.suffix.lower() != ".mp4":
            raise EnotoError(f"--video '{video}': expected a file name ending in .mp4")
        require_writer()  # refused before the checkpoint loads
    agent = Agent.load(checkpoint, env_id=env)
    n = agent.run.eval_episodes if episodes is None else episodes
    result = agent.evaluate(n, seed=seed, video=video)
    _report(
        {
            "checkpoint": str(agent.loaded_from),
            "method": agent.method,
            "env_id": agent.env_id,
            "phase": agent.phase,
            "episodes": n,
            "seed": agent.run.eval_seed if seed is None else seed,
            **result,
            **({"video": str(video)} if video is not None else {}),
        }
    )


def zoo_commands() -> None:
    """Pre-trainings kept for fine-tuning: `enoto zoo list` (name, method, dataset, step, score),
    `enoto zoo add RUN --name NAME` (copy a pre-training in, with its card); `enoto zoo COMMAND --help`."""
    main(["zoo", "--help"])  # main() parses `enoto zoo …` itself: this entry is the top-level help's line


def data() -> None:
    """Datasets: `enoto data info FILE_OR_NAME` (the card and checks), `make NAME` (generate a
    D4RL-style dataset), `slice`, `list`; `enoto data COMMAND --help` for each."""
    main(["data", "--help"])  # main() parses `enoto data …` itself: this entry is the top-level help's line


COMMANDS = {
    "run": run,
    "pretrain": pretrain,
    "finetune": finetune,
    "evaluate": evaluate,
    "sweep": sweep,
    "plot": plot,
    "data": data,
    "zoo": zoo_commands,
    "demo": demo,
    "bench": bench,
}


def _parse_only(fn):
    """``fn`` with the same signature, returning the call instead of making it, so that parsing
    (whose refusals :func:`_parse` condenses) and running are apart; its help made plain
    (:func:`enoto.cli.help.plain_help`)."""
    from enoto.cli.help import plain_help

    @functools.wraps(fn)
    def parsed(*args, **kwargs):
        return lambda: fn(*args, **kwargs)

    return plain_help(parsed)


def _refusal(event: Any, commands: dict, args: list[str]) -> str | None:
    """One line for a command line tyro refuses, from the event of its parse-error hook
    (``tyro._errors.on_parse_error``); None for an event this does not know, whose refusal
    tyro then prints itself. A flag the chosen command does not take names the closest one it
    does (:func:`command_flags`)."""
    from tyro import _errors as events

    from enoto.errors import did_you_mean

    def name(argument: Any) -> str:
        return argument.display_name() if argument is not None else "a value"

    if isinstance(event, events.UnrecognizedArgs):
        command = args[0] if args and args[0] in commands else None
        flags = command_flags(commands[command]) if command else []
        flag = next((t.split("=", 1)[0] for t in event.tokens if t.startswith("--")), None)
        if flag is not None:
            where = f"{event.prog} {command}" if command else event.prog
            return f"unknown flag {flag} for `{where}`{did_you_mean(flag, flags)}"
        return f"unknown command {event.tokens[0]!r}{did_you_mean(event.tokens[0], list(commands))}"
    if isinstance(event, events.MissingArgs):
        missing = event.missing_arguments
        where = " ".join([event.prog, missing[0].source_parser.prog_suffix]).strip() if missing else event.prog
        shown = [a.arg.display_name().upper() if a.arg.is_positional() else a.arg.display_name() for a in missing]
        return f"{where} needs {', '.join(shown)}"
    if isinstance(event, events.MissingSubcommand):
        return f"{event.prog} needs a command: {', '.join(event.subcommand_spec.parser_from_name)}"
    if isinstance(event, events.InvalidChoice):
        choices = ", ".join(sorted(c for c in event.choices if c != "None"))  # None: the flag not given
        return f"{name(event.argument)} {event.value!r}: expected one of {choices}"
    if isinstance(event, events.BadValue):
        given = f" {event.offending_value!r}" if event.offending_value is not None else ""
        needs = "needs a value" if event.reason == "too_few_values" else "takes no value"
        return f"{name(event.argument)}{given}: {needs}"
    if isinstance(event, events.InstantiationFailure):
        reason = event.message.splitlines()[-1].removeprefix("- ").split(": ", 1)[-1]  # the last type tried
        return f"{name(event.argument)}: {reason}"
    return None


class _Refused(Exception):
    """A command line refused, with its one line (raised from tyro's parse-error hook)."""


def _parse(commands: dict, prog: str, args: list[str], description: str | None = None):
    """The chosen command, ready to run; a refused command line (unknown flag, bad choice, missing
    argument) exits with code 2 and one line, help prints as tyro draws it."""

    def refuse(event: Any) -> None:
        line = _refusal(event, commands, args)
        if line is not None:
            raise _Refused(line)

    # tyro's hook is private (tyro._errors, pinned in pyproject.toml); without it tyro's own box stands
    hook = getattr(importlib.import_module("tyro._errors"), "on_parse_error", None)
    try:
        with hook(refuse) if hook is not None else contextlib.nullcontext():
            return tyro.extras.subcommand_cli_from_dict(
                {k: _parse_only(f) for k, f in commands.items()}, prog=prog, args=args, description=description
            )
    except _Refused as e:
        command = args[0] if args and args[0] in commands else ""
        print(f"{prog}: error: {e} (see {' '.join([prog, command, '--help']).replace('  ', ' ')})", file=sys.stderr)
        sys.exit(2)


RESUMABLE = ("run", "pretrain", "finetune")
"""The commands whose ``--out DIR --resume`` alone continues: the rest comes from DIR/config.json."""


def _flag_groups(args: list[str]) -> list[list[str]]:
    """A command line's flags with their values, in order (a value never starts with ``--``)."""
    groups: list[list[str]] = []
    for arg in args:
        if arg.startswith("--") or not groups:
            groups.append([arg])
        else:
            groups[-1].append(arg)
    return groups


def with_stored_command(argv: list[str]) -> list[str]:
    """``enoto run|pretrain|finetune --out DIR --resume [flags]``: the flags of the command
    DIR/config.json records that are not given, before those given (which the folder's
    same-configuration check then compares with the run it holds); any other command line as it is."""
    if argv[:1] not in [[c] for c in RESUMABLE] or "--resume" not in argv or "--out" not in argv[:-1]:
        return argv
    out = Path(argv[argv.index("--out") + 1])
    config = out / "config.json"
    seed_folders = sorted(out.glob("seed*/config.json"))
    if not config.exists() and seed_folders:  # a --seeds run: each seed's folder holds the command
        config = seed_folders[0]
    try:
        stored = json.loads(config.read_text()).get("command") or []
    except (OSError, ValueError):
        return argv
    if argv[0] not in stored[1:2]:
        return argv
    if config.parent == out and "--seeds" in stored:
        raise EnotoError(
            f"--out {out}: one seed of the --seeds run in {out.parent}; resume the run: "
            f"enoto {argv[0]} --out {out.parent} --resume"
        )
    given = {group[0] for group in _flag_groups(argv[1:])}
    kept = [
        arg
        for group in _flag_groups(stored[2:])
        if group[0] not in given and group[0].startswith("--")
        for arg in group
    ]
    return [argv[0], *kept, *argv[1:]]


def command_flags(fn) -> list[str]:
    """The flags a command takes, read from its signature as tyro names them: ``--name-with-dashes``
    for each parameter (the name ``tyro.conf.arg`` gives it, if any), ``--no-name`` beside a boolean,
    the fields of a dataclass parameter without its prefix (``OmitArgPrefixes``); none for a
    positional one (``tests/test_cli_help.py`` checks them against tyro's own parser)."""
    flags: list[str] = []
    for param_name, hint in typing.get_type_hints(fn, include_extras=True).items():
        if param_name == "return" or positional(hint):
            continue
        annotated = typing.get_origin(hint) is Annotated
        base, metadata = (typing.get_args(hint)[0], hint.__metadata__) if annotated else (hint, ())
        if dataclasses.is_dataclass(base):
            flags += command_flags(base)
            continue
        given = next((m.name for m in metadata if getattr(m, "name", None)), None)
        flag = "--" + (given or param_name).replace("_", "-")
        flags += [flag, f"--no-{flag[2:]}"] if base is bool else [flag]
    return flags


def main(argv: list[str] | None = None) -> None:
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        argv = with_stored_command(argv)
    except EnotoError as e:
        print(f"enoto: error: {e}", file=sys.stderr)
        sys.exit(e.exit_code)
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")
    use_compilation_cache()
    signal.signal(signal.SIGTERM, _terminated)
    if argv[:1] in (["--version"], ["-V"]):
        from enoto import __version__

        print(f"enoto {__version__}")
        return
    try:
        if argv[:1] == ["data"]:
            from enoto.cli.data import DATA_COMMANDS

            command = _parse(DATA_COMMANDS, "enoto data", argv[1:])
        elif argv[:1] == ["zoo"]:
            from enoto.cli.zoo import ZOO_COMMANDS

            command = _parse(ZOO_COMMANDS, "enoto zoo", argv[1:])
        else:
            command = _parse(
                COMMANDS,
                "enoto",
                argv,
                description="Offline-to-online RL with Q-ensembles (ENOTO). `enoto --version` prints the version.",
            )
        try:
            command()
        except _Printed:
            pass
        sys.stdout.flush()
    except EnotoError as e:
        print(f"enoto: error: {e}", file=sys.stderr)
        sys.exit(e.exit_code)
    except KeyboardInterrupt:
        again = (
            "run `enoto demo` again to start over"
            if argv[:1] == ["demo"]
            else "the same command with --resume goes on from its last checkpoint"
            if argv[:1] in [[c] for c in RESUMABLE]
            else "rerun the same command: finished runs are skipped"
            if argv[:1] == ["sweep"]
            else "nothing was saved"
        )
        print(f"enoto: interrupted; {again}", file=sys.stderr)
        sys.exit(130)
    except BrokenPipeError:  # `enoto data info … | head`: the reader left; say nothing more
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        sys.exit(1)
    except OSError as e:  # a full disk met by a writer that does not explain itself (a log line, a figure)
        line = disk_full(e)
        if line is None:
            raise
        print(f"enoto: error: {line}", file=sys.stderr)
        sys.exit(WriteError.exit_code)


def _terminated(signum, frame) -> None:
    """SIGTERM (a cluster's preemption, ``kill``) ends a command as Ctrl-C does; inside a
    training loop both are deferred to the step's end and saved there (:mod:`enoto.run.interrupts`)."""
    raise KeyboardInterrupt


if __name__ == "__main__":
    main()
