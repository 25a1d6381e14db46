"""Online SAC-N from scratch: enoto against Stable-Baselines-Jax (``sbx-rl``), equal settings, alternating.

    python benchmarks/compare_sbx.py --peer-python PY [--envs Hopper-v5,HalfCheetah-v5] [--critics 10,2]
        [--hidden 256,256 256,256,256] [--steps 6000] [--window 2000:6000] [--rounds 2]
        [--enoto-dtypes float32,bfloat16]
    python benchmarks/compare_sbx.py --peer-python PY --curves [--seeds 3] [--curve-steps 20000] ...
    python benchmarks/compare_sbx.py --peer-python PY --update-only 300 ...

``--peer-python`` is a Python with ``sbx-rl`` (benchmarks/sbx_peer.py runs there). Each round
runs, per setting, enoto then SBX in fresh processes, and reads environment steps per second
over the window (after compilation, one update per step from step 1,000, evaluations off).
enoto runs its ``sac`` method with the settings SBX's SAC has: N critics, the minimum in the
target and in the actor's objective, float32, batch 256, Adam 3e-4 for actor, critics and α,
α stepped last on log α (``temperature_order=last temperature_loss_form=log_alpha``), 1,000
uniform random steps. ``--enoto-dtypes float32,bfloat16`` adds enoto at its presets' product
dtype (bfloat16 products, float32 accumulation and parameters) beside the float32 runs; SBX stays
float32, the only dtype it offers. Prints one JSON line per measurement, then a summary with the
median ratio (enoto / SBX) per setting and enoto dtype. ``--curves`` runs both sides' learning curves instead (the
evaluations every 2,000 steps, 10 episodes, on enoto's evaluation seeds), so that equal speed is
seen to be equal work. ``--update-only U`` times the update alone on both sides instead, U updates
after compilation: enoto's ``sac`` update at the same settings through ``enoto.bench.time_updates``
(one jitted call per update on host batches, synthetic data of the task's sizes, with XLA's FLOP
count) against SBX's ``train(gradient_steps=1)`` on its filled buffer.
"""

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from compare_d3rlpy import run_json  # the last JSON line a command prints

from enoto.bench import steady_rate

HERE = Path(__file__).resolve().parent

EQUAL = [
    "actor_lr=3e-4",
    "critic_lr=3e-4",
    "temperature_lr=3e-4",
    "temperature_order=last",
    "temperature_loss_form=log_alpha",
    "batch_size=256",
    "learning_starts=1000",
    "random_steps=1000",
]
"""enoto's ``sac`` at SBX SAC's settings (benchmarks/sbx_peer.py's docstring lists them)."""


def equal_settings(critics: int, hidden: list[int], compute_dtype: str) -> list[str]:
    """``--set`` items of one measured setting: EQUAL, the dtype, N and the layers."""
    return [
        *EQUAL,
        f"compute_dtype={compute_dtype}",
        f"num_critics={critics}",
        f"hidden_dims={','.join(map(str, hidden))}",
    ]


def row_head(env: str, critics: int, hidden: list[int], compute_dtype: str) -> dict:
    """The fields that name an enoto measurement's setting."""
    return {"side": "enoto", "compute_dtype": compute_dtype, "env": env, "critics": critics, "hidden": hidden}


def enoto_side(
    env: str,
    critics: int,
    hidden: list[int],
    steps: int,
    window: tuple[int, int],
    seed: int,
    eval_interval: int,
    compute_dtype: str = "float32",
) -> dict:
    """enoto's env steps per second over ``window`` (its log lines there), and its evaluations."""
    lo, hi = window
    with tempfile.TemporaryDirectory() as out:
        settings = [
            *equal_settings(critics, hidden, compute_dtype),
            f"online_eval_interval={eval_interval or 10 * steps}",
            "log_interval=500",
            "eval_episodes=10",
        ]
        subprocess.run(
            [
                sys.executable,
                "-m",
                "enoto",
                "run",
                "--method",
                "sac",
                "--env",
                env,
                "--preset",
                "cpu",
                "--seed",
                str(seed),
                "--online-steps",
                str(steps),
                "--out",
                out,
                "--no-progress",
                "--set",
                *settings,
            ],
            check=True,
            capture_output=True,
            text=True,
        )
        records = [json.loads(line) for line in (Path(out) / "metrics.jsonl").read_text().splitlines()]
    train = [r for r in records if r.get("kind") == "train" and r.get("phase") == "online" and lo <= r["step"] <= hi]
    evals = [
        {"step": r["step"], "return": r["return"]}
        for r in records
        if r.get("kind") == "eval" and r.get("phase") == "online" and r["step"] > 0
    ]
    rate = steady_rate(train, "env_steps_per_sec") if not eval_interval else None
    return {
        **row_head(env, critics, hidden, compute_dtype),
        "seed": seed,
        "steps": steps,
        "window": list(window),
        "env_steps_per_sec": rate,
        "evaluations": evals,
    }


