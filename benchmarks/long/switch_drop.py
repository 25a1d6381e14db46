"""The drop after the switch, one setting at a time: the shipped agent (the demo's) fine-tuned
for a few thousand online steps by ENOTO-CQL and by variants that change one of its online
switches, several seeds vmapped from the same checkpoint; prints each variant's evaluations.

    python benchmarks/long/switch_drop.py --out DIR [--seeds 3] [--steps 5000] [--dataset F]
"""

import argparse
import csv
import dataclasses
from pathlib import Path

from enoto.cli import main as cli
from enoto.run import checkpoints
from enoto.run.experiment import run_experiments
from enoto.run.methods import build_run_config, checkpoint_settings

VARIANTS = {
    "enoto-cql": ("enoto-cql", []),
    "target_rule=min": ("enoto-cql", ["target_rule=min"]),
    "exploration=none": ("enoto-cql", ["exploration=none"]),
    "ucb_lambda=10": ("enoto-cql", ["exploration=ucb", "online.ucb_lambda=10"]),
    "ucb_lambda=1": ("enoto-cql", ["exploration=ucb", "online.ucb_lambda=1"]),
    "sunrise_weighting=none": ("enoto-cql", ["sunrise_weighting=none"]),
    "cqln-sacn": ("cqln-sacn", []),
    "cqln-sacn+penalty": ("cqln-sacn", ["online.conservative_weight=5.0", "online.backup=deterministic"]),
    "cqln-sacn+conservative_weight=5": ("cqln-sacn", ["online.conservative_weight=5.0"]),
    "cqln-sacn+backup=deterministic": ("cqln-sacn", ["online.backup=deterministic"]),
    "online_buffer=offline": ("enoto-cql", ["online_buffer=offline"]),
    "cqln-sacn+online_buffer=offline": ("cqln-sacn", ["online_buffer=offline"]),
    "switch_optimizers=reset": ("enoto-cql", ["switch_optimizers=reset"]),
    "cqln-sacn+peer-settings": ("cqln-sacn", ["switch_optimizers=reset", "compute_dtype=float32"]),
    "backup=deterministic": ("enoto-cql", ["online.backup=deterministic"]),
}
"""label -> (method, --set items): the demo's method and one switch changed at a time,
CQL-N→SAC-N (all three switches off), and CQL-N→SAC-N keeping the offline phase's CQL penalty
and backup online (CQL-N→CQL-N: what CQL→CQL is to CQL→SAC), and each of those two alone;
ENOTO with the offline data in its online buffer (the paper's ENOTO-CQL_buffer) and with fresh
optimisers at the switch; CQL-N→SAC-N at the settings of ``benchmarks/peer_finetune.py``'s d3rlpy
side (fresh Adam, float32)."""


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--steps", type=int, default=5000)
    p.add_argument("--eval-interval", type=int, default=1000)
    p.add_argument("--variants", default=",".join(VARIANTS))
    p.add_argument(
        "--dataset",
        default=None,
        help="the offline data (needed by online_buffer=offline; give it to "
        "every variant compared, so that only the named switch differs)",
    )
    a = p.parse_args()
    agent = cli.demo_agent()
    origin = checkpoints.origin(agent)
    for label in a.variants.split(","):
        method, sets = VARIANTS[label]
        sizes = checkpoint_settings(origin, method)
        overrides = {
            "online_eval_interval": a.eval_interval,
            "eval_episodes": 10,
            **dict(x.split("=", 1) for x in sets),
        }
        base = build_run_config(
            method,
            "Hopper-v5",
            a.dataset,
            seed=0,
            preset="cpu",
            offline_steps=0,
            online_steps=a.steps,
            overrides=overrides,
            checkpoint=sizes,
        )
        runs = [dataclasses.replace(base, seed=s) for s in range(a.seeds)]
        outs = [a.out / label / f"seed{s}" for s in range(a.seeds)]
        run_experiments(
            runs,
            outs,
            phases=("online",),
            checkpoint=agent,
            resume=all((o / "config.json").exists() for o in outs),
            progress=False,
        )
        for s, out in enumerate(outs):
            with open(out / "evaluations.csv") as f:
                scores = [f"{float(r['normalized_score']):.1f}" for r in csv.DictReader(f)]
            print(f"{label} seed {s}: {', '.join(scores)}", flush=True)


if __name__ == "__main__":
    main()
