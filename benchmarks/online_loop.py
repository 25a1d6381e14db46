"""The online loop's speed against its pure update rate, in one process.

    python benchmarks/online_loop.py [--method scratch] [--env Hopper-v5] [--steps 4000] [--seeds 1]

Runs the online phase of ``--method`` (``cpu`` preset: 2 × 128 layers, N = 10, UCB over 10
candidate actions for ENOTO's learner) with evaluations off, and reads its environment steps
per second between the first log line after ``learning_starts`` and the last one (one update per
step there). Then times the same learner's update alone in the same process: one jitted call
per update on host-sampled batches, the loop's update path without acting, environment or
buffer writes. Prints both and their ratio as one JSON line.
"""

import argparse
import json
import tempfile
from pathlib import Path

from enoto import bench
from enoto.run.experiment import run_experiments
from enoto.run.methods import build_run_config


def loop_rate(method: str, env: str, steps: int, seeds: int, log_interval: int) -> tuple[float, object]:
    runs = [
        build_run_config(
            method,
            env,
            None,
            seed=s,
            preset="cpu",
            online_steps=steps,
            overrides={"online_eval_interval": 10 * steps, "log_interval": log_interval, "eval_episodes": 1},
        )
        for s in range(seeds)
    ]
    with tempfile.TemporaryDirectory() as tmp:
        outs = [Path(tmp) / f"s{s}" for s in range(seeds)]
        run_experiments(runs, outs, phases=("online",), progress=False)
        logs = [json.loads(line) for line in (outs[0] / "metrics.jsonl").read_text().splitlines()]
    start = runs[0].learning_starts + log_interval
    train = [r for r in logs if r.get("kind") == "train" and r.get("phase") == "online" and r["step"] >= start]
    return bench.steady_rate(train, "env_steps_per_sec"), runs[0]


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--method", default="scratch")
    p.add_argument("--env", default="Hopper-v5")
    p.add_argument("--steps", type=int, default=4000)
    p.add_argument("--seeds", type=int, default=1)
    p.add_argument("--log-interval", type=int, default=500)
    p.add_argument("--updates", type=int, default=1000, help="updates timed for the pure rate")
    a = p.parse_args()
    import gymnasium as gym

    env = gym.make(a.env)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    loop, run = loop_rate(a.method, a.env, a.steps, a.seeds, a.log_interval)
    pure = bench.time_updates(run.online, a.updates, obs_dim, act_dim, seeds=a.seeds)["updates_per_sec"]
    print(
        json.dumps(
            {
                "method": a.method,
                "env": a.env,
                "seeds": a.seeds,
                "loop_env_steps_per_sec": round(loop, 1),
                "pure_updates_per_sec": round(pure, 1),
                "ratio": round(loop / pure, 3),
                "utd_ratio": run.utd_ratio,
            }
        )
    )


if __name__ == "__main__":
    main()
