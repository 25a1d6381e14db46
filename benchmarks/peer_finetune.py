"""A control for the offline → online switch: d3rlpy 2.8.1 (PyTorch) fine-tunes the very weights
that enoto fine-tunes, at equal settings, so that a drop in score after the switch can be laid
at enoto's code or at the agent (SAC-N with the MinQ target, started from a CQL-N agent).

Two halves, two Pythons (the peer venv has no jax; enoto's has no torch):

    # 1. enoto's venv: the checkpoint's arrays, its online settings and reference outputs
    .venv/bin/python benchmarks/peer_finetune.py export CKPT --out W.npz \
        [--method cqln-sacn] [--preset cpu] [--env Hopper-v5] [--set online.critic_lr=3e-4 ...] [--dataset D]
    # 2. the peer venv (torch, d3rlpy 2.8.1, gymnasium[mujoco], h5py): the transplant check alone ...
    ~/peer-venv/bin/python benchmarks/peer_finetune.py check W.npz
    # ... or the check, then online fine-tuning
    ~/peer-venv/bin/python benchmarks/peer_finetune.py finetune W.npz --out peer.jsonl --seed 0 \
        [--steps 20000] [--eval-interval 1000] [--eval-episodes 10] [--eval-seed 10000+1000·seed] \
        [--adam fresh|restore] [--threads 1]

``export`` (W.npz, W.json beside it): every kernel and bias of the actor, the critics and the
target critics, log α (enoto's ``Temperature`` stores ``params/log_alpha``, a float32 scalar),
the three Adam states, the sizes, and the online learner's settings as ``enoto finetune CKPT
--method M --preset P`` resolves them (learning rates, batch size, γ, τ, learning_starts, buffer
capacity, ...): the finetune side reads them from W.json, nothing is hard-coded. It refuses an
online learner that d3rlpy's SAC cannot reproduce (another target rule or backup, CQL's penalty,
SUNRISE, UCB, normalised observations, ...). For the check it also writes enoto's outputs,
computed in float32 whatever the checkpoint's ``compute_dtype``: on 256 observations (the
dataset's if ``--dataset``, else standard normal) the deterministic action tanh μ(s), μ, log σ
and every member's Q(s, a) and Q̄(s, a) (dataset or uniform actions); and one episode of the
environment from the first evaluation seed (reset observations of all evaluation seeds, the
observations and rewards under enoto's float32 policy), since the two venvs run different
gymnasium versions (d3rlpy 2.8.1 pins gymnasium 1.0.0).

``check``: the weights copied into d3rlpy's modules (PyTorch's Linear weight is (out, in), the
transpose of flax's kernel (in, out); the actor's output layer is split into the ``_mu`` and
``_logstd`` heads; critic member i is ``q_funcs[i]``: encoder layers + ``_fc``; the targets go
into ``targ_q_funcs``, log α into ``log_temp``), then ``algo.predict`` must equal enoto's
tanh μ to 1e-5, each member's Q and Q̄ enoto's to 1e-5 relative (+1e-4), and the environment
must replay enoto's episode. Prints the largest differences (JSON); exits 1 if one fails.

``finetune``: the check (its numbers are the first JSONL line of ``--out``), then
``fit_online`` from the copied agent: one JSONL line per evaluation (step, return, its std,
normalised score with enoto's D4RL reference min/max, env steps/s of the update phase so far),
step 0 (the copied agent, as ``enoto finetune`` scores its start) included.

Equal on both sides: the pre-trained actor, critics, target critics and α; N critics, hidden
sizes, ReLU MLPs, log σ clipped to [−20, 2], tanh-Gaussian π with the same log-density; target
y = r + γ(1 − d)(min over all N target critics at a' ~ π(·|s') − α log π(a'|s')) (d3rlpy:
sac_impl.py:116-128, ``reduction="min"`` → ensemble_q_function.py:20-21 over every member,
:144-145); critic loss Σ_i mean_batch (Q_i − y)² (ensemble_q_function.py:96-108,
mean_q_function.py:133-136; enoto's ``td_loss``); actor loss mean(α log π − min_i Q_i) against
the critics after their step (sac_impl.py:96-101, ddpg_impl.py:140-147); α loss
α·mean(−log π − H̄), H̄ = −|A| (sac_impl.py:106-114, enoto's default ``target_entropy=None``);
Adam β = (0.9, 0.999), ε = 1e-8, no clipping, no weight decay (optimizers.py:124, 228-243), at
W.json's learning rates (the cpu preset: actor 1e-4, critics 3e-4, α 1e-4); batch 256, γ 0.99,
τ 0.005 (soft update after the actor, ddpg_impl.py:146); an empty FIFO replay of the run's
capacity, uniform sampling with replacement (replay_buffer.py:471-479); no random steps, one
update per environment step from step learning_starts + 1 when more than a batch is stored
(qlearning/base.py:726-727; enoto: ``step > learning_starts``); collection by a ~ π(·|s) (qlearning/base.py:693,
sac_impl.py:130-132); evaluation on a separate env, deterministic tanh μ, reset seeds
eval_seed + e (enoto's 10,000 + 1,000·seed); the training env reset with ``--seed`` first,
unseeded after (``fit_online`` resets it unseeded, qlearning/base.py:681, so a wrapper passes the seed to
that first reset, as enoto's ``env.reset(seed=run.seed)``).

Differences that remain (d3rlpy 2.8.1 file:line):
- Precision: d3rlpy computes in float32; enoto's ``cpu``/``paper`` presets in bfloat16. Run enoto
  with ``--set compute_dtype=float32`` to remove it.
- Optimisers: ``--adam fresh`` (default) starts new Adam states (d3rlpy builds its own); enoto's
  switch keeps the pre-trained ones by default (``switch_optimizers="restore"``): run enoto with
  ``--set switch_optimizers=reset``, or the peer with ``--adam restore``, which loads enoto's Adam
  moments and step counts into torch's Adam (same update rule) -- either removes it.
- Order within an update: d3rlpy steps the critics with α before this update's α step, then α on
  the actor's own sample, then the actor with the new α (ddpg_impl.py:144-146,
  sac_impl.py:87-90); enoto (``temperature_order="first"``) steps α first on a fresh sample and
  uses the new α in both the critic target and the actor loss. One lr-1e-4 step of log α apart.
- Replay at episode ends: ``fit_online`` stores only (s, a, r) per step (qlearning/base.py:711) and a
  transition's s' is the next stored observation (transition_pickers.py:53-61), so (i) each step's
  transition becomes sampleable one step later, when s' arrives (writers.py:364-372); (ii) at a
  termination the last transition is written with d = 1 and a zero s' (writers.py:390-395,
  transition_pickers.py:54-56; y does not depend on s' there: same target); (iii) at a time-limit
  truncation the last transition is never written (``clip_episode(False)``,
  writers.py:237-238, 380-395): enoto stores it with its true s' and d = 0 and bootstraps from it.
  Hopper-v5 truncates only at 1,000 steps.
- Random streams: torch/numpy (d3rlpy.seed) against JAX keys and enoto's replay generator: the
  same seed gives other samples, so compare seeds' spread, not single curves.
- gymnasium 1.0.0 (d3rlpy's pin) against enoto's venv's version: the check replays one enoto
  episode to show the dynamics and the seeded resets agree.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from pathlib import Path

import numpy as np

FORMAT = "enoto-peer-export-v1"
CHECK_SIZE = 256
ACTION_TOL, Q_RTOL, Q_ATOL = 1e-5, 1e-5, 1e-4

# d3rlpy's SAC, fine-tuned: the online learner's settings it reproduces (field -> allowed value).
SAC_EQUAL = {
    "learner": "sacn",
    "target_rule": "min",
    "backup": "soft",
    "conservative_weight": 0.0,
    "actor_q_reduction": "min",
    "sunrise_weighting": "none",
    "exploration": "none",
    "bootstrap_masks": False,
    "normalize_observations": False,
    "temperature_loss_form": "alpha",
    "actor_q_params": "updated",
    "critic_hidden_layers": None,
}
LOOP_EQUAL = {"utd_ratio": 1, "random_steps": 0, "online_buffer": "empty", "offline_ratio": 0.0}


# ----------------------------------------------------------------------------------------------
# export: enoto's venv


def _flatten(tree, prefix: str) -> dict[str, np.ndarray]:
    import jax

    out = {}
    for path, leaf in jax.tree_util.tree_flatten_with_path(tree)[0]:
        keys = [str(getattr(k, "key", getattr(k, "name", getattr(k, "idx", k)))) for k in path]
        out["/".join([prefix, *keys])] = np.asarray(leaf, np.float32 if np.asarray(leaf).dtype.kind == "f" else None)
    return out


def export(a) -> None:
    import dataclasses

    import gymnasium as gym
    import jax
    import jax.numpy as jnp
    import mujoco

    import enoto
    from enoto import envs
    from enoto.agents import sacn
    from enoto.run import checkpoints, methods

    ckpt = Path(a.checkpoint)
    state, config, meta = checkpoints.load(ckpt)
    known = checkpoints.origin(ckpt)
    method = a.method or known.get("method")
    if method is None:
        sys.exit(f"{ckpt}: no run folder's config.json says which method trained it; give --method")
    env_id = a.env or known.get("env_id")
    if env_id is None:
        sys.exit(f"{ckpt}: no environment known; give --env")
    preset = a.preset or known.get("preset", "cpu")
    overrides = methods.parse_overrides(a.set or [])
    # the RunConfig of `enoto finetune CKPT --method M --preset P --set ...` (cli.finetune)
    run, _ = methods.resolve(
        method,
        env_id,
        None,
        seed=a.seed,
        preset=preset,
        offline_steps=0,
        online_steps=None,
        overrides=overrides,
        checkpoint=methods.checkpoint_settings(known, method),
    )
    online = run.online
    online_d = {"learner": meta.get("learner", "sacn"), **dataclasses.asdict(online)}
    unlike = {k: online_d.get(k) for k, v in SAC_EQUAL.items() if online_d.get(k) != v}
    unlike.update({k: getattr(run, k) for k, v in LOOP_EQUAL.items() if getattr(run, k) != v})
    act_dim, obs_dim = int(meta["action_dim"]), int(meta["observation_dim"])
    if online.target_entropy is not None and online.target_entropy != -act_dim:
        unlike["target_entropy"] = online.target_entropy  # d3rlpy's is −|A| (sac_impl.py:110)
    if state.observation_stats is not None:
        unlike["observation_stats"] = "the checkpoint's networks read normalised observations"
    if unlike:
        sys.exit(
            f"method '{method}': the online learner differs from d3rlpy's SAC in {unlike}; "
            f"use a SAC-N/MinQ method (cqln-sacn) or --set those fields"
        )

    arrays: dict[str, np.ndarray] = {}
    arrays.update(_flatten(state.actor.params, "actor"))
    arrays.update(_flatten(state.critic.params, "critic"))
    arrays.update(_flatten(state.target_critic_params, "target"))
    arrays.update(_flatten(state.temperature.params, "temperature"))
    for name in ("actor", "critic", "temperature"):
        adam = getattr(state, name).opt_state[0]  # optax.adam: (ScaleByAdamState, EmptyState)
        arrays[f"adam/{name}/count"] = np.asarray(adam.count, np.int64)
        arrays.update(_flatten(adam.mu, f"adam/{name}/mu"))
        arrays.update(_flatten(adam.nu, f"adam/{name}/nu"))

    # enoto's reference outputs, in float32
    f32 = dataclasses.replace(online, compute_dtype="float32")
    actor, critic, _ = sacn.networks(f32, act_dim)
    rng = np.random.default_rng(a.seed)
    if a.dataset:
        from enoto import data

        ds = data.load(a.dataset)
        idx = rng.choice(len(ds.observations), size=CHECK_SIZE, replace=False)
        obs, act = np.asarray(ds.observations, np.float32)[idx], np.asarray(ds.actions, np.float32)[idx]
    else:
        obs = rng.standard_normal((CHECK_SIZE, obs_dim)).astype(np.float32)
        act = rng.uniform(-1.0, 1.0, (CHECK_SIZE, act_dim)).astype(np.float32)
    with jax.default_matmul_precision("highest"):
        policy = jax.jit(lambda p, o: actor.apply(p, o))
        q_fn = jax.jit(lambda p, o, u: critic.apply(p, o, u))
        mean, log_std = policy(state.actor.params, jnp.asarray(obs))
        arrays.update(
            {
                "check/observations": obs,
                "check/actions": act,
                "check/eval_actions": np.asarray(jnp.tanh(mean)),
                "check/mean": np.asarray(mean),
                "check/log_std": np.asarray(log_std),
                "check/q": np.asarray(q_fn(state.critic.params, obs, act)),  # (N, B)
                "check/target_q": np.asarray(q_fn(state.target_critic_params, obs, act)),
            }
        )
        # one episode from the first evaluation seed under enoto's float32 policy, and every reset
        env = envs.make_env(env_id)
        resets = [env.reset(seed=run.eval_seed + e)[0] for e in range(run.eval_episodes)]
        o, _ = env.reset(seed=run.eval_seed)
        traj_obs, traj_act, traj_rew = [o], [], []
        for _ in range(a.check_steps):
            u = np.asarray(jnp.tanh(policy(state.actor.params, jnp.asarray(o, jnp.float32)[None])[0]))[0]
            o, r, terminated, truncated, _ = env.step(u)
            traj_obs.append(o), traj_act.append(u), traj_rew.append(r)
            if terminated or truncated:
                break
        env.close()
    arrays.update(
        {
            "env/resets": np.asarray(resets, np.float64),
            "env/observations": np.asarray(traj_obs, np.float64),
            "env/actions": np.asarray(traj_act, np.float32),
            "env/rewards": np.asarray(traj_rew, np.float64),
        }
    )

    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    np.savez(out, **arrays)
    ref = envs.reference_scores(env_id)
    hidden = [int(x) for x in online.hidden_dims]
    info = {
        "format": FORMAT,
        "checkpoint": str(ckpt),
        "checkpoint_sha256": hashlib.sha256(ckpt.read_bytes()).hexdigest(),
        "checkpoint_step": int(state.step),
        "method": method,
        "preset": preset,
        "env_id": env_id,
        "observation_dim": obs_dim,
        "action_dim": act_dim,
        "num_critics": int(online.num_critics),
        "hidden_dims": hidden,
        "critic_hidden_dims": [int(x) for x in sacn.critic_hidden_dims(online)],
        "temperature": float(np.exp(arrays["temperature/params/log_alpha"])),
        "online": {
            k: online_d[k]
            for k in (
                "actor_lr",
                "critic_lr",
                "temperature_lr",
                "batch_size",
                "discount",
                "tau",
                "temperature_order",
                "compute_dtype",
                "target_rule",
                "backup",
            )
        }
        | {"target_entropy": -float(act_dim) if online.target_entropy is None else online.target_entropy},
        "loop": {
            k: getattr(run, k)
            for k in (
                "learning_starts",
                "random_steps",
                "buffer_capacity",
                "utd_ratio",
                "online_steps",
                "online_eval_interval",
                "eval_episodes",
                "eval_seed_stride",
                "switch_optimizers",
            )
        },
        "check_eval_seed": run.eval_seed,
        "check_seed": a.seed,
        "check_dataset": a.dataset,
        "reference": None if ref is None else {"min": ref[0], "max": ref[1], "name": ref[2]},
        "versions": {
            "enoto": enoto.__version__,
            "jax": jax.__version__,
            "gymnasium": gym.__version__,
            "mujoco": mujoco.__version__,
        },
    }
    out.with_suffix(".json").write_text(json.dumps(info, indent=1) + "\n")
    print(
        json.dumps(
            {
                "wrote": [str(out), str(out.with_suffix(".json"))],
                "arrays": len(arrays),
                "env_check_steps": len(traj_act),
                "method": method,
                "online": info["online"],
                "loop": info["loop"],
            }
        )
    )


# ----------------------------------------------------------------------------------------------
# check / finetune: the peer venv


def _read(path: str) -> tuple[dict[str, np.ndarray], dict]:
    info = json.loads(Path(path).with_suffix(".json").read_text())
    if info.get("format") != FORMAT:
        sys.exit(f"{path}: not written by `peer_finetune.py export`")
    with np.load(path) as f:
        return {k: f[k] for k in f.files}, info


def _sources(w: dict, info: dict, algo, tree: str, kind: str = "params") -> list[tuple]:
    """(torch parameter, the array it takes) for tree "actor", "critic", "target" or "temperature"
    (kind "params"), or their Adam moments (kind "adam/actor/mu", ...)."""
    from torch import nn

    mods, act = algo.impl._modules, info["action_dim"]
    pre = kind if kind != "params" else tree
    linears = lambda seq: [m for m in seq if isinstance(m, nn.Linear)]  # noqa: E731
    pairs = []
    if tree == "actor":
        layers = [f"{pre}/params/MLP_0/Dense_{j}" for j in range(len(info["hidden_dims"]) + 1)]
        for lin, name in zip(linears(mods.policy._encoder._layers), layers[:-1]):
            pairs += [(lin.weight, w[f"{name}/kernel"].T), (lin.bias, w[f"{name}/bias"])]
        k, b = w[f"{layers[-1]}/kernel"], w[f"{layers[-1]}/bias"]  # (hidden, 2A): [mean | log σ]
        pairs += [
            (mods.policy._mu.weight, k[:, :act].T),
            (mods.policy._mu.bias, b[:act]),
            (mods.policy._logstd.weight, k[:, act:].T),
            (mods.policy._logstd.bias, b[act:]),
        ]
    elif tree in ("critic", "target"):
        q_funcs = mods.q_funcs if tree == "critic" else mods.targ_q_funcs
        layers = [f"{pre}/params/EnsembleDense_{j}" for j in range(len(info["critic_hidden_dims"]) + 1)]
        for i, q in enumerate(q_funcs):
            for lin, name in zip(linears(q._encoder._layers) + [q._fc], layers):
                pairs += [(lin.weight, w[f"{name}/kernel"][i].T), (lin.bias, w[f"{name}/bias"][i])]
    else:
        from d3rlpy.models.torch import get_parameter

        pairs.append((get_parameter(mods.log_temp), w[f"{pre}/params/log_alpha"].reshape(1, 1)))
    return pairs


def transplant(algo, w: dict, info: dict, adam: str) -> None:
    import torch

    with torch.no_grad():
        for tree in ("actor", "critic", "target", "temperature"):
            for param, value in _sources(w, info, algo, tree):
                assert tuple(param.shape) == value.shape, (tree, tuple(param.shape), value.shape)
                param.copy_(torch.from_numpy(np.ascontiguousarray(value, np.float32)))
    if adam == "restore":  # enoto's switch_optimizers="restore": its Adam moments and step counts
        mods = algo.impl._modules
        for tree, opt in (("actor", mods.actor_optim), ("critic", mods.critic_optim), ("temperature", mods.temp_optim)):
            count = float(w[f"adam/{tree}/count"])
            mu = _sources(w, info, algo, tree, f"adam/{tree}/mu")
            nu = _sources(w, info, algo, tree, f"adam/{tree}/nu")
            for (param, m), (_, v) in zip(mu, nu):
                opt.optim.state[param] = {
                    "step": torch.tensor(count, dtype=torch.float32),
                    "exp_avg": torch.tensor(np.ascontiguousarray(m, np.float32)),
                    "exp_avg_sq": torch.tensor(np.ascontiguousarray(v, np.float32)),
                }


def build(info: dict, env, seed: int, adam: str, w: dict):
    import d3rlpy
    from d3rlpy.models.encoders import VectorEncoderFactory

    if info["hidden_dims"] != info["critic_hidden_dims"]:
        sys.exit("d3rlpy's SAC builds actor and critic encoders alike here; the export's hidden sizes differ")
    d3rlpy.seed(seed)
    o = info["online"]
    encoder = VectorEncoderFactory(info["hidden_dims"])
    cfg = d3rlpy.algos.SACConfig(
        batch_size=o["batch_size"],
        gamma=o["discount"],
        tau=o["tau"],
        n_critics=info["num_critics"],
        actor_encoder_factory=encoder,
        critic_encoder_factory=encoder,
        actor_learning_rate=o["actor_lr"],
        critic_learning_rate=o["critic_lr"],
        temp_learning_rate=o["temperature_lr"],
        initial_temperature=info["temperature"],
    )
    algo = cfg.create(device="cpu:0")
    algo.build_with_env(env)
    transplant(algo, w, info, adam)
    return algo


def check(algo, w: dict, info: dict) -> dict:
    """Max differences between d3rlpy's copy and enoto's float32 outputs (and the environments)."""
    import gymnasium as gym
    import torch

    obs, act = w["check/observations"], w["check/actions"]
    mods = algo.impl._modules
    with torch.no_grad():
        o, u = torch.from_numpy(obs), torch.from_numpy(act)
        out = mods.policy(o)
        q = np.stack([qf(o, u).q_value[:, 0].numpy() for qf in mods.q_funcs])
        tq = np.stack([qf(o, u).q_value[:, 0].numpy() for qf in mods.targ_q_funcs])
    pred = algo.predict(obs)
    res = {
        "action": float(np.abs(pred - w["check/eval_actions"]).max()),
        "mean": float(np.abs(out.mu.numpy() - w["check/mean"]).max()),
        "log_std": float(np.abs(out.logstd.numpy() - w["check/log_std"]).max()),
        "q": float(np.abs(q - w["check/q"]).max()),
        "target_q": float(np.abs(tq - w["check/target_q"]).max()),
        "q_members": [float(x) for x in np.abs(q - w["check/q"]).max(axis=1)],
        "q_scale": float(np.abs(w["check/q"]).max()),
    }  # float32's spacing there: ~6e-5
    env = gym.make(info["env_id"])
    resets = np.asarray([env.reset(seed=info["check_eval_seed"] + e)[0] for e in range(len(w["env/resets"]))])
    ob, _ = env.reset(seed=info["check_eval_seed"])
    traj, rews = [ob], []
    for u in w["env/actions"]:
        ob, r, *_ = env.step(u)
        traj.append(ob), rews.append(r)
    env.close()
    traj = np.asarray(traj)
    res.update(
        {
            "env_resets": float(np.abs(resets - w["env/resets"]).max()),
            "env_observations": float(np.abs(traj - w["env/observations"]).max()),
            "env_rewards": float(np.abs(np.asarray(rews) - w["env/rewards"]).max()),
            "env_steps": len(rews),
            # the peer's own policy along that episode against enoto's actions there
            "env_actions": float(np.abs(algo.predict(traj[:-1].astype(np.float32)) - w["env/actions"]).max()),
        }
    )
    ok = (
        res["action"] <= ACTION_TOL
        and res["mean"] <= ACTION_TOL
        and res["log_std"] <= ACTION_TOL
        and np.allclose(q, w["check/q"], rtol=Q_RTOL, atol=Q_ATOL)
        and np.allclose(tq, w["check/target_q"], rtol=Q_RTOL, atol=Q_ATOL)
        and res["env_resets"] <= 1e-9
        and res["env_observations"] <= 1e-6
        and res["env_actions"] <= 1e-4
    )
    res["ok"] = bool(ok)
    return res


def seed_first_reset(env, seed: int):
    """``fit_online`` resets its env without a seed (qlearning/base.py:681): pass ``seed`` to that first reset
    (enoto: ``env.reset(seed=run.seed)``); later resets continue the env's generator, as enoto's."""
    import gymnasium as gym

    class SeedFirstReset(gym.Wrapper):
        first = True

        def reset(self, *, seed=None, options=None):
            if self.first and seed is None:
                seed = first_seed
            self.first = False
            return self.env.reset(seed=seed, options=options)

    first_seed = seed
    return SeedFirstReset(env)


def evaluate(algo, env_id: str, episodes: int, first_seed: int) -> tuple[float, float]:
    """Mean and std of the returns of d3rlpy_parity_peer's evaluation (the same episodes as enoto's)."""
    from d3rlpy_parity_peer import episode_returns

    returns = episode_returns(algo, env_id, episodes, first_seed)
    return float(np.mean(returns)), float(np.std(returns))


def peer(a) -> None:
    import d3rlpy
    import gymnasium as gym
    import mujoco
    import torch

    torch.set_num_threads(a.threads)
    w, info = _read(a.weights)
    env = gym.make(info["env_id"])
    algo = build(info, env, a.seed, a.adam, w)
    result = check(algo, w, info)
    versions = {
        "d3rlpy": d3rlpy.__version__,
        "torch": torch.__version__,
        "gymnasium": gym.__version__,
        "mujoco": mujoco.__version__,
        "export": info["versions"],
    }
    if a.command == "check":
        print(json.dumps({"check": result, "versions": versions}))
        sys.exit(0 if result["ok"] else 1)
    if not result["ok"]:
        sys.exit(f"transplant check failed: {json.dumps(result)}")

    loop, ref = info["loop"], info["reference"]
    steps = a.steps or loop["online_steps"]
    starts = loop["learning_starts"] if a.learning_starts is None else a.learning_starts
    capacity = max(loop["buffer_capacity"], steps)
    eval_seed = 10_000 + loop["eval_seed_stride"] * a.seed if a.eval_seed is None else a.eval_seed
    score = (lambda r: None) if ref is None else (lambda r: 100.0 * (r - ref["min"]) / (ref["max"] - ref["min"]))
    settings = {
        "env": info["env_id"],
        "seed": a.seed,
        "steps": steps,
        "learning_starts": starts,
        "random_steps": 0,
        "buffer_capacity": capacity,
        "batch_size": info["online"]["batch_size"],
        "n_critics": info["num_critics"],
        "hidden_dims": info["hidden_dims"],
        "adam": a.adam,
        "lr": {k: info["online"][k] for k in ("actor_lr", "critic_lr", "temperature_lr")},
        "gamma": info["online"]["discount"],
        "tau": info["online"]["tau"],
        "target_entropy": info["online"]["target_entropy"],
        "eval_interval": a.eval_interval,
        "eval_episodes": a.eval_episodes,
        "eval_seed": eval_seed,
        "threads": a.threads,
        "checkpoint": info["checkpoint"],
        "checkpoint_sha256": info["checkpoint_sha256"],
    }
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    sink = open(out, "w")

    def write(record: dict) -> None:
        sink.write(json.dumps(record) + "\n")
        sink.flush()
        print(json.dumps(record), flush=True)

    write({"check": result, "settings": settings, "versions": versions})
    clock = {"eval": 0.0, "t0": time.perf_counter(), "update_t0": None, "update_eval0": 0.0}

    def record(step: int) -> None:
        t = time.perf_counter()
        ret, std = evaluate(algo, info["env_id"], a.eval_episodes, eval_seed)
        clock["eval"] += time.perf_counter() - t
        write(
            {
                "step": step,
                "return": ret,
                "return_std": std,
                "normalized_score": score(ret),
                "update_env_steps_per_s": _rate(clock, step, starts),
                "wall_s": round(time.perf_counter() - clock["t0"], 2),
            }
        )

    def callback(algo_, epoch, total_step):
        if total_step == starts:  # updates start at the next step
            clock["update_t0"], clock["update_eval0"] = time.perf_counter(), clock["eval"]
        if total_step % a.eval_interval == 0 or total_step == steps:
            record(total_step)

    if a.eval_start:
        record(0)
    buffer = d3rlpy.dataset.create_fifo_replay_buffer(limit=capacity, env=env)
    from d3rlpy.logging import NoopAdapterFactory

    algo.fit_online(
        seed_first_reset(env, a.seed),
        buffer=buffer,
        n_steps=steps,
        n_steps_per_epoch=min(a.eval_interval, steps),
        update_interval=1,
        n_updates=1,
        update_start_step=starts,
        random_steps=0,
        save_interval=10**9,
        logger_adapter=NoopAdapterFactory(),
        show_progress=False,
        callback=callback,
    )
    sink.close()


def _rate(clock: dict, step: int, starts: int) -> float | None:
    """Environment steps per second since updates began, evaluations' time left out (the one just
    made included in ``clock["eval"]``)."""
    if clock["update_t0"] is None or step <= starts:
        return None
    spent = time.perf_counter() - clock["update_t0"] - (clock["eval"] - clock["update_eval0"])
    return round((step - starts) / spent, 2)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True)
    e = sub.add_parser("export", help="enoto's venv: the checkpoint as numpy arrays + settings + reference outputs")
    e.add_argument("checkpoint")
    e.add_argument("--out", required=True, help="FILE.npz (FILE.json written beside it)")
    e.add_argument("--method", help="online learner's method (default: the checkpoint's run's)")
    e.add_argument("--preset", help="default: the checkpoint's run's, else cpu")
    e.add_argument("--env", help="default: the checkpoint's run's")
    e.add_argument("--set", nargs="*", help="enoto --set overrides, e.g. online.critic_lr=3e-4")
    e.add_argument("--dataset", help="observations and actions of the check from this dataset (else random)")
    e.add_argument("--seed", type=int, default=0, help="the run seed whose evaluation seeds the env check uses")
    e.add_argument("--check-steps", type=int, default=1000, help="steps of the env check's episode at most")
    for name in ("check", "finetune"):
        s = sub.add_parser(
            name,
            help="the peer venv: "
            + ("the transplant check" if name == "check" else "the check, then d3rlpy's online fine-tuning"),
        )
        s.add_argument("weights", help="FILE.npz written by export")
        s.add_argument("--seed", type=int, default=0, help="d3rlpy's seed and the training env's")
        s.add_argument(
            "--adam",
            choices=["fresh", "restore"],
            default="fresh",
            help="new Adam states (d3rlpy's) or enoto's pre-trained ones (enoto's switch default)",
        )
        s.add_argument("--threads", type=int, default=1)
        if name == "finetune":
            s.add_argument("--out", required=True, help="JSONL: the check, then one line per evaluation")
            s.add_argument("--steps", type=int, help="online environment steps (default: the export's online_steps)")
            s.add_argument("--learning-starts", type=int, help="default: the export's (1000)")
            s.add_argument("--eval-interval", type=int, default=1000)
            s.add_argument("--eval-episodes", type=int, default=10)
            s.add_argument("--eval-seed", type=int, help="first reset seed (default 10000 + 1000·seed, enoto's)")
            s.add_argument("--eval-start", type=int, default=1, help="score the copied agent as step 0 (enoto does)")
    a = p.parse_args()
    export(a) if a.command == "export" else peer(a)


if __name__ == "__main__":
    main()
