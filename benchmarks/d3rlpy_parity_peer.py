"""The peer side of ``benchmarks/parity_d3rlpy.py``: d3rlpy 2.8.1 trained at enoto's settings.

    PEER_PYTHON benchmarks/d3rlpy_parity_peer.py cql --dataset FILE --env Hopper-v5 --num-critics 10 \
        --steps 5000 --seed 0 [--conservative-weight 0.5] [--eval-interval 1000]
    PEER_PYTHON benchmarks/d3rlpy_parity_peer.py sac --env Hopper-v5 --steps 20000 --seed 0
    PEER_PYTHON benchmarks/d3rlpy_parity_peer.py iql|awac|calql --dataset FILE --steps 5000 --online-steps 5000

The baselines (iql, awac, calql) train offline for ``--steps``, then online for
``--online-steps`` environment steps (updates from step ``--learning-starts``, no random steps):
IQL and AWAC with the dataset pre-loaded into the online buffer, Cal-QL with batches half
offline and half online (``MixedReplayBuffer``, online episodes written when they end).

``--progress-file FILE`` (cql only) appends each evaluation to FILE as it is made and saves the
learner beside it (``FILE.d3``), so that the same command rerun after an interruption continues
from the last evaluation (d3rlpy reseeded with seed + step there, so that the resumed run does not
repeat its first batches; an uninterrupted run is not reseeded).

Prints one JSON line: the settings, the versions, and every evaluation (step, mean return over
``--eval-episodes`` deterministic episodes whose reset seeds are ``--eval-seed + e``, the same
seeds enoto uses). Run it with a Python that has the ``bench`` extra (torch, d3rlpy 2.8.1,
which pins gymnasium 1.0.0) plus ``gymnasium[mujoco]`` and h5py.
"""

import argparse
import json
from pathlib import Path

import numpy as np


def evaluate(algo, env_id: str, episodes: int, first_seed: int) -> float:
    return float(np.mean(episode_returns(algo, env_id, episodes, first_seed)))


def episode_returns(algo, env_id: str, episodes: int, first_seed: int) -> list[float]:
    """The returns of ``episodes`` deterministic episodes, episode e reset with ``first_seed + e``."""
    import gymnasium as gym

    env = gym.make(env_id)
    returns = []
    for e in range(episodes):
        obs, _ = env.reset(seed=first_seed + e)
        done, total = False, 0.0
        while not done:
            action = algo.predict(np.asarray(obs, np.float32)[None])[0]
            obs, reward, terminated, truncated, _ = env.step(action)
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    env.close()
    return returns


def load_d4rl(path: str):
    """A D4RL-layout file as d3rlpy's MDPDataset: episodes end at terminals and timeouts, and
    d3rlpy drops the last step of a timed-out episode (D4RL's ``qlearning_dataset`` does too)."""
    import d3rlpy
    import h5py

    with h5py.File(path, "r") as f:
        arrays = {k: np.asarray(f[k]) for k in ("observations", "actions", "rewards", "terminals", "timeouts")}
    timeouts = arrays["timeouts"].reshape(-1).astype(bool)
    timeouts[-1] = timeouts[-1] or not bool(arrays["terminals"].reshape(-1)[-1])  # the file's last episode ends
    return d3rlpy.dataset.MDPDataset(
        observations=arrays["observations"].astype(np.float32),
        actions=arrays["actions"].astype(np.float32),
        rewards=arrays["rewards"].reshape(-1, 1).astype(np.float32),
        terminals=arrays["terminals"].reshape(-1).astype(np.float32),
        timeouts=timeouts,
        action_space=d3rlpy.constants.ActionSpace.CONTINUOUS,
    )


def baseline(a, d3rlpy, encoder):
    """IQL, AWAC or Cal-QL at enoto's settings (docs/algorithms.md says where d3rlpy differs)."""
    from d3rlpy.optimizers import AdamFactory

    shared = dict(
        batch_size=a.batch_size,
        n_critics=a.num_critics,
        actor_encoder_factory=encoder,
        critic_encoder_factory=encoder,
        actor_learning_rate=a.actor_lr,
        critic_learning_rate=a.critic_lr,
        gamma=0.99,
        tau=0.005,
    )
    if a.normalize_observations:  # (s − mean) / (std + 10⁻³) of the dataset, as enoto's normalize_observations
        shared["observation_scaler"] = d3rlpy.preprocessing.StandardObservationScaler()
    if a.algo == "iql":
        scaler = d3rlpy.preprocessing.ReturnBasedRewardScaler(multiplier=1000.0) if a.iql_return_scale else None
        cfg = d3rlpy.algos.IQLConfig(
            value_encoder_factory=encoder,
            expectile=a.expectile,
            weight_temp=a.weight_temp,
            max_weight=100.0,
            reward_scaler=scaler,
            **shared,
        )
    elif a.algo == "awac":
        # d3rlpy's actor loss is the batch size times enoto's (a sum of B · softmax weights), so the
        # same relative L2 needs the weight decay times B.
        cfg = d3rlpy.algos.AWACConfig(
            lam=a.awac_lambda,
            n_action_samples=1,
            actor_optim_factory=AdamFactory(weight_decay=a.weight_decay * a.batch_size),
            **shared,
        )
    else:
        # alpha_learning_rate 0, initial_alpha 1: Cal-QL's fixed penalty weight (its MuJoCo setting).
        cfg = d3rlpy.algos.CalQLConfig(
            conservative_weight=a.conservative_weight,
            n_action_samples=a.num_samples,
            alpha_learning_rate=0.0,
            initial_alpha=1.0,
            max_q_backup=bool(a.max_q_backup),
            soft_q_backup=False,
            temp_learning_rate=a.temperature_lr,
            initial_temperature=1.0,
            **shared,
        )
    return cfg.create(device="cpu:0")


