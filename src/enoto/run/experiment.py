"""One experiment end to end: dataset and environment checks, the offline phase, the offline →
online switch, the online phase and resume. The output folder itself (layout, same-configuration
check, resume points) is :class:`enoto.run.folder.RunFolder`'s; the hosts that run experiments
(the CLI, sweeps) draw its learning curve (``enoto.views.plotting.plot_run``): the pipeline imports no
plotting."""

from __future__ import annotations

import dataclasses
import functools
import sys
from pathlib import Path
from typing import Any, Sequence

import jax

import enoto
from enoto import data
from enoto.agents import learner as learners
from enoto.envs import env_spec, make_env, task_kwargs
from enoto.errors import EnotoError
from enoto.run import checkpoints
from enoto.run.folder import PHASES, RunFolder
from enoto.run.logger import MetricsLogger, require_extras
from enoto.run.methods import SHAPE_FIELDS, RunConfig
from enoto.run.replay_files import load_replay
from enoto.run.training import PhaseContext, finetune_seeds, pretrain_seeds, scores_the_start


def switch_to_online(state: Any, online: Any, optimizers: str = "restore") -> Any:
    """Algorithm 1's switch (docs/algorithms.md, "The switch"), as the learner defines it."""
    return learners.learner_for(state).switch(state, online, optimizers)


def run_experiment(
    run: RunConfig,
    out_dir: str | Path,
    phases: Sequence[str] = PHASES,
    checkpoint: str | Path | None = None,
    resume: bool = False,
    tensorboard: bool = False,
    progress: bool | str = True,
    wandb: bool = False,
    notes: Sequence[str] = (),
) -> dict[str, Any]:
    """Run the phases asked for into ``out_dir``; returns the last evaluation of each phase."""
    return run_experiments(
        [run], [out_dir], phases, checkpoint, resume, tensorboard, progress, wandb=wandb, notes=notes
    )[0]


def _data_and_envs(runs: Sequence[RunConfig]):
    """The dataset (None without one), each seed's training and evaluation environments on the
    dataset's task (a maze's fixed goal), their spec, checked against the data, and the dataset card."""
    run = runs[0]
    dataset = data.load(run.dataset) if run.dataset else None
    task = task_kwargs(dataset.metadata, run.env_id) if dataset is not None else {}
    envs = [make_env(r.env_id, seed=r.seed, kwargs=task) for r in runs]
    eval_envs = [make_env(r.env_id, kwargs=task) for r in runs]
    spec = env_spec(envs[0])
    if dataset is not None:
        data.check_compatible(dataset, spec)
    card = _dataset_card(dataset, run.env_id)
    if card is not None and task:
        card["task_kwargs"] = task  # the evaluation and online task, in the folder's dataset card
    return dataset, envs, eval_envs, spec, card


