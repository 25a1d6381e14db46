"""The SBX side of benchmarks/compare_sbx.py: Stable-Baselines-Jax's SAC online from scratch.

    PEER_PYTHON benchmarks/sbx_peer.py --env Hopper-v5 --critics 10 --hidden 256 256 --steps 6000 \
        --window 2000:6000 [--seed 0] [--eval-interval 0] [--eval-episodes 10]
    PEER_PYTHON benchmarks/sbx_peer.py --env Hopper-v5 --critics 10 --hidden 256 256 --update-only 300

Run with a Python that has ``sbx-rl`` (PEER_PYTHON; enoto's own does not need it). The settings
are enoto's ``sac`` method at ``compare_sbx.py``'s equal settings: N critics whose minimum is
both the target and the actor's objective, float32, batch 256, Adam 3e-4 for actor, critics and
α, τ = 0.005, γ = 0.99, α from 1 with target entropy −|A|, one update per environment step after
1,000 uniform random steps (SB3's ``learning_starts``). Prints one JSON line: environment steps
per second over the window (wall time between those steps, after compilation), and with
``--eval-interval`` the deterministic evaluations (mean return of ``--eval-episodes`` episodes
reset from seeds 10,000 + 1,000 · seed + e, enoto's evaluation seeds). ``--update-only U`` times
SBX's train step alone instead: after 1,100 steps (buffer filled, compiled) and 20 more calls, U
calls of ``train(gradient_steps=1)``, one gradient step each as at one update per environment step.
"""

import argparse
import json
import time

import gymnasium as gym
import jax
import numpy as np
from sbx import SAC
from stable_baselines3.common.callbacks import BaseCallback

LEARNING_STARTS = 1000


class Clock(BaseCallback):
    """Wall time at each environment step, and evaluations every ``interval`` steps."""

    def __init__(self, env_id: str, seed: int, interval: int, episodes: int):
        super().__init__()
        self.times: dict[int, float] = {}
        self.evals: list[dict] = []
        self.env_id, self.seed, self.interval, self.episodes = env_id, seed, interval, episodes
        self.eval_seconds = 0.0

    def _on_step(self) -> bool:
        step = self.num_timesteps
        if self.interval and step % self.interval == 0:
            start = time.perf_counter()
            self.evals.append({"step": step, "return": evaluate(self.model, self.env_id, self.seed, self.episodes)})
            self.eval_seconds += time.perf_counter() - start
        self.times[step] = time.perf_counter() - self.eval_seconds  # evaluation time left out of the rate
        return True


def evaluate(model: SAC, env_id: str, seed: int, episodes: int) -> float:
    env = gym.make(env_id)
    returns = []
    for e in range(episodes):
        obs, _ = env.reset(seed=10_000 + 1_000 * seed + e)
        done, total = False, 0.0
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, _ = env.step(action)
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    return float(np.mean(returns))


def time_train(model: SAC, updates: int) -> dict:
    """Updates per second of SBX's train step alone, after its buffer is filled and it is compiled."""
    model.learn(total_timesteps=LEARNING_STARTS + 100, progress_bar=False)
    for _ in range(20):
        model.train(gradient_steps=1, batch_size=256)
    jax.block_until_ready(model.policy.actor_state.params)
    start = time.perf_counter()
    for _ in range(updates):
        model.train(gradient_steps=1, batch_size=256)
    jax.block_until_ready(model.policy.actor_state.params)
    return {"updates_per_sec": updates / (time.perf_counter() - start)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="Hopper-v5")
    p.add_argument("--critics", type=int, default=10)
    p.add_argument("--hidden", type=int, nargs="+", default=[256, 256])
    p.add_argument("--steps", type=int, default=6000)
    p.add_argument("--window", default="2000:6000")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--eval-interval", type=int, default=0)
    p.add_argument("--eval-episodes", type=int, default=10)
    p.add_argument("--update-only", type=int, default=0, help="time this many train steps alone")
    a = p.parse_args()
    lo, hi = (int(x) for x in a.window.split(":"))
    env = gym.make(a.env)
    model = SAC(
        "MlpPolicy",
        env,
        learning_rate=3e-4,
        buffer_size=1_000_000,
        learning_starts=LEARNING_STARTS,
        batch_size=256,
        tau=0.005,
        gamma=0.99,
        train_freq=1,
        gradient_steps=1,
        ent_coef="auto_1.0",
        policy_kwargs={"net_arch": list(a.hidden), "n_critics": a.critics},
        seed=a.seed,
        verbose=0,
    )
    head = {"side": "sbx", "env": a.env, "critics": a.critics, "hidden": a.hidden}
    if a.update_only:
        print(json.dumps({**head, **time_train(model, a.update_only)}))
        return
    clock = Clock(a.env, a.seed, a.eval_interval, a.eval_episodes)
    started = time.perf_counter()
    model.learn(total_timesteps=a.steps, callback=clock, progress_bar=False)
    rate = (hi - lo) / (clock.times[hi] - clock.times[lo]) if hi in clock.times and lo in clock.times else None
    print(
        json.dumps(
            {
                **head,
                "seed": a.seed,
                "steps": a.steps,
                "window": [lo, hi],
                "env_steps_per_sec": rate,
                "wall_s": round(time.perf_counter() - started, 1),
                "evaluations": clock.evals,
            }
        )
    )


if __name__ == "__main__":
    main()