def e2o_awac(algo, dataset) -> None:
    """d3rlpy 2.8.1's AWAC made E2O's d3rlpy 1.x fork's (docs/algorithms.md, "AWAC"): its policy
    read as the tanh-squashed Gaussian around the actor's raw mean (the fork's
    ``create_squashed_normal_policy``; 2.8.1's ``SquashedGaussianDistribution.log_prob`` clamps at
    1 − 10⁻⁶ and takes the atanh as the fork's ``squash_action`` does) for the actor's log π, V's
    samples and exploration, and the dummy temperature set to 10⁻²⁰ (the fork's
    ``initial_temperature``; 2.8.1's is exp(0) = 1)."""
    import math

    import torch
    from d3rlpy.algos.qlearning.torch import awac_impl
    from d3rlpy.models.torch import build_squashed_gaussian_distribution

    awac_impl.build_gaussian_distribution = build_squashed_gaussian_distribution
    algo.build_with_dataset(dataset)
    with torch.no_grad():
        next(algo.impl.modules.log_temp.parameters()).fill_(math.log(1e-20))


def main():
    p = argparse.ArgumentParser()
    p.add_argument("algo", choices=["cql", "sac", "iql", "awac", "calql"])
    p.add_argument("--dataset")
    p.add_argument("--env", default="Hopper-v5")
    p.add_argument("--num-critics", type=int, default=2)
    p.add_argument("--hidden-dims", default="128,128")
    p.add_argument("--actor-lr", type=float, default=1e-4)
    p.add_argument("--critic-lr", type=float, default=3e-4)
    p.add_argument("--temperature-lr", type=float, default=1e-4)
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--conservative-weight", type=float, default=5.0, help="d3rlpy's, which sums over members")
    p.add_argument("--num-samples", type=int, default=10)
    p.add_argument("--steps", type=int, default=5000)
    p.add_argument("--online-steps", type=int, default=0)
    p.add_argument("--online-eval-interval", type=int, default=1000)
    p.add_argument("--learning-starts", type=int, default=1000)
    p.add_argument("--awac-lambda", type=float, default=2.0)
    p.add_argument(
        "--awac-form",
        choices=["d3rlpy2", "e2o"],
        default="d3rlpy2",
        help="awac: d3rlpy 2.8.1's own, or with E2O's d3rlpy 1.x fork's policy and temperature",
    )
    p.add_argument("--weight-decay", type=float, default=0.0, help="the actor's coupled L2 (AWAC)")
    p.add_argument("--buffer-capacity", type=int, default=200_000)
    p.add_argument("--max-q-backup", type=int, default=1, help="calql: the max backup (1) or the deterministic one (0)")
    p.add_argument("--normalize-observations", type=int, default=0, help="iql, awac, calql: the dataset's z-scoring")
    p.add_argument("--expectile", type=float, default=0.7, help="iql: τ")
    p.add_argument("--weight-temp", type=float, default=3.0, help="iql: β")
    p.add_argument(
        "--iql-return-scale", type=int, default=1, help="iql: rewards × 1000 / the return range (1) or as they are (0)"
    )
    p.add_argument(
        "--online-mix",
        type=float,
        default=0.0,
        help="iql, awac: online batches draw this share from the dataset, the rest from an online FIFO "
        "that starts empty (0: one FIFO holding the dataset)",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--eval-interval", type=int, default=1000)
    p.add_argument("--eval-episodes", type=int, default=10)
    p.add_argument("--eval-seed", type=int, default=10_000)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--progress-file", help="cql: evaluations appended as they happen; a rerun resumes")
    a = p.parse_args()

    import d3rlpy
    import gymnasium
    import mujoco
    import torch
    from d3rlpy.logging import NoopAdapterFactory
    from d3rlpy.models.encoders import VectorEncoderFactory

    torch.set_num_threads(a.threads)
    d3rlpy.seed(a.seed)
    encoder = VectorEncoderFactory([int(x) for x in a.hidden_dims.split(",")])
    common = dict(
        batch_size=a.batch_size,
        n_critics=a.num_critics,
        actor_encoder_factory=encoder,
        critic_encoder_factory=encoder,
        actor_learning_rate=a.actor_lr,
        critic_learning_rate=a.critic_lr,
        temp_learning_rate=a.temperature_lr,
        gamma=0.99,
        tau=0.005,
        initial_temperature=1.0,
    )
    evaluations, done = [], 0
    progress = None if a.progress_file is None else Path(a.progress_file)
    if progress is not None and progress.exists() and Path(f"{progress}.d3").exists():
        evaluations = [json.loads(line) for line in progress.read_text().splitlines() if line.strip()]
        done = evaluations[-1]["step"] if evaluations else 0
        d3rlpy.seed(a.seed + done)

    def callback(algo, epoch, total_step):
        step = done + total_step
        if step % a.eval_interval == 0 or step == a.steps:
            evaluations.append({"step": step, "return": evaluate(algo, a.env, a.eval_episodes, a.eval_seed)})
            if progress is not None:
                algo.save(f"{progress}.d3.partial")
                Path(f"{progress}.d3.partial").replace(f"{progress}.d3")
                with open(progress, "a") as f:
                    f.write(json.dumps(evaluations[-1]) + "\n")

    if a.algo == "cql":
        # alpha_learning_rate 0 and initial_alpha 1: the fixed Lagrange multiplier of the reference code.
        cfg = d3rlpy.algos.CQLConfig(
            conservative_weight=a.conservative_weight,
            n_action_samples=a.num_samples,
            alpha_learning_rate=0.0,
            initial_alpha=1.0,
            soft_q_backup=False,
            **common,
        )
        algo = d3rlpy.load_learnable(f"{progress}.d3", device="cpu:0") if done else cfg.create(device="cpu:0")
        if a.steps > done:
            algo.fit(
                load_d4rl(a.dataset),
                n_steps=a.steps - done,
                n_steps_per_epoch=min(1000, a.steps - done),
                save_interval=10**9,
                logger_adapter=NoopAdapterFactory(),
                show_progress=False,
                callback=callback,
            )
    elif a.algo in ("iql", "awac", "calql"):
        algo = baseline(a, d3rlpy, encoder)
        dataset = load_d4rl(a.dataset)
        if a.algo == "awac" and a.awac_form == "e2o":
            e2o_awac(algo, dataset)
        algo.fit(
            dataset,
            n_steps=a.steps,
            n_steps_per_epoch=min(1000, a.steps),
            save_interval=10**9,
            logger_adapter=NoopAdapterFactory(),
            show_progress=False,
            callback=callback,
        )
        if a.online_steps:
            env = gymnasium.make(a.env)
            env.reset(seed=a.seed)
            offset = a.steps

            def online_callback(algo, epoch, total_step):
                if total_step % a.online_eval_interval == 0 or total_step == a.online_steps:
                    evaluations.append(
                        {
                            "step": offset + total_step,
                            "phase": "online",
                            "return": evaluate(algo, a.env, a.eval_episodes, a.eval_seed),
                        }
                    )

            if a.algo == "calql" or a.online_mix > 0:
                online = d3rlpy.dataset.create_fifo_replay_buffer(
                    limit=a.buffer_capacity, env=env, write_at_termination=a.algo == "calql"
                )
                buffer = d3rlpy.dataset.MixedReplayBuffer(
                    online, dataset, secondary_mix_ratio=0.5 if a.algo == "calql" else a.online_mix
                )
            else:
                buffer = d3rlpy.dataset.create_fifo_replay_buffer(limit=2_000_000, episodes=dataset.episodes, env=env)
            algo.fit_online(
                env,
                buffer=buffer,
                n_steps=a.online_steps,
                n_steps_per_epoch=min(1000, a.online_steps),
                update_interval=1,
                update_start_step=a.learning_starts,
                random_steps=0,
                save_interval=10**9,
                logger_adapter=NoopAdapterFactory(),
                show_progress=False,
                callback=online_callback,
            )
    else:
        algo = d3rlpy.algos.SACConfig(**common).create(device="cpu:0")
        env = gymnasium.make(a.env)
        env.reset(seed=a.seed)
        env.action_space.seed(a.seed)
        buffer = d3rlpy.dataset.create_fifo_replay_buffer(limit=a.buffer_capacity, env=env)
        algo.fit_online(
            env,
            buffer=buffer,
            n_steps=a.steps,
            n_steps_per_epoch=min(1000, a.steps),
            update_interval=1,
            update_start_step=a.learning_starts,
            random_steps=a.learning_starts,
            save_interval=10**9,
            logger_adapter=NoopAdapterFactory(),
            show_progress=False,
            callback=callback,
        )
    print(
        json.dumps(
            {
                "peer": f"d3rlpy {d3rlpy.__version__}",
                "torch": torch.__version__,
                "gymnasium": gymnasium.__version__,
                "mujoco": mujoco.__version__,
                "settings": vars(a),
                "evaluations": evaluations,
            }
        ),
        flush=True,
    )


if __name__ == "__main__":
    main()