def run_experiments(
    runs: Sequence[RunConfig],
    out_dirs: Sequence[str | Path],
    phases: Sequence[str] = PHASES,
    checkpoint: str | Path | Sequence[str | Path | None] | None = None,
    resume: bool = False,
    tensorboard: bool = False,
    progress: bool | str = True,
    wandb: bool = False,
    notes: Sequence[str] = (),
) -> list[dict[str, Any]]:
    """Several seeds of one configuration trained together (vmapped over seeds), one output
    folder each. ``runs`` may differ in ``seed`` only; ``checkpoint`` is one pre-trained
    checkpoint for every seed, or one per seed. ``tensorboard`` and ``wandb`` add those writers
    (:class:`MetricsLogger`), a W&B run per seed with its run's configuration. ``notes``: lines
    for stderr once every check has passed, just before training (a refusal stays one line); none
    on ``resume``, whose settings are the folder's."""
    require_extras(tensorboard, wandb)  # a writer's missing package: refused before anything is loaded or written
    run, starts = runs[0], _starts(runs, checkpoint)
    folders = [RunFolder(d) for d in out_dirs]
    phases = [p for p in PHASES if p in phases and (p != "offline" or run.pretrained)]
    if "offline" in phases and not run.dataset and starts[0] is None:  # 0 offline steps still start from the data
        raise EnotoError(f"method '{run.method}' pre-trains offline: it needs --dataset")
    dataset, envs, eval_envs, spec, card = _data_and_envs(runs)
    ctxs, points = [], []
    train_runs = [prepare_run(r, dataset) for r in runs]  # refused here, before any folder exists
    try:
        for r, folder, eval_env in zip(runs, folders, eval_envs):
            folder.open(r, resume, card, provenance())
            points.append(folder.resume_points() if resume else {})
            if resume:
                folder.truncate_metrics(points[-1], r)
            logger = MetricsLogger(folder.path, tensorboard=tensorboard, append=resume, wandb=wandb, config=r.to_json())
            ctxs.append(
                PhaseContext(
                    r,
                    logger,
                    folder,
                    eval_env,
                    dataset,
                    progress,
                    dataset_metadata=dataset.metadata if dataset is not None else None,
                )
            )
        if any(p != points[0] for p in points):
            raise EnotoError("--resume: the seeds' folders stopped at different steps; resume them one seed at a time")
        start_points = points[0]
        if resume and progress and start_points:
            _say_resuming(folders, start_points)
        states = None if starts[0] is None else learners.stack([_load_pretrained(c, run, spec) for c in starts])
        for note in () if resume else [*notes, *other_dataset_notes(run, starts, card)]:
            print(note, file=sys.stderr)
        if "offline" in phases:
            states = _offline_phase(train_runs, ctxs, spec, start_points, None if starts[0] is None else starts)
        if "online" in phases:
            if states is None and run.pretrained:
                states = _load_each(ctxs, "offline_final", train_runs[0].offline)
            _online_phase(
                train_runs,
                ctxs,
                envs,
                spec,
                states,
                start_points,
                from_checkpoint=starts[0] is not None and "offline" not in phases,
            )
    except BaseException:
        for folder in folders:  # refused or failed before its first checkpoint: nothing may block the retry
            folder.discard_if_unstarted()
        raise
    finally:
        for ctx in ctxs:
            assert ctx.logger is not None  # every context here writes to its folder's logger
            ctx.logger.close()
        for env in [*envs, *eval_envs]:
            env.close()
    return [folder.summary() for folder in folders]


def _say_resuming(folders: list[RunFolder], points: dict[str, int]) -> None:
    phase, step = _furthest(points)
    print(
        f"enoto: resuming {len(folders)} run(s) in {folders[0].path}{' …' if len(folders) > 1 else ''} "
        f"from {phase} step {step:,}",
        file=sys.stderr,
    )


def _furthest(points: dict[str, int]) -> tuple[str, int]:
    """The phase and step a resume goes on from: the online phase's point if there is one."""
    online = {k: v for k, v in points.items() if k.startswith("online")}
    chosen = online or points
    return ("online" if online else "offline"), max(chosen.values())


def _starts(runs: Sequence[RunConfig], checkpoint) -> list:
    """The pre-trained checkpoint of each seed, once the runs are checked to differ in their
    (distinct) seeds only."""
    for other in runs[1:]:
        if dataclasses.replace(other, seed=runs[0].seed) != runs[0]:
            raise EnotoError("runs trained together must differ in their seed only")
    if len({r.seed for r in runs}) != len(runs):
        raise EnotoError(f"--seeds: every seed must be distinct, got {[r.seed for r in runs]}")
    starts = [checkpoint] * len(runs) if checkpoint is None or isinstance(checkpoint, (str, Path)) else list(checkpoint)
    if len(starts) != len(runs) or (None in starts and any(c is not None for c in starts)):
        raise EnotoError("give one pre-trained checkpoint for every seed, or one for all")
    return starts


@functools.cache
def _git_commit() -> str | None:
    """The commit of the git checkout enoto's own files are tracked in ("-dirty" with local edits)."""
    import subprocess

    here = Path(enoto.__file__).parent

    def git(*args):
        return subprocess.run(["git", "-C", str(here), *args], capture_output=True, text=True, timeout=10)

    try:
        if git("ls-files", "--error-unmatch", "__init__.py").returncode != 0:
            return None  # installed from a wheel or a copy: not a checkout's files
        commit = git("rev-parse", "HEAD").stdout.strip()
        return commit + ("-dirty" if git("status", "--porcelain", "--", ".").stdout.strip() else "") if commit else None
    except (OSError, subprocess.SubprocessError):
        return None


