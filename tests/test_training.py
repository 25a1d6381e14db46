"""Loop contracts: update counts per environment step, buffer contents, the switch."""

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from enoto import data
from enoto.agents import learner as learners
from enoto.agents import sacn
from enoto.envs import make_env
from enoto.run import checkpoints
from enoto.run.folder import RunFolder
from enoto.run.methods import build_run_config
from enoto.run.training import PhaseContext, finetune, pretrain


def _count_updates(monkeypatch):
    calls = {"n": 0, "batches": []}
    real = learners.update_and_explore_seeds

    def counting(learner, states, batch, *args):
        calls["n"] += batch["rewards"].shape[0]  # one update per seed
        calls["batches"].append(batch["rewards"].shape[1])
        return real(learner, states, batch, *args)

    monkeypatch.setattr(learners, "update_and_explore_seeds", counting)
    return calls


class _Recorder(gym.Wrapper):
    """Keeps every step the loop takes: (observation, action, next observation, terminated,
    truncated), as the environment returned them."""

    def __init__(self, env):
        super().__init__(env)
        self.steps, self._obs = [], None

    def reset(self, **kwargs):
        self._obs, info = self.env.reset(**kwargs)
        return self._obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.steps.append((self._obs, np.asarray(action), obs, terminated, truncated))
        self._obs = obs
        return obs, reward, terminated, truncated, info


OFFLINE_LOOP = pytest.mark.xdist_group("offline-loop")
"""The in-process offline-loop tests: enoto-cql's and CQL-N's one smoke config, chunks of 10 and 20
updates (and 7's remainders); on one worker they compile each chunk's program once."""


@pytest.mark.parametrize("utd", [1, 2])
def test_online_update_count_and_buffer_contents(monkeypatch, utd, hopper_file):
    """Each stored transition is the step the environment took: a time-limit truncation is stored
    with d = 0 (it bootstraps) and its own next observation, never the next episode's first."""
    run = build_run_config(
        "sac",
        "Hopper-v5",
        None,
        preset="smoke",
        overrides={"online_steps": 150, "learning_starts": 100, "utd_ratio": utd},
    )
    calls = _count_updates(monkeypatch)
    buffers = []
    import enoto.replay.buffer as replay

    real_buffer = replay.new_buffer

    def recording(*a, **k):
        buffers.append(real_buffer(*a, **k))
        return buffers[-1]

    monkeypatch.setattr(replay, "new_buffer", recording)
    env = _Recorder(make_env("Hopper-v5", seed=0, kwargs={"max_episode_steps": 12}))  # truncations every 12 steps
    state = sacn.create_agent(jax.random.PRNGKey(0), 11, 3, run.online)
    ctx = PhaseContext(run, None, None, make_env("Hopper-v5"), None, progress=False)
    new = finetune(state, run.online, env, ctx)
    assert calls["n"] == (150 - 100) * utd
    assert set(calls["batches"]) == {run.online.batch_size}
    assert int(new.step) == calls["n"]
    assert len(buffers[0]) == 150 == len(env.steps)
    buf = buffers[0].arrays
    obs, act, nxt, term, trunc = (np.asarray(x) for x in zip(*env.steps))
    assert trunc.sum() >= 5 and not np.any(term & trunc)  # the case under test happened
    np.testing.assert_array_equal(buf["terminals"][:150], term.astype(np.float32))  # truncation: d = 0
    for key, recorded in (("observations", obs), ("actions", act), ("next_observations", nxt)):
        np.testing.assert_allclose(buf[key][:150], recorded, rtol=1e-6, err_msg=key)
    ends = term | trunc  # within an episode, s'_t = s_{t+1}; across an end, the next episode starts afresh
    chained = np.all(np.isclose(buf["next_observations"][:149], buf["observations"][1:150]), axis=1)
    assert chained[~ends[:149]].all() and not chained[ends[:149]].any()


