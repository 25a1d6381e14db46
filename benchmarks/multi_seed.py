"""Several seeds in one process (vmapped) against one process per seed, run one after the other.

    python benchmarks/multi_seed.py [--seeds 3] [--online-steps 2500] [--method scratch]

Both sides run the same `enoto run` (cpu preset sizes, online phase only for `scratch`/`sac`,
one evaluation episode at the end) in fresh processes; prints the wall times and the ratio
(separate processes' total / one process).
"""

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--online-steps", type=int, default=2500)
    p.add_argument("--method", default="scratch")
    a = p.parse_args()
    tmp = Path(tempfile.mkdtemp())
    common = [
        "--method",
        a.method,
        "--env",
        "Hopper-v5",
        "--preset",
        "cpu",
        "--online-steps",
        str(a.online_steps),
        "--no-progress",
        "--set",
        "eval_episodes=1",
        f"online_eval_interval={a.online_steps}",
    ]

    def enoto(*args):
        start = time.perf_counter()
        subprocess.run([sys.executable, "-m", "enoto.cli", "run", *common, *args], check=True, capture_output=True)
        return time.perf_counter() - start

    separate = sum(enoto("--seed", str(k), "--out", str(tmp / f"alone{k}")) for k in range(a.seeds))
    together = enoto("--seeds", ",".join(map(str, range(a.seeds))), "--out", str(tmp / "together"))
    shutil.rmtree(tmp)
    print(
        json.dumps(
            {
                "method": a.method,
                "seeds": a.seeds,
                "online_steps": a.online_steps,
                "separate_processes_s": separate,
                "one_process_vmapped_s": together,
                "speedup": separate / together,
            }
        )
    )


if __name__ == "__main__":
    main()