def provenance() -> dict[str, Any]:
    """What config.json records of the command that wrote it: enoto's and jax's versions, the
    command line, and the git commit of the checkout enoto runs from (when it runs from one)."""
    import sys

    out = {"enoto_version": enoto.__version__, "jax_version": jax.__version__, "command": list(sys.argv)}
    commit = _git_commit()
    return {**out, "enoto_commit": commit} if commit else out


def prepare_run(run: RunConfig, dataset) -> RunConfig:
    """The run with its learner configs as training uses them: settings that depend on the data
    (IQL's reward normalisation) resolved from ``dataset``. config.json keeps the run as given,
    so a resumed run resolves them again from the same data."""
    try:
        return dataclasses.replace(
            run,
            online=learners.learner_for(run.online).prepare(run.online, dataset),
            offline=None if run.offline is None else learners.learner_for(run.offline).prepare(run.offline, dataset),
        )
    except ValueError as e:
        raise EnotoError(f"method '{run.method}': {e}") from None


def summarize(out_dir: str | Path) -> dict[str, Any]:
    """The last evaluation of each phase in a run folder."""
    return RunFolder(out_dir).summary()


CARD_IDENTITY = ("transitions", "episodes", "return_mean", "return_std")
"""The dataset card's fields that tell two files apart: equal for the same file, and a dataset
generated again on another machine or software stack differs in them."""


def other_dataset_notes(run: RunConfig, starts: Sequence, card: dict | None) -> list[str]:
    """A line for each pre-trained checkpoint whose pre-training read another dataset than the one
    this fine-tuning draws from online (``offline_ratio`` > 0 or ``online_buffer = offline``): the
    two dataset cards (its run folder's ``config.json`` and this run's) differ in CARD_IDENTITY.
    A note, not a refusal: fine-tuning on other data can be meant; unmeant, the fine-tuning's
    offline batches come from a file the critic was not trained on."""
    if card is None or not (run.offline_ratio > 0 or run.online_buffer == "offline"):
        return []
    lines = []
    for start in dict.fromkeys(str(c) for c in starts if c is not None):
        stored = RunFolder(checkpoints.run_folder_of(start)).stored_card()
        if stored is None or all(stored.get(k) == card.get(k) for k in CARD_IDENTITY):
            continue
        lines.append(
            f"enoto: note: '{start}' was pre-trained on another dataset than '{run.dataset}' "
            f"({_card_line(stored)}, here {_card_line(card)}); its fine-tuning's offline batches come from this one"
        )
    return lines


def _card_line(card: dict) -> str:
    size, mean = card.get("transitions"), card.get("return_mean")
    return (
        f"{size:,} transitions, mean return {mean:.1f}"
        if isinstance(size, int) and isinstance(mean, float)
        else "unknown"
    )


def _dataset_card(dataset, env_id: str) -> dict | None:
    card = data.summary(dataset, env_id) if dataset is not None else None
    if card is not None:
        card.pop("metadata", None)
    return card


def _load_each(ctxs: list[PhaseContext], name: str, config: Any) -> Any:
    """Each seed's checkpoint ``name``, its optimisers built from the run's ``config`` (the
    checkpoint's stored config would silently keep the rates it was written with)."""
    return learners.stack([checkpoints.load(_folder(c).checkpoint(name), config=config)[0] for c in ctxs])


def _folder(ctx: PhaseContext) -> RunFolder:
    """The context's run folder: every context of :func:`run_experiments` has one."""
    assert ctx.folder is not None
    return ctx.folder


def _fresh(runs: Sequence[RunConfig], spec, config: Any) -> Any:
    return learners.stack(
        [
            learners.learner_for(config).create(
                jax.random.PRNGKey(r.seed), spec.observation_dim, spec.action_dim, config
            )
            for r in runs
        ]
    )


