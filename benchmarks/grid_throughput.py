"""Grid throughput: seed-updates per second for K seeds vmapped in one process, against K
separate processes running at once (process i pinned to core i mod C), against d3rlpy 2.8.1 with
one process per seed at once.

    python benchmarks/grid_throughput.py [--peer-python PATH] [--algos sac-n,cql-n,iql,lapo-n] [--seeds 1,3,5]

Every measurement is a fresh ``enoto bench`` (or ``benchmarks/d3rlpy_peer.py``) process timed
after compilation; prints one JSON line per measurement and a summary table. Sizes are the
``cpu`` preset's (2 × 128 layers) unless ``--hidden-dims`` says otherwise; batch 256 (512 for
LAPO, its method's batch). sac-n runs one jitted call per update (the online loop's path), the
others ``--fused`` updates per call (the offline loop's path).
"""

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
STEPS = {"sac-n": 150, "cql-n": 40, "iql": 600, "awac": 400, "lapo-n": 200, "calql": 40}
PEER = {"sac-n": "sac-n", "cql-n": "cql-n"}
"""Workloads the d3rlpy peer implements."""


def enoto_cmd(algo, seeds, a):
    fused = 1 if algo == "sac-n" else a.fused
    batch = 512 if algo == "lapo-n" else 256
    return [
        sys.executable,
        "-m",
        "enoto.cli",
        "bench",
        "--algo",
        algo,
        "--num-critics",
        str(a.num_critics),
        "--steps",
        str(STEPS[algo] * a.scale),
        "--fused",
        str(fused),
        "--seeds",
        str(seeds),
        "--batch-size",
        str(batch),
        "--hidden-dims",
        *a.hidden_dims.split(","),
        "--observation-dim",
        "17",
        "--action-dim",
        "6",
    ]


def peer_cmd(algo, a, threads):
    return [
        a.peer_python,
        str(HERE / "d3rlpy_peer.py"),
        "--algo",
        PEER[algo],
        "--num-critics",
        str(a.num_critics),
        "--steps",
        str(max(5, STEPS[algo] * a.scale // 4)),
        "--hidden-dims",
        *a.hidden_dims.split(","),
        "--threads",
        str(threads),
    ]


def run_at_once(cmds, cores):
    """Start every command at once; with several, process i is pinned to core i mod C (an odd K
    on 2 cores shares one core between two processes: the machine's cores cannot be split
    evenly). Returns their JSON lines."""
    procs = []
    for i, cmd in enumerate(cmds):
        pin = ["taskset", "-c", str(cores[i % len(cores)])] if len(cmds) > 1 else []
        procs.append(subprocess.Popen(pin + cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
    outs = []
    for p in procs:
        out, err = p.communicate()
        if p.returncode:
            raise SystemExit(f"{' '.join(p.args)} failed:\n{err[-2000:]}")
        outs.append(json.loads([line for line in out.splitlines() if line.startswith("{")][-1]))
    return outs


def main():
    p = argparse.ArgumentParser()
    p.add_argument(
        "--peer-python", default=None, help="a Python with d3rlpy 2.8.1 (the bench extra); omit to skip the peer"
    )
    p.add_argument("--algos", default="sac-n,cql-n,iql,lapo-n")
    p.add_argument("--seeds", default="1,3,5")
    p.add_argument("--num-critics", type=int, default=10)
    p.add_argument("--hidden-dims", default="128,128")
    p.add_argument("--fused", type=int, default=20)
    p.add_argument("--scale", type=int, default=1, help="multiply the timed steps")
    a = p.parse_args()
    cores = sorted(os.sched_getaffinity(0))
    rows = []
    for algo in a.algos.split(","):
        for k in map(int, a.seeds.split(",")):
            start = time.perf_counter()
            vmapped = run_at_once([enoto_cmd(algo, k, a)], cores)[0]["seed_updates_per_sec"]
            separate = sum(r["seed_updates_per_sec"] for r in run_at_once([enoto_cmd(algo, 1, a)] * k, cores))
            row = {
                "algo": algo,
                "seeds": k,
                "vmapped_seed_updates_per_sec": vmapped,
                "separate_processes_seed_updates_per_sec": separate,
            }
            if a.peer_python and algo in PEER:
                threads = max(1, len(cores) // k)
                row["d3rlpy_processes_seed_updates_per_sec"] = sum(
                    r["updates_per_sec"] for r in run_at_once([peer_cmd(algo, a, threads)] * k, cores)
                )
            row["seconds"] = time.perf_counter() - start
            rows.append(row)
            print(json.dumps(row), flush=True)
    print("\n| learner | K | vmapped, one process | K processes | d3rlpy, K processes | vmapped / K processes |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        peer = r.get("d3rlpy_processes_seed_updates_per_sec")
        print(
            f"| {r['algo']} | {r['seeds']} | {r['vmapped_seed_updates_per_sec']:.1f} | "
            f"{r['separate_processes_seed_updates_per_sec']:.1f} | {'—' if peer is None else f'{peer:.1f}'} | "
            f"{r['vmapped_seed_updates_per_sec'] / r['separate_processes_seed_updates_per_sec']:.2f} |"
        )


if __name__ == "__main__":
    main()
