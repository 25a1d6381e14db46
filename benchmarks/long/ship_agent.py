"""Copy a finished pre-training's run folder into the package as the demo's agent, with its card.

    python benchmarks/long/ship_agent.py RUN_FOLDER [--name hopper-medium-v5-cqln-seed0]

writes ``src/enoto/assets/agents/NAME/``: ``checkpoints/offline_final.ckpt`` (the file as the
pre-training wrote it), ``config.json`` (the run's, with the dataset's path replaced by the name
its cache file resolves by, so ``enoto finetune --checkpoint`` finds the data where a user made it)
and ``CARD.md``: the command in a user's form, the commit, the dataset's sha256, the offline
evaluations, the machine and the files' sha256.
"""

import argparse
import datetime
import json
import shutil
from pathlib import Path

from enoto.run.logger import read_metrics
from enoto.zoo import cpu_model, sha256

ASSETS = Path(__file__).resolve().parents[2] / "src" / "enoto" / "assets" / "agents"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path, help="the pre-training's run folder (enoto pretrain --out)")
    parser.add_argument("--name", default="hopper-medium-v5-cqln-seed0")
    parser.add_argument(
        "--dataset-name",
        default="hopper-medium-v5-cpu",
        help="the name the dataset resolves by once made (enoto data make hopper-medium-v5 --preset cpu)",
    )
    args = parser.parse_args()
    stored = json.loads((args.run / "config.json").read_text())
    ckpt = args.run / "checkpoints" / "offline_final.ckpt"
    if not ckpt.exists():
        raise SystemExit(f"{ckpt} does not exist: the pre-training has not finished")
    run = stored["run"]
    data_path = Path(run["dataset"])
    data_sha = sha256(data_path)
    evals = [r for r in read_metrics(args.run / "metrics.jsonl") if r["kind"] == "eval"]
    out = ASSETS / args.name
    if out.exists():
        shutil.rmtree(out)
    (out / "checkpoints").mkdir(parents=True)
    shutil.copyfile(ckpt, out / "checkpoints" / "offline_final.ckpt")
    stored["run"] = {**run, "dataset": args.dataset_name}
    (out / "config.json").write_text(json.dumps(stored, indent=2) + "\n")
    last = evals[-1]
    scores = ", ".join(f"{e['normalized_score']:.1f}" for e in evals)
    sets = (
        [a for a in stored["command"][stored["command"].index("--set") + 1 :] if "=" in a]
        if "--set" in stored["command"]
        else []
    )
    command = (
        f"enoto data make hopper-medium-v5 --preset cpu --seed 0\n"
        f"enoto pretrain --method {run['method']} --dataset {args.dataset_name} --env {run['env_id']} "
        f"--preset {run['preset']} --seed {run['seed']} --offline-steps {run['offline_steps']} "
        f"--out RUN --set {' '.join(sets)}"
    )
    card = f"""# {args.name}: the demo's pre-trained agent

CQL-N (N = {stored["run"]["offline"]["num_critics"]}, `{run["method"]}`'s offline learner, the penalty averaged
over the members as the reference code computes it), pre-trained for {run["offline_steps"]:,} gradient steps
on the `cpu` hopper-medium-v5 data, seed {run["seed"]}, in {run["offline"].get("compute_dtype", "float32")}.
`enoto demo` fine-tunes it online with `enoto-cql`'s settings; `enoto finetune --checkpoint
{"src/enoto/assets/agents/" + args.name + "/checkpoints/offline_final.ckpt"} --method M --out DIR` with any
method whose online learner is SAC-N's.

- **Made by** (the user's form of the command this run folder records in `config.json`):

      {command.replace(chr(10), chr(10) + "      ")}

- **Commit**: {stored.get("enoto_commit")} (enoto {stored.get("enoto_version")}, JAX {stored.get("jax_version")}, Python {stored.get("python")}).
- **Dataset**: `{args.dataset_name}`, sha256 `{data_sha}` ({stored["dataset_card"]["transitions"]:,} transitions,
  mean normalised return {stored["dataset_card"]["normalized_return_mean"]:.1f}).
- **Offline score**: {last["normalized_score"]:.1f} normalised (return {last["return"]:.1f}) at step {last["step"]:,}, over
  {run["eval_episodes"]} deterministic episodes on the reset seeds of seed {run["seed"]}. Every evaluation
  ({run["offline_eval_interval"]:,} steps apart): {scores}.
- **Machine**: {cpu_model()}, one core; written {datetime.date.today().isoformat()}.
- **Files**: `checkpoints/offline_final.ckpt` sha256 `{sha256(out / "checkpoints" / "offline_final.ckpt")}`;
  `config.json` is the run's, its `dataset` set to `{args.dataset_name}` (it was `{data_path}`).
"""
    (out / "CARD.md").write_text(card)
    print(card)


if __name__ == "__main__":
    main()