def _offline_phase(runs, ctxs: list[PhaseContext], spec, resume_points: dict, continued: list | None = None) -> Any:
    """The offline phase from scratch, from the folder's own checkpoints (a resume), or, given
    ``continued`` (one checkpoint per seed, none of the folder's own yet), going on from those
    checkpoints' step, their optimiser states included, to ``offline_steps``: the offline phase's own
    course over the updates a fine-tuning would make instead (docs/results/cpu-claims.md)."""
    config = runs[0].offline
    if continued is not None and not resume_points:
        step = int(checkpoints.read_meta(continued[0])["extra"].get("step", 0))
        if any(int(checkpoints.read_meta(c)["extra"].get("step", 0)) != step for c in continued):
            raise EnotoError("the checkpoints an offline phase goes on from must share their step")
        if step >= runs[0].offline_steps:
            raise EnotoError(
                f"the checkpoint is at offline step {step:,}; going on from it needs offline_steps "
                f"above that (got {runs[0].offline_steps:,})"
            )
        return pretrain_seeds(
            learners.stack([checkpoints.load(c, config=config)[0] for c in continued]), config, ctxs, start_step=step
        )
    if "offline_final" in resume_points:
        if resume_points["offline_final"] < runs[0].offline_steps:  # extended: more offline steps
            return pretrain_seeds(
                _load_each(ctxs, "offline_final", config), config, ctxs, start_step=resume_points["offline_final"]
            )
        return _load_each(ctxs, "offline_final", config)
    if "offline_latest" in resume_points:
        return pretrain_seeds(
            _load_each(ctxs, "offline_latest", config), config, ctxs, start_step=resume_points["offline_latest"]
        )
    return pretrain_seeds(_fresh(runs, spec, config), config, ctxs)


def _online_phase(
    runs, ctxs: list[PhaseContext], envs, spec, states, resume_points: dict, from_checkpoint: bool = False
) -> None:
    """``from_checkpoint``: ``states`` are a given pre-trained checkpoint's, fine-tuned here without
    this folder's offline phase, so the loop scores them first as online step 0."""
    run = runs[0]
    if "online_final" in resume_points:
        if resume_points["online_final"] >= run.online_steps:
            return
        if not all(_folder(c).replay_file("buffer", "final").exists() for c in ctxs):
            raise EnotoError(
                f"--resume: '{_folder(ctxs[0]).path}' finished before enoto saved the replay at the end of "
                "a run, so it cannot be extended; start a new run"
            )
        finetune_seeds(
            _load_each(ctxs, "online_final", run.online),
            run.online,
            envs,
            ctxs,
            start_step=resume_points["online_final"],
            saved_replays=[load_replay(_folder(c), "final") for c in ctxs],
        )
        return
    if "online_latest" in resume_points:  # its replay is checked against it (load_replay)
        finetune_seeds(
            _load_each(ctxs, "online_latest", run.online),
            run.online,
            envs,
            ctxs,
            start_step=resume_points["online_latest"],
            saved_replays=[load_replay(_folder(c)) for c in ctxs],
        )
        return
    if states is None:  # from scratch
        states = _fresh(runs, spec, run.online)
    else:
        states = learners.stack(
            [switch_to_online(learners.unstack(states, k), run.online, run.switch_optimizers) for k in range(len(runs))]
        )
    finetune_seeds(states, run.online, envs, ctxs, evaluate_start=scores_the_start(run, from_checkpoint))


def _load_pretrained(path: str | Path, run: RunConfig, spec) -> Any:
    state, config, _ = checkpoints.load(path)
    if (state.observation_dim, state.action_dim) != (spec.observation_dim, spec.action_dim):
        raise EnotoError(
            f"checkpoint '{path}' was trained for observation/action dimensions "
            f"{state.observation_dim}/{state.action_dim}, "
            f"expected {spec.observation_dim}/{spec.action_dim} for {spec.env_id}"
        )
    want = learners.learner_for(run.online).name
    if learners.learner_for(config).name != want:
        raise EnotoError(
            f"checkpoint '{path}' holds the {learners.learner_for(config).name} learner; method "
            f"'{run.method}' fine-tunes the {want} learner"
        )
    for field in SHAPE_FIELDS:
        if field == "compute_dtype":  # the parameters are float32 at either dtype: any loads into any
            continue
        if getattr(config, field, None) != getattr(run.online, field, None):
            raise EnotoError(
                f"checkpoint '{path}' has {field}={getattr(config, field)}, the online learner "
                f"{getattr(run.online, field)}; pass --set {field}=... to match"
            )
    return state
