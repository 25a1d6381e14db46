"""Throughput of enoto against d3rlpy 2.8.1 (PyTorch CPU), same workload, alternating.

    python benchmarks/compare_d3rlpy.py [--peer-python PATH] [--rounds 3] [--algos sac-n,cql-n]
    python benchmarks/compare_d3rlpy.py --end-to-end --dataset FILE.hdf5 [--compute-dtype bfloat16] ...

Each round runs enoto and the d3rlpy peer (benchmarks/d3rlpy_peer.py) one after the other, in
fresh processes, at the paper's sizes (N = 10, 3 × 256 layers, batch 256). Prints one JSON line
per measurement and a summary with the median ratios. ``--peer-python`` is a Python with the
``bench`` extra (default: this one).

Update only (default): ``enoto bench`` (one jitted call per update, host batches) against
d3rlpy's bare ``update`` on synthetic data (observation 17, action 6).

``--end-to-end``: offline training steps per second as a user waits for them, ``enoto
pretrain --preset paper`` against d3rlpy's ``fit`` on the same D4RL-layout file, logging and
evaluation off on both sides, compilation and d3rlpy's first steps excluded. enoto's rate is
read off its metrics log between the first and the last log line. ``cql-n`` is the ENOTO
offline learner (CQL-N, β = 5, n = 10, deterministic backup) against d3rlpy's CQL at the same
sizes; ``sac-n`` is SAC-N trained offline (no penalty, soft backup, min target) against d3rlpy's
SAC ``fit`` on the file.
"""

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from enoto.bench import steady_rate

HERE = Path(__file__).resolve().parent


def run_json(cmd):
    out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
    return json.loads([line for line in out.splitlines() if line.startswith("{")][-1])


END_TO_END = {  # algo: (enoto pretrain settings, enoto steps and log interval, peer fit steps)
    "cql-n": ([], (60, 15), 40),
    "sac-n": (["offline.conservative_weight=0", "offline.backup=soft"], (1200, 300), 400),
}


def enoto_pretrain_rate(algo: str, dataset: str, env: str, compute_dtype: str) -> dict:
    """Steps per second of ``enoto pretrain`` between its first and last log line."""
    settings, (steps, interval), _ = END_TO_END[algo]
    with tempfile.TemporaryDirectory() as out:
        subprocess.run(
            [
                sys.executable,
                "-m",
                "enoto",
                "pretrain",
                "--method",
                "enoto-cql",
                "--dataset",
                dataset,
                "--env",
                env,
                "--preset",
                "paper",
                "--offline-steps",
                str(steps),
                "--out",
                out,
                "--no-progress",
                "--set",
                f"offline_eval_interval={10 * steps}",
                f"log_interval={interval}",
                f"compute_dtype={compute_dtype}",
                *settings,
            ],
            check=True,
            capture_output=True,
            text=True,
        )
        logs = [json.loads(line) for line in (Path(out) / "metrics.jsonl").read_text().splitlines()]
    train = [r for r in logs if r.get("kind") == "train" and r.get("phase") == "offline"]
    return {"updates_per_sec": steady_rate(train, "updates_per_sec"), "steps": train[-1]["step"] - train[0]["step"]}


def end_to_end(a):
    summary = {}
    for algo in a.algos.split(","):
        ratios = []
        for r in range(a.rounds):
            ours = enoto_pretrain_rate(algo, a.dataset, a.env, a.compute_dtype)
            peer = run_json(
                [
                    a.peer_python,
                    str(HERE / "d3rlpy_peer.py"),
                    "--algo",
                    algo,
                    "--num-critics",
                    str(a.num_critics),
                    "--steps",
                    str(END_TO_END[algo][2]),
                    "--dataset",
                    a.dataset,
                ]
            )
            ratio = ours["updates_per_sec"] / peer["updates_per_sec"]
            ratios.append(ratio)
            print(
                json.dumps(
                    {
                        "round": r,
                        "mode": "end-to-end",
                        "algo": algo,
                        "compute_dtype": a.compute_dtype,
                        "enoto": ours["updates_per_sec"],
                        "d3rlpy": peer["updates_per_sec"],
                        "ratio": ratio,
                    }
                ),
                flush=True,
            )
        summary[algo] = {"median_ratio": statistics.median(ratios), "ratios": ratios}
    print(json.dumps({"summary": summary, "mode": "end-to-end"}))


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--peer-python", default=sys.executable)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--algos", default="sac-n,cql-n")
    p.add_argument("--num-critics", type=int, default=10)
    p.add_argument("--enoto-args", default="", help="extra arguments for enoto bench, e.g. '--compute-dtype bfloat16'")
    p.add_argument("--end-to-end", action="store_true", help="enoto pretrain against d3rlpy fit on --dataset")
    p.add_argument("--dataset", help="D4RL-layout HDF5 file (--end-to-end)")
    p.add_argument("--env", default="Hopper-v5", help="the dataset's environment (--end-to-end)")
    p.add_argument("--compute-dtype", default="float32", choices=["float32", "bfloat16"], help="enoto's (--end-to-end)")
    a = p.parse_args()
    if a.end_to_end:
        if not a.dataset:
            p.error("--end-to-end needs --dataset")
        return end_to_end(a)
    steps = {"sac-n": (100, 40), "cql-n": (12, 6)}
    summary = {}
    for algo in a.algos.split(","):
        ours_steps, peer_steps = steps[algo]
        ratios = []
        for r in range(a.rounds):
            ours = run_json(
                [
                    sys.executable,
                    "-m",
                    "enoto.cli",
                    "bench",
                    "--algo",
                    algo,
                    "--num-critics",
                    str(a.num_critics),
                    "--steps",
                    str(ours_steps),
                    *a.enoto_args.split(),
                ]
            )
            peer = run_json(
                [
                    a.peer_python,
                    str(HERE / "d3rlpy_peer.py"),
                    "--algo",
                    algo,
                    "--num-critics",
                    str(a.num_critics),
                    "--steps",
                    str(peer_steps),
                ]
            )
            ratio = ours["updates_per_sec"] / peer["updates_per_sec"]
            ratios.append(ratio)
            print(
                json.dumps(
                    {
                        "round": r,
                        "algo": algo,
                        "enoto": ours["updates_per_sec"],
                        "d3rlpy": peer["updates_per_sec"],
                        "ratio": ratio,
                    }
                ),
                flush=True,
            )
        summary[algo] = {"median_ratio": statistics.median(ratios), "ratios": ratios}
    print(json.dumps({"summary": summary}))


if __name__ == "__main__":
    main()