def test_the_time_left_online_is_timed_from_after_the_first_update(monkeypatch):
    """The first update compiles, and the steps before it only collect: the rate restarts once that
    step is done, so neither is in the time left."""
    from enoto.run.progress import Progress

    run = build_run_config(
        "sac", "Hopper-v5", None, preset="smoke", overrides={"online_steps": 110, "learning_starts": 100}
    )
    restarts = []
    monkeypatch.setattr(Progress, "restart", lambda self: restarts.append(self.step))
    state = sacn.create_agent(jax.random.PRNGKey(0), 11, 3, run.online)
    ctx = PhaseContext(run, None, None, make_env("Hopper-v5"), None, progress=False)
    finetune(state, run.online, make_env("Hopper-v5"), ctx)
    assert restarts == [101]


def test_offline_batches_are_drawn_uniformly_from_the_whole_dataset():
    """The offline loop's fused updates draw each batch uniformly (with replacement) from every
    row: a learner that counts the rows it is given sees each row about equally often."""
    import dataclasses as dc

    rows, batch, steps = 64, 32, 400

    @dc.dataclass(frozen=True)
    class Config:
        batch_size: int = batch

    counting = learners.Learner(
        name="counting",
        config_type=Config,
        state_type=jax.Array,
        create=None,
        eval_action=None,
        explore=None,
        diagnostics=None,
        switch=None,
        update=lambda counts, b, key, config: (counts + jnp.bincount(b["rows"], length=rows), {"finite": True}),
    )
    data_ = {"rows": jnp.arange(rows), "rewards": jnp.zeros(rows)}
    counts, info = learners.update_many(
        counting, jnp.zeros(rows, jnp.int32), data_, jax.random.PRNGKey(0), Config(), steps
    )
    counts = np.asarray(counts)
    expected = steps * batch / rows
    chi2 = float(np.sum((counts - expected) ** 2 / expected))
    assert counts.sum() == steps * batch and bool(info["finite"])
    assert chi2 < (rows - 1) + 5 * np.sqrt(2 * (rows - 1))  # χ² with 63 degrees of freedom: mean 63, std 11


def test_online_batches_draw_the_offline_share_uniformly_from_the_whole_dataset():
    from enoto.replay.buffer import ReplayBuffer, sample_mixed

    rows = 64
    online = ReplayBuffer(100, 1, 1)
    for i in range(10):
        online.add([-1.0], [0], 1.0, [-1.0], False)
    offline = {
        "observations": np.arange(rows, dtype=np.float32)[:, None],
        "actions": np.zeros((rows, 1), np.float32),
        "rewards": np.zeros(rows, np.float32),
        "next_observations": np.zeros((rows, 1), np.float32),
        "terminals": np.zeros(rows, np.float32),
    }
    rng = np.random.default_rng(0)
    drawn = np.concatenate([sample_mixed(rng, online, offline, 40, 0.5)["observations"][:, 0] for _ in range(320)])
    counts = np.bincount(drawn[drawn >= 0].astype(int), minlength=rows)
    expected = counts.sum() / rows
    assert counts.sum() == 320 * 20
    assert np.sum((counts - expected) ** 2 / expected) < (rows - 1) + 5 * np.sqrt(2 * (rows - 1))


def test_seeded_and_mixed_buffers(monkeypatch, hopper_file):
    import enoto.replay.buffer as replay

    ds = data.load(hopper_file)
    real_sample = replay.sample_mixed
    for overrides, expected_size in (({"online_buffer": "offline"}, len(ds) + 120), ({"offline_ratio": 0.5}, 120)):
        run = build_run_config(
            "cql-sac",
            "Hopper-v5",
            str(hopper_file),
            preset="smoke",
            overrides={"online_steps": 120, "learning_starts": 100, **overrides},
        )
        sizes = []

        def spy(rng, online, offline, batch_size, ratio, sizes=sizes):
            sizes.append((len(online), offline is not None, ratio))
            return real_sample(rng, online, offline, batch_size, ratio)

        monkeypatch.setattr(replay, "sample_mixed", spy)
        state = sacn.create_agent(jax.random.PRNGKey(0), 11, 3, run.online)
        ctx = PhaseContext(run, None, None, make_env("Hopper-v5"), ds, progress=False)
        finetune(state, run.online, make_env("Hopper-v5", seed=0), ctx)
        assert sizes[-1][0] == expected_size
        assert sizes[-1][1] == (run.offline_ratio > 0)


