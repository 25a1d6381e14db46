"""Parity of enoto's learners with d3rlpy 2.8.1 at equal settings and seeds (not part of CI).

    python benchmarks/parity_d3rlpy.py --peer-python PATH --dataset ../shared/data/hopper-medium-v5.hdf5 \
        --out parity/ [--side both|enoto|peer] [--cases cql-2,cql-10,sac] [--seeds 0,1,2] [--compute-dtype bfloat16]
    python benchmarks/parity_d3rlpy.py --out parity/ --report     # table + figure from what has run

Cases, all at the ``cpu`` preset's sizes (2 × 128 networks, actor lr 1e-4, critic lr 3e-4,
temperature lr 1e-4, batch 256):
- ``cql-2`` / ``cql-10``: CQL with N = 2 / 10 critics, offline on ``--dataset`` for
  ``--offline-steps`` gradient steps, β = 5 averaged over members (enoto's default, the reference
  code's), the deterministic backup, n = 10. d3rlpy 2.8.1 sums the penalty over members, so it
  gets ``conservative_weight`` β/N, the same loss.
- ``sac``: SAC from scratch, N = 2, ``--online-steps`` steps on ``--env``; 1,000 uniform random
  steps, updates from step 1,000 (enoto's ``sac`` method; d3rlpy's ``random_steps`` and
  ``update_start_step``).
- ``awac-e2o``: the awac method at its defaults (E2O's d3rlpy 1.x fork's tanh Gaussian and target
  without entropy term) against d3rlpy 2.8.1's AWAC given the fork's two differences
  (``d3rlpy_parity_peer.py --awac-form e2o``); ``awac`` runs d3rlpy 2.8.1's own AWAC.
- ``iql``, ``awac``, ``calql``: the methods, ``--offline-steps`` offline then
  ``--baseline-online-steps`` online, updates from step 1,000 without random steps; d3rlpy gets
  the same sizes and rates (IQL: the return-range reward scale ×1000, enoto set to d3rlpy's log σ
  map and a constant actor rate; AWAC: λ and batch 1024, and enoto's defaults are d3rlpy's
  losses, L2 1e-4 on the summed actor loss included; Cal-QL: fixed β = 5 per member, the max
  backup, 50/50 batches). What d3rlpy computes otherwise is listed in docs/algorithms.md (IQL's
  joint Q/V step; AWAC's peer buffer holds 2M, enoto's 1M, which differ only for datasets over
  1M minus the online steps).
Both sides evaluate the deterministic policy on the same episode seeds (enoto's: 10,000 +
1,000 · seed + e). Every (case, side, seed) is one line of ``OUT/results.jsonl``; lines already
there are skipped, so an interrupted comparison resumes. The peer runs with one torch thread.
"""

import argparse
import json
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
CASES = {
    "cql-2": ("cql-sac", 2),
    "cql-10": ("cqln-sacn", 10),
    "sac": ("sac", 2),
    "iql": ("iql", 2),
    "awac": ("awac", 2),
    "awac-e2o": ("awac", 2),
    "calql": ("calql", 2),
    "iql-pex": ("iql", 2),
    "calql-corl": ("calql", 2),
}
"""case -> (enoto method, number of critics)."""
BASELINES = ("iql", "awac", "awac-e2o", "calql", "iql-pex", "calql-corl")
"""Cases trained offline, then online for ``--baseline-online-steps``."""
PARITY_OVERRIDES = {
    "iql": {
        "log_std_parameterization": "sigmoid",
        "offline.actor_lr_decay_steps": "0",
        # d3rlpy's IQL (ikostrikov's settings), as the comparison of 2026-12-13 ran enoto's
        # method before it followed PEX's code
        "expectile": "0.7",
        "advantage_temperature": "3.0",
        "reward_normalization": "return_range",
        "critic_target_value": "updated",
        "advantage_value": "updated",
        "clip_sample": "true",
        "switch_target": "keep",
        "online_buffer": "offline",
        "offline_ratio": "0",
        "switch_optimizers": "restore",
    },
    # the iql method's defaults since 2026-12-15 (PEX's code: τ 0.9, β 10, rewards unscaled, the
    # critics' target from V before its step, which is d3rlpy's joint Q/V step too, online batches
    # half dataset), with d3rlpy's choices where it has no option: its sigmoid log σ, a constant
    # actor rate, the actor's advantage from the stepped V, the clamped sample, targets and
    # optimisers kept at the switch
    "iql-pex": {
        "log_std_parameterization": "sigmoid",
        "offline.actor_lr_decay_steps": "0",
        "advantage_value": "updated",
        "clip_sample": "true",
        "switch_target": "keep",
        "switch_optimizers": "restore",
    },
    # the calql method's defaults since 2026-12-15 (CORL's: β = 10 on each member's penalty, the
    # dataset's z-scoring, 2-layer critics, α lr 5e-3), with d3rlpy's choices where it has no
    # option: its deterministic backup (CORL: a sampled a' without entropy), α's loss on α, α
    # stepped before the actor, which reads the stepped critics (CORL: log α, all from before the step)
    "calql-corl": {
        "backup": "deterministic",
        "temperature_loss_form": "alpha",
        "temperature_order": "first",
        "actor_q_params": "updated",
    },
    # d3rlpy 2.8.1's AWAC: its Gaussian N(tanh m, σ²) and its target at temperature 1, the awac
    # method's defaults until 2026-12-24 (E2O's d3rlpy 1.x fork's tanh Gaussian and entropy-free
    # target since)
    "awac": {"policy_distribution": "gaussian", "backup": "soft"},
    "calql": {  # the settings d3rlpy's CalQL is given (fixed β = 5 per member, the max backup), as on 2026-12-13
        "conservative_weight": "5.0",
        "backup": "max",
        "normalize_observations": "false",
        "critic_hidden_layers": "none",
        "temperature_lr": "1e-4",
        "temperature_loss_form": "alpha",
        "actor_q_params": "updated",
        "online.cql_lower_bound": "returns_to_go",
    },
}
"""Where enoto is set to d3rlpy's choice for the comparison: IQL's log σ map, its actor rate kept
constant (d3rlpy has no schedule unless given one) and d3rlpy's IQL settings; Cal-QL as d3rlpy's
CalQL is configured by the peer. These are the comparisons docs/benchmarks.md reports (2026-12-13),
not the methods' defaults since 2026-12-15 (docs/algorithms.md's tables)."""


