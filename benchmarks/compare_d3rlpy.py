"""Update throughput of enoto against d3rlpy 2.8.1 (PyTorch CPU), same workload, alternating.

    python benchmarks/compare_d3rlpy.py [--peer-python PATH] [--rounds 3] [--algos sac-n,cql-n]

Each round runs ``enoto bench`` and the d3rlpy peer (benchmarks/d3rlpy_peer.py) one after the
other, in fresh processes, at the paper's sizes (N = 10, 3 × 256 layers, batch 256, observation
17, action 6). Prints one JSON line per measurement and a summary with the median ratios.
``--peer-python`` is a Python with the ``bench`` extra (default: this one).
"""

import argparse
import json
import statistics
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent


def run_json(cmd):
    out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
    return json.loads([line for line in out.splitlines() if line.startswith("{")][-1])


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--peer-python", default=sys.executable)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--algos", default="sac-n,cql-n")
    p.add_argument("--num-critics", type=int, default=10)
    p.add_argument("--enoto-args", default="", help="extra arguments for enoto bench, e.g. '--compute-dtype bfloat16'")
    a = p.parse_args()
    steps = {"sac-n": (100, 40), "cql-n": (12, 6)}
    summary = {}
    for algo in a.algos.split(","):
        ours_steps, peer_steps = steps[algo]
        ratios = []
        for r in range(a.rounds):
            ours = run_json([sys.executable, "-m", "enoto.cli", "bench", "--algo", algo, "--num-critics", str(a.num_critics),
                             "--steps", str(ours_steps), *a.enoto_args.split()])
            peer = run_json([a.peer_python, str(HERE / "d3rlpy_peer.py"), "--algo", algo, "--num-critics",
                             str(a.num_critics), "--steps", str(peer_steps)])
            ratio = ours["updates_per_sec"] / peer["updates_per_sec"]
            ratios.append(ratio)
            print(json.dumps({"round": r, "algo": algo, "enoto": ours["updates_per_sec"], "d3rlpy": peer["updates_per_sec"],
                              "ratio": ratio}), flush=True)
        summary[algo] = {"median_ratio": statistics.median(ratios), "ratios": ratios}
    print(json.dumps({"summary": summary}))


if __name__ == "__main__":
    main()