def test_mixed_batches_hold_the_ratio():
    from enoto.replay.buffer import ReplayBuffer, sample_mixed

    online = ReplayBuffer(100, 2, 1)
    for i in range(10):
        online.add([1, 1], [0], 1.0, [1, 1], False)
    offline = {
        "observations": np.zeros((50, 2), np.float32),
        "actions": np.zeros((50, 1), np.float32),
        "rewards": np.zeros(50, np.float32),
        "next_observations": np.zeros((50, 2), np.float32),
        "terminals": np.zeros(50, np.float32),
    }
    batch = sample_mixed(np.random.default_rng(0), online, offline, 40, 0.25)
    assert batch["rewards"].shape == (40,) and batch["rewards"].sum() == 30


@OFFLINE_LOOP
def test_offline_phase_counts_steps_logs_and_checkpoints(tmp_path, hopper_file):
    """30 steps, logs every 7, evaluations every 20: the logs land on every multiple of the log
    interval whatever the evaluations, the checkpoints at the end."""
    from enoto.run.logger import MetricsLogger, read_metrics

    ds = data.load(hopper_file)
    run = build_run_config(
        "enoto-cql",
        "Hopper-v5",
        str(hopper_file),
        preset="smoke",
        offline_steps=30,
        overrides={"log_interval": 7, "offline_eval_interval": 20},
    )
    state = sacn.create_agent(jax.random.PRNGKey(0), 11, 3, run.offline)
    folder = RunFolder(tmp_path)
    logger = MetricsLogger(tmp_path)
    new = pretrain(state, run.offline, PhaseContext(run, logger, folder, make_env("Hopper-v5"), ds, progress=False))
    logger.close()
    assert int(new.step) == 30
    final, _, meta = checkpoints.load(folder.checkpoint("offline_final"))
    assert meta["extra"]["step"] == 30 and checkpoints.params_equal(jax.device_get(new), final)
    assert checkpoints.load(folder.checkpoint("offline_latest"))[2]["extra"]["step"] == 30
    records = read_metrics(tmp_path / "metrics.jsonl")
    assert [r["step"] for r in records if r["kind"] == "train"] == [7, 14, 21, 28, 30]
    assert [r["step"] for r in records if r["kind"] == "eval"] == [20, 30]


def test_bootstrap_masks_travel_with_the_stored_transitions(monkeypatch):
    import enoto.replay.buffer as replay

    run = build_run_config(
        "scratch",
        "Hopper-v5",
        None,
        preset="smoke",
        overrides={
            "online_steps": 130,
            "learning_starts": 100,
            "online.num_critics": 3,
            "online.bootstrap_masks": "true",
            "online.exploration": "bootstrapped-dqn",
        },
    )
    buffers, batches = [], []
    real_buffer, real_update = replay.new_buffer, learners.update_and_explore_seeds
    monkeypatch.setattr(replay, "new_buffer", lambda *a, **k: buffers.append(real_buffer(*a, **k)) or buffers[-1])
    monkeypatch.setattr(
        learners, "update_and_explore_seeds", lambda lr, s, b, *a: batches.append(b) or real_update(lr, s, b, *a)
    )
    state = sacn.create_agent(jax.random.PRNGKey(0), 11, 3, run.online)
    finetune(
        state,
        run.online,
        make_env("Hopper-v5", seed=0),
        PhaseContext(run, None, None, make_env("Hopper-v5"), None, progress=False),
    )
    masks = buffers[0].arrays["masks"][:130]
    assert masks.shape == (130, 3) and np.all(masks.sum(1) >= 1) and 0 < masks.mean() < 1
    assert all(b["masks"].shape == (1, run.online.batch_size, 3) for b in batches) and len(batches) == 30