SIZES = {"Hopper-v5": (11, 3), "HalfCheetah-v5": (17, 6), "Walker2d-v5": (17, 6)}
"""Observation and action sizes of the tasks, for the synthetic data of ``--update-only``."""


def enoto_update_side(env: str, critics: int, hidden: list[int], updates: int, compute_dtype: str) -> dict:
    """enoto's ``sac`` update alone at the equal settings: updates/s and XLA's GFLOP per update."""
    from enoto import bench
    from enoto.run.methods import build_run_config, parse_overrides

    settings = parse_overrides(equal_settings(critics, hidden, compute_dtype))
    config = build_run_config("sac", env, None, preset="cpu", overrides=settings).online
    row = bench.time_updates(config, updates, *SIZES[env])
    return {
        **row_head(env, critics, hidden, compute_dtype),
        "updates_per_sec": row["updates_per_sec"],
        "gflop_per_update": row["gflop_per_update"],
    }


def sbx_side(
    peer: str,
    env: str,
    critics: int,
    hidden: list[int],
    steps: int,
    window: tuple[int, int],
    seed: int,
    eval_interval: int,
) -> dict:
    cmd = [
        peer,
        str(HERE / "sbx_peer.py"),
        "--env",
        env,
        "--critics",
        str(critics),
        "--hidden",
        *map(str, hidden),
        "--steps",
        str(steps),
        "--window",
        f"{window[0]}:{window[1]}",
        "--seed",
        str(seed),
        "--eval-interval",
        str(eval_interval),
    ]
    return run_json(cmd)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--peer-python", required=True)
    p.add_argument("--envs", default="Hopper-v5,HalfCheetah-v5")
    p.add_argument("--critics", default="10,2")
    p.add_argument("--hidden", nargs="+", default=["256,256", "256,256,256"])
    p.add_argument("--steps", type=int, default=6000)
    p.add_argument("--window", default="2000:6000")
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--curves", action="store_true")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--curve-steps", type=int, default=20000)
    p.add_argument("--update-only", type=int, default=0, help="time this many updates alone on both sides")
    p.add_argument("--enoto-dtypes", default="float32", help="enoto's compute_dtype values, each beside SBX's float32")
    a = p.parse_args()
    window = tuple(int(x) for x in a.window.split(":"))
    settings = [
        (env, int(n), [int(h) for h in hidden.split(",")])
        for env in a.envs.split(",")
        for n in a.critics.split(",")
        for hidden in a.hidden
    ]
    dtypes = a.enoto_dtypes.split(",")
    sides = [(dtype, lambda *x, d=dtype: enoto_side(*x, compute_dtype=d)) for dtype in dtypes]
    sides.append(("sbx", lambda *x: sbx_side(a.peer_python, *x)))
    if a.update_only:
        for _ in range(a.rounds):
            for env, n, hidden in settings:
                for dtype in dtypes:
                    print(json.dumps(enoto_update_side(env, n, hidden, a.update_only, dtype)), flush=True)
                peer = [a.peer_python, str(HERE / "sbx_peer.py"), "--env", env, "--critics", str(n), "--hidden"]
                print(json.dumps(run_json([*peer, *map(str, hidden), "--update-only", str(a.update_only)])), flush=True)
        return
    if a.curves:
        for env, n, hidden in settings:
            for seed in range(a.seeds):
                for _, side in sides:
                    print(json.dumps(side(env, n, hidden, a.curve_steps, window, seed, 2000)), flush=True)
        return
    rates: dict[tuple, dict[str, list[float]]] = {}
    for _ in range(a.rounds):
        for env, n, hidden in settings:
            for name, side in sides:
                row = side(env, n, hidden, a.steps, window, 0, 0)
                print(json.dumps(row), flush=True)
                rates.setdefault((env, n, tuple(hidden)), {}).setdefault(name, []).append(row["env_steps_per_sec"])
    for (env, n, hidden), r in rates.items():
        for dtype in dtypes:
            ratios = [e / s for e, s in zip(r[dtype], r["sbx"])]
            print(
                json.dumps(
                    {
                        "summary": True,
                        "env": env,
                        "critics": n,
                        "hidden": list(hidden),
                        "enoto_dtype": dtype,
                        "enoto": r[dtype],
                        "sbx": r["sbx"],
                        "ratios": ratios,
                        "median_ratio": statistics.median(ratios),
                    }
                )
            )


if __name__ == "__main__":
    main()
