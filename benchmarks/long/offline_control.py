"""The offline continuation beside a fine-tuning: a pre-trained agent's own offline training
continued for as many updates as the online window, at each online seed, evaluated on the same
episodes as that seed's fine-tuning (docs/results/cpu-claims.md, "Controls").

    python benchmarks/long/offline_control.py --checkpoint zoo:NAME|PATH|shipped --out DIR \
        [--seeds 10 | --seed S] [--updates 4000] [--eval-interval 500]

Seed s writes DIR/seed<s>/: the checkpoint's run (its config.json: learner, data, preset) with
seed s, going on from the checkpoint's step, optimiser states included, for ``--updates`` more
gradient steps (a fine-tuning of ``--steps`` online steps makes ``steps − learning_starts``
updates), evaluated every ``--eval-interval`` updates with 10 episodes. Its records' steps are
the checkpoint's step plus the updates made. Rerunning resumes. The seeds run one process each,
one after another (vmapped seeds match a lone run to rounding only, and these are compared with
lone fine-tunings seed by seed). ``--seed S`` runs seed S alone: the control of a grid whose seed S
fine-tunes pre-training seed S (``--checkpoint zoo:cql10-DATASET-seedS``).
"""

import argparse
import dataclasses
from pathlib import Path

from enoto import zoo
from enoto.cli import main as cli
from enoto.run import checkpoints
from enoto.run.experiment import run_experiments
from enoto.run.folder import RunFolder


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", required=True, help="zoo:NAME, a run folder's offline checkpoint, or 'shipped'")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--seed", type=int, default=None, help="this seed alone")
    p.add_argument("--updates", type=int, default=4000)
    p.add_argument("--eval-interval", type=int, default=500)
    a = p.parse_args()
    path = cli.demo_agent() if a.checkpoint == "shipped" else zoo.resolve(a.checkpoint)
    stored = RunFolder(checkpoints.run_folder_of(path)).stored_run()
    if stored is None:
        raise SystemExit(f"{path} is not in a run folder with its config.json")
    step = int(checkpoints.read_meta(path)["extra"]["step"])
    base = dataclasses.replace(
        stored,
        offline_steps=step + a.updates,
        online_steps=0,
        eval_episodes=10,
        offline_eval_interval=a.eval_interval,
        log_interval=a.eval_interval,
        keep_offline_checkpoints=0,
    )
    for seed in range(a.seeds) if a.seed is None else [a.seed]:
        out = a.out / f"seed{seed}"
        if (out / "checkpoints" / "offline_final.ckpt").exists():
            continue
        run_experiments(
            [dataclasses.replace(base, seed=seed)],
            [out],
            phases=("offline",),
            checkpoint=path,
            resume=(out / "config.json").exists(),
            progress=False,
        )
        scores = [f"{r['normalized_score']:.1f}" for r in RunFolder(out).records("eval")]
        print(f"seed {seed}: {', '.join(scores)}", flush=True)


if __name__ == "__main__":
    main()