def test_fused_update_and_explore_equals_an_update_then_acting():
    """The online loop's one call per step computes what an update call followed by an acting
    call computes, with the loop's keys: fold_in(base, t) + 1000 + u for the update, fold_in(base,
    t + 1) for the next step's actions."""
    run = build_run_config("scratch", "Hopper-v5", None, preset="smoke")
    config, learner = run.online, learners.get("sacn")
    states = learners.stack([sacn.create_agent(jax.random.PRNGKey(k), 11, 3, config) for k in range(2)])
    rng = np.random.default_rng(0)
    batch = {
        "observations": rng.normal(size=(2, 32, 11)),
        "actions": rng.uniform(-1, 1, (2, 32, 3)),
        "rewards": rng.normal(size=(2, 32)),
        "next_observations": rng.normal(size=(2, 32, 11)),
        "terminals": np.zeros((2, 32)),
    }
    batch = {k: v.astype(np.float32) for k, v in batch.items()}
    obs, heads, base, step = (
        rng.normal(size=(2, 11)).astype(np.float32),
        np.asarray([0, 1]),
        jax.random.split(jax.random.PRNGKey(5), 2),
        7,
    )
    donated = jax.tree_util.tree_map(lambda x: x.copy(), states)  # the fused call donates its state
    fused_states, _, actions = learners.update_and_explore_seeds(
        learner, donated, batch, base, step, 0, obs, heads, config
    )
    fold = jax.vmap(jax.random.fold_in, in_axes=(0, None))
    new, _ = learners.update_seeds(learner, states, batch, fold(fold(base, step), 1000), config)
    expected = learners.explore_actions(learner, new, obs, fold(base, step + 1), heads, config)
    assert checkpoints.params_equal(jax.device_get(fused_states), jax.device_get(new))
    np.testing.assert_allclose(np.asarray(actions), np.asarray(expected), rtol=1e-6, atol=1e-6)
    assert not checkpoints.params_equal(jax.device_get(new), jax.device_get(states))