def done(results: Path) -> set[tuple]:
    if not results.exists():
        return set()
    return {(r["case"], r["side"], r["seed"]) for r in map(json.loads, results.read_text().splitlines())}


def run_peer(a, case: str, seed: int) -> dict:
    from enoto.run.methods import build_run_config

    method, n = CASES[case]  # the settings enoto's side runs with, so both sides read the same values
    run = build_run_config(method, a.env, a.dataset, seed=seed, preset="cpu", overrides=PARITY_OVERRIDES.get(case, {}))
    learner = run.offline if run.pretrained else run.online
    common = [
        "--env",
        a.env,
        "--num-critics",
        str(n),
        "--seed",
        str(seed),
        "--eval-seed",
        str(run.eval_seed),
        "--eval-episodes",
        str(a.eval_episodes),
        "--hidden-dims",
        ",".join(map(str, learner.hidden_dims)),
        "--actor-lr",
        str(learner.actor_lr),
        "--critic-lr",
        str(learner.critic_lr),
        "--batch-size",
        str(learner.batch_size),
    ]
    if hasattr(learner, "temperature_lr"):
        common += ["--temperature-lr", str(learner.temperature_lr)]
    if case == "sac":
        extra = [
            "sac",
            "--steps",
            str(a.online_steps),
            "--eval-interval",
            str(a.online_eval_interval),
            "--learning-starts",
            str(run.learning_starts),
            "--buffer-capacity",
            str(run.buffer_capacity),
        ]
    elif case in BASELINES:
        extra = [
            case.split("-")[0],
            "--dataset",
            a.dataset,
            "--steps",
            str(a.offline_steps),
            "--eval-interval",
            str(a.offline_eval_interval),
            "--online-steps",
            str(a.baseline_online_steps),
            "--online-eval-interval",
            str(a.online_eval_interval),
            "--learning-starts",
            str(run.learning_starts),
            "--buffer-capacity",
            str(run.buffer_capacity),
        ]
        if case.startswith("awac"):
            # the peer multiplies --weight-decay by B (its summed loss against a mean one): enoto's
            # default loss is d3rlpy's sum already, so it gets the L2 divided by B, d3rlpy's 1e-4.
            per = learner.batch_size if learner.actor_loss_reduction == "sum" else 1
            extra += [
                "--awac-lambda",
                str(learner.awac_lambda),
                "--weight-decay",
                str(learner.actor_weight_decay / per),
                "--awac-form",
                "e2o" if case == "awac-e2o" else "d3rlpy2",
            ]
        if case == "iql-pex":
            extra += [
                "--expectile",
                str(learner.expectile),
                "--weight-temp",
                str(learner.advantage_temperature),
                "--iql-return-scale",
                str(int(learner.reward_normalization == "return_range")),
                "--online-mix",
                str(run.offline_ratio),
            ]
        if case == "calql-corl":
            extra += ["--max-q-backup", "0", "--normalize-observations", str(int(learner.normalize_observations))]
        if case.startswith("calql"):
            extra += [
                "--conservative-weight",
                str(learner.conservative_weight),
                "--num-samples",
                str(learner.cql_num_samples),
            ]
    else:
        weight = (
            learner.conservative_weight / n if learner.conservative_reduction == "mean" else learner.conservative_weight
        )
        extra = [
            "cql",
            "--dataset",
            a.dataset,
            "--steps",
            str(a.offline_steps),
            "--eval-interval",
            str(a.offline_eval_interval),
            "--conservative-weight",
            str(weight),
            "--num-samples",
            str(learner.cql_num_samples),
        ]
    out = subprocess.run(
        [a.peer_python, str(HERE / "d3rlpy_parity_peer.py"), *extra, *common],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    peer = json.loads([line for line in out.splitlines() if line.startswith("{")][-1])
    return {
        "versions": {k: peer[k] for k in ("peer", "torch", "gymnasium", "mujoco")},
        "evaluations": peer["evaluations"],
    }


def run_enoto(a, case: str, seeds: list[int]) -> dict[int, dict]:
    """The seeds of one case trained together (vmapped), as ``enoto run --seeds`` does."""
    import dataclasses
    import importlib.metadata

    from enoto.run.experiment import run_experiments
    from enoto.run.logger import read_metrics
    from enoto.run.methods import build_run_config

    method, _ = CASES[case]
    overrides = {
        "eval_episodes": a.eval_episodes,
        "offline_eval_interval": a.offline_eval_interval,
        "online_eval_interval": a.online_eval_interval,
        "compute_dtype": a.compute_dtype,
    }
    online_steps = a.baseline_online_steps if case in BASELINES else a.online_steps
    base = build_run_config(
        method,
        a.env,
        a.dataset if case != "sac" else None,
        preset="cpu",
        offline_steps=a.offline_steps,
        online_steps=online_steps,
        overrides={**overrides, **PARITY_OVERRIDES.get(case, {})},
    )
    runs = [dataclasses.replace(base, seed=s) for s in seeds]
    outs = [Path(a.out) / "enoto" / case / f"seed{s}" for s in seeds]
    phases = ("online",) if case == "sac" else ("offline", "online") if case in BASELINES else ("offline",)
    run_experiments(runs, outs, phases=phases, resume=True, progress=False)
    import gymnasium
    import mujoco

    versions = {
        "enoto": importlib.metadata.version("enoto"),
        "jax": importlib.metadata.version("jax"),
        "gymnasium": gymnasium.__version__,
        "mujoco": mujoco.__version__,
    }
    results = {}
    for seed, out in zip(seeds, outs):
        evals = [r for r in read_metrics(out / "metrics.jsonl") if r["kind"] == "eval" and r["phase"] in phases]
        results[seed] = {
            "versions": versions,
            "evaluations": [
                {
                    "step": r["step"] + (a.offline_steps if r["phase"] == "online" and len(phases) == 2 else 0),
                    "phase": r["phase"],
                    "return": r["return"],
                }
                for r in evals
            ],
        }
    return results


def normalised(env_id: str, ret: float) -> float:
    from enoto.envs import normalized_score

    return float(normalized_score(env_id, ret, None))


def report(out: Path) -> None:
    """A table per case (final normalised score per seed, means, the done-means check) and a
    figure of both sides' curves, mean ± std over seeds."""
    import numpy as np

    rows = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
    lines = []
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cases = [c for c in CASES if any(r["case"] == c for r in rows)]
    fig, axes = plt.subplots(1, len(cases), figsize=(4.5 * len(cases), 3.4), squeeze=False)
    for ax, case in zip(axes[0], cases):
        finals, late = {}, {}
        for side, color in (("enoto", "C0"), ("d3rlpy", "C1")):
            mine = sorted((r for r in rows if r["case"] == case and r["side"] == side), key=lambda r: r["seed"])
            if not mine:
                continue
            steps = [e["step"] for e in mine[0]["evaluations"]]
            curves = np.array(
                [[normalised(r["env"], e["return"]) for e in r["evaluations"]][: len(steps)] for r in mine]
            )
            m, s = curves.mean(0), curves.std(0)
            ax.plot(steps, m, color=color, label=f"{side} ({len(mine)} seeds)")
            ax.fill_between(steps, m - s, m + s, color=color, alpha=0.2)
            half = max(steps) / 2
            finals[side] = {r["seed"]: normalised(r["env"], r["evaluations"][-1]["return"]) for r in mine}
            late[side] = {
                r["seed"]: float(
                    np.mean([normalised(r["env"], e["return"]) for e in r["evaluations"] if e["step"] > half])
                )
                for r in mine
            }
            lines.append(f"<!-- {case} {side}: {json.dumps(mine[0]['versions'])} -->")
        ax.set_title(case)
        ax.set_xlabel(
            {"sac": "environment steps"}.get(
                case, "gradient steps (then environment steps)" if case in BASELINES else "gradient steps"
            )
        )
        ax.set_ylabel("normalised return")
        ax.legend()
        seeds = sorted(set().union(*[set(v) for v in finals.values()]))
        lines.append(
            f"\n**{case}** (final evaluation; in brackets the mean of the evaluations in the second half)\n\n"
            "| seed | enoto | d3rlpy 2.8.1 |\n|---|---|---|"
        )
        for seed in seeds:
            cells = [
                f"{finals[s][seed]:.1f} ({late[s][seed]:.1f})" if seed in finals.get(s, {}) else "—"
                for s in ("enoto", "d3rlpy")
            ]
            lines.append(f"| {seed} | {cells[0]} | {cells[1]} |")
        if len(finals) == 2:
            e, d = np.array(list(finals["enoto"].values())), np.array(list(finals["d3rlpy"].values()))
            el, dl = np.array(list(late["enoto"].values())), np.array(list(late["d3rlpy"].values()))
            margin = max(3.0, float(d.std()))
            verdict = "holds" if e.mean() >= d.mean() - margin else "FAILS"
            lines.append(
                f"| mean ± std | {e.mean():.1f} ± {e.std():.1f} ({el.mean():.1f} ± {el.std():.1f}) "
                f"| {d.mean():.1f} ± {d.std():.1f} ({dl.mean():.1f} ± {dl.std():.1f}) |"
            )
            lines.append(
                f"\nenoto's final mean no lower than d3rlpy's by more than max(3, peer std = {d.std():.1f}): "
                f"**{verdict}**"
            )
    fig.tight_layout()
    fig.savefig(out / "parity.png", dpi=110)
    (out / "parity.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--peer-python", default=sys.executable)
    p.add_argument("--dataset", default=str(HERE.parent.parent / "shared" / "data" / "hopper-medium-v5.hdf5"))
    p.add_argument("--env", default="Hopper-v5")
    p.add_argument("--out", default="parity")
    p.add_argument("--side", choices=["both", "enoto", "peer"], default="both")
    p.add_argument("--cases", default="cql-2,cql-10,sac")
    p.add_argument("--seeds", default="0,1,2")
    p.add_argument("--offline-steps", type=int, default=5000)
    p.add_argument("--online-steps", type=int, default=20_000)
    p.add_argument("--offline-eval-interval", type=int, default=1000)
    p.add_argument("--online-eval-interval", type=int, default=2000)
    p.add_argument("--eval-episodes", type=int, default=10)
    p.add_argument("--baseline-online-steps", type=int, default=5000, help="online phase of iql, awac, calql")
    p.add_argument(
        "--compute-dtype",
        default="float32",
        choices=["float32", "bfloat16"],
        help="enoto's matmul dtype (the bfloat16 parity check: --side enoto --compute-dtype bfloat16)",
    )
    p.add_argument("--report", action="store_true", help="only write OUT/parity.md and OUT/parity.png")
    a = p.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    if a.report:
        report(out)
        return
    results = out / "results.jsonl"
    seeds = [int(s) for s in a.seeds.split(",")]
    for case in a.cases.split(","):
        if a.side in ("both", "enoto"):
            todo = [s for s in seeds if (case, "enoto", s) not in done(results)]
            if todo:
                for seed, res in run_enoto(a, case, todo).items():
                    with open(results, "a") as f:
                        f.write(json.dumps({"case": case, "side": "enoto", "seed": seed, "env": a.env, **res}) + "\n")
                    print(
                        json.dumps(
                            {
                                "case": case,
                                "side": "enoto",
                                "seed": seed,
                                "final": normalised(a.env, res["evaluations"][-1]["return"]),
                            }
                        ),
                        flush=True,
                    )
        if a.side in ("both", "peer"):
            for seed in seeds:
                if (case, "d3rlpy", seed) in done(results):
                    continue
                res = run_peer(a, case, seed)
                with open(results, "a") as f:
                    f.write(json.dumps({"case": case, "side": "d3rlpy", "seed": seed, "env": a.env, **res}) + "\n")
                print(
                    json.dumps(
                        {
                            "case": case,
                            "side": "d3rlpy",
                            "seed": seed,
                            "final": normalised(a.env, res["evaluations"][-1]["return"]),
                        }
                    ),
                    flush=True,
                )
    report(out)


if __name__ == "__main__":
    main()