@OFFLINE_LOOP
def test_offline_phase_syncs_with_the_host_once_per_chunk_not_per_step(monkeypatch, hopper_file):
    """The offline loop's host transfers depend on its chunks (log and evaluation intervals), not
    on its number of updates: what keeps a GPU busy (docs/benchmarks.md, "GPU")."""
    ds = data.load(hopper_file)
    calls = {"chunks": [], "device_get": 0}
    real_many, real_get = learners.update_many_seeds, jax.device_get

    def many(learner, states, data_, keys, config, num_steps, *first_step):
        calls["chunks"].append(num_steps)
        return real_many(learner, states, data_, keys, config, num_steps, *first_step)

    def get(x):
        calls["device_get"] += 1
        return real_get(x)

    monkeypatch.setattr(learners, "update_many_seeds", many)
    monkeypatch.setattr(jax, "device_get", get)
    counts = []
    for steps in (20, 40):
        calls.update(chunks=[], device_get=0)
        run = build_run_config(
            "enoto-cql",
            "Hopper-v5",
            str(hopper_file),
            preset="smoke",
            offline_steps=steps,
            overrides={"log_interval": steps // 2, "offline_eval_interval": steps},
        )
        state = sacn.create_agent(jax.random.PRNGKey(0), 11, 3, run.offline)
        pretrain(state, run.offline, PhaseContext(run, None, None, make_env("Hopper-v5"), ds, progress=False))
        assert calls["chunks"] == [steps // 2, steps // 2]
        counts.append(calls["device_get"])
    assert counts[0] == counts[1] > 0


@OFFLINE_LOOP
def test_the_log_and_evaluation_intervals_do_not_change_offline_training(hopper_file):
    """Update t's batch and noise come from fold_in(seed key, t): cutting the fused updates into
    other chunks (log_interval 10 against 20, an evaluation at 30) gives the same parameters.
    Its chunk lengths (10 and 20) are the other offline-loop tests', so that one worker's
    compiled programs serve them all (their xdist group)."""
    ds = data.load(hopper_file)

    def params(log_interval, eval_interval, steps=40):
        run = build_run_config(
            "enoto-cql",
            "Hopper-v5",
            str(hopper_file),
            preset="smoke",
            offline_steps=steps,
            overrides={"log_interval": log_interval, "offline_eval_interval": eval_interval, "eval_episodes": 1},
        )
        state = sacn.create_agent(jax.random.PRNGKey(0), 11, 3, run.offline)
        return jax.device_get(
            pretrain(state, run.offline, PhaseContext(run, None, None, make_env("Hopper-v5"), ds, progress=False))
        )

    reference = params(20, 40)
    assert checkpoints.params_equal(params(10, 40), reference)
    assert checkpoints.params_equal(params(20, 30), reference)
    assert not checkpoints.params_equal(params(20, 40, steps=30), reference)  # the updates count


def test_the_state_given_to_the_online_loop_stays_usable():
    """The loop donates its state to each update; the caller's own arrays are not donated."""
    run = build_run_config(
        "sac", "Hopper-v5", None, preset="smoke", overrides={"online_steps": 110, "learning_starts": 100}
    )
    states = learners.stack([sacn.create_agent(jax.random.PRNGKey(0), 11, 3, run.online)])
    before = jax.tree_util.tree_map(lambda x: np.array(x, copy=True), states)  # no view that would block donation
    from enoto.run.training import finetune_seeds

    finetune_seeds(
        states,
        run.online,
        [make_env("Hopper-v5", seed=0)],
        [PhaseContext(run, None, None, make_env("Hopper-v5"), None, progress=False)],
    )
    assert not any(leaf.is_deleted() for leaf in jax.tree_util.tree_leaves(states))
    assert checkpoints.params_equal(jax.device_get(states), before)


def test_the_pipeline_and_the_loops_import_no_plotting():
    """Layers (docs/architecture.md): drawing is the hosts' (the learners' imports: tests/test_code_shape.py)."""
    import subprocess
    import sys

    code = "import sys, enoto.run.experiment, enoto.run.training, enoto.api; print('matplotlib' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True).stdout.strip() == "False"


def test_a_progress_bar_shows_the_losses_and_the_last_score_together(monkeypatch):
    import sys
    import types

    from enoto.run.progress import Progress

    monkeypatch.setattr(sys.stderr, "isatty", lambda: True, raising=False)
    bar = Progress("online", [types.SimpleNamespace(progress=True)], total=100, initial=0, unit="step")
    assert not bar.lines
    bar.train({"critic_loss": 1.5, "actor_loss": -2.0})
    bar.evaluated({"normalized_score": 42.0})
    bar.train({"critic_loss": 1.25, "actor_loss": -2.5})  # a later log interval keeps the last score shown
    assert "critic=1.25" in bar.bar.postfix and "actor=-2.5" in bar.bar.postfix and "score=42" in bar.bar.postfix
    bar.close()


def test_a_signal_during_pretraining_saves_at_the_chunk_it_ends(hopper_file, tmp_path):
    """SIGTERM (a scheduler's preemption) inside the offline loop: the chunk in flight finishes,
    ``offline_latest`` is saved at its step (not at the last evaluation), then KeyboardInterrupt;
    the handlers before the loop are back afterwards."""
    import signal

    ds = data.load(hopper_file)
    run = build_run_config(
        "cql-sac",
        "Hopper-v5",
        str(hopper_file),
        preset="smoke",
        offline_steps=60,
        overrides={"log_interval": 10, "offline_eval_interval": 50, "eval_episodes": 1},
    )

    class SignalAtStep20:
        def log(self, kind, phase, step, values, total_step=None):
            if kind == "train" and step == 20:
                signal.raise_signal(signal.SIGTERM)

    folder = RunFolder(tmp_path / "run")
    folder.checkpoints.mkdir(parents=True)
    before = signal.getsignal(signal.SIGTERM)
    state = sacn.create_agent(jax.random.PRNGKey(0), 11, 3, run.offline)
    with pytest.raises(KeyboardInterrupt):
        pretrain(
            state, run.offline, PhaseContext(run, SignalAtStep20(), folder, make_env("Hopper-v5"), ds, progress=False)
        )
    assert folder.resume_points() == {"offline_latest": 20}
    assert signal.getsignal(signal.SIGTERM) is before


def test_each_finished_exploration_episode_is_one_record_of_the_stored_transitions(smoke_run):
    """The online loop's ``episode`` records: one per finished episode, in order, each ending at the
    step its length adds up to, its return the sum of the rewards stored for it, ``terminated``
    the stored flag of its last transition."""
    from enoto.run.logger import read_metrics

    episodes = [r for r in read_metrics(smoke_run / "metrics.jsonl") if r["kind"] == "episode"]
    buffer = np.load(smoke_run / "checkpoints" / "online_final_buffer.npz")
    assert len(episodes) >= 2
    start = 0
    for e in episodes:
        assert e["phase"] == "online" and e["step"] == start + e["length"]
        np.testing.assert_allclose(e["return"], buffer["rewards"][start : e["step"]].sum(), rtol=1e-5)
        assert e["terminated"] == bool(buffer["terminals"][e["step"] - 1])
        assert not buffer["terminals"][start : e["step"] - 1].any()
        start = e["step"]


@OFFLINE_LOOP
def test_the_last_evaluations_offline_checkpoints_are_kept_when_asked(tmp_path, hopper_file):
    ds = data.load(hopper_file)
    run = build_run_config(
        "enoto-cql",
        "Hopper-v5",
        str(hopper_file),
        preset="smoke",
        offline_steps=40,
        overrides={"log_interval": 10, "offline_eval_interval": 10, "keep_offline_checkpoints": 2},
    )
    state = sacn.create_agent(jax.random.PRNGKey(0), 11, 3, run.offline)
    folder = RunFolder(tmp_path)
    ctx = PhaseContext(run, None, folder, make_env("Hopper-v5"), ds, progress=False)
    new = pretrain(state, run.offline, ctx)
    kept = folder.kept_checkpoints()
    assert [s for s, _ in kept] == [30, 40]  # the last two evaluations', the older ones removed
    at_30, _, meta = checkpoints.load(kept[0][1])
    assert meta["extra"]["step"] == 30 and not checkpoints.params_equal(at_30, jax.device_get(new))
    assert checkpoints.params_equal(checkpoints.load(kept[1][1])[0], jax.device_get(new))


@OFFLINE_LOOP
def test_an_offline_phase_going_on_from_a_checkpoint_computes_what_the_uninterrupted_one_does(tmp_path, hopper_file):
    """The offline continuation (the control beside a fine-tuning): 20 steps, then 20 more from that
    run's final checkpoint at the same seed, end where 40 steps in one go end; another seed goes
    its own way from the same weights."""
    import dataclasses

    from enoto.run.experiment import run_experiments

    def run(steps, seed=0):
        return build_run_config(
            "cqln-sacn",
            "Hopper-v5",
            str(hopper_file),
            seed=seed,
            preset="smoke",
            offline_steps=steps,
            overrides={"offline_eval_interval": 10, "log_interval": 10},
        )

    run_experiments([run(40)], [tmp_path / "whole"], phases=("offline",), progress=False)
    run_experiments([run(20)], [tmp_path / "first"], phases=("offline",), progress=False)
    start = tmp_path / "first" / "checkpoints" / "offline_final.ckpt"
    on = run(40)
    for seed in (0, 1):
        run_experiments(
            [dataclasses.replace(on, seed=seed)],
            [tmp_path / f"on{seed}"],
            phases=("offline",),
            checkpoint=start,
            progress=False,
        )
    final = lambda d: checkpoints.load(tmp_path / d / "checkpoints" / "offline_final.ckpt")[0]  # noqa: E731
    assert checkpoints.params_equal(final("whole"), final("on0"))
    assert not checkpoints.params_equal(final("whole"), final("on1"))
    evals = [r["step"] for r in RunFolder(tmp_path / "on0").records("eval")]
    assert evals == [30, 40]  # from the checkpoint's step on
