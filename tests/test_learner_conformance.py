"""What every registered learner promises the loops (docs/architecture.md, "The interfaces"), stated
once for all of them: a checkpoint round trip that keeps training as before, the switch to its
online config, K seeds vmapped equal to K separate updates, determinism under a key, and a pin of
its update in tests/pins. The CLI's two-seed run and resume of every method is
tests/test_baseline_methods.py's; each learner's own semantics (what its switch keeps) stay in its
own test file."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import METHOD_OF
from pins.update_pins import ALGOS, _configs

from enoto.agents import learner as learners
from enoto.bench import learner_batch
from enoto.run import checkpoints
from enoto.run.methods import build_run_config

OBS, ACT, B = 5, 2, 16


def test_every_registered_learner_is_covered_here_and_pinned():
    assert set(METHOD_OF) == set(learners.all_learners())
    pinned = {learners.learner_for(_configs(algo)[0]).name for algo in ALGOS}
    assert pinned == set(learners.all_learners())


def _configs_of(name: str):
    run = build_run_config(
        METHOD_OF[name],
        "Hopper-v5",
        "data.hdf5",
        preset="smoke",
        overrides={"batch_size": str(B), "hidden_dims": "16,16", "compute_dtype": "float32"},
    )
    return run.offline, run.online


def _batch(seed: int) -> dict:
    return {k: jnp.asarray(v) for k, v in learner_batch(B, OBS, ACT, seed, seed + 100).items()}


def _trained(name: str, seed: int = 0, updates: int = 2):
    config, _ = _configs_of(name)
    learner = learners.learner_for(config)
    state = learner.create(jax.random.PRNGKey(seed), OBS, ACT, config)
    for i in range(updates):
        state, info = learners.update(learner, state, _batch(i), jax.random.PRNGKey(10 + i), config)
        assert bool(info["finite"])
    return learner, config, state


@pytest.mark.parametrize("name", sorted(METHOD_OF))
def test_a_checkpoint_round_trips_bit_exactly_and_trains_on_as_before(name, tmp_path):
    learner, config, state = _trained(name)
    loaded, loaded_config, meta = checkpoints.load(checkpoints.save(tmp_path / "c.ckpt", state, config, {"step": 2}))
    assert meta["learner"] == name and loaded_config == config
    assert checkpoints.params_equal(state, loaded)
    a, _ = learners.update(learner, state, _batch(7), jax.random.PRNGKey(9), config)
    b, _ = learners.update(learner, loaded, _batch(7), jax.random.PRNGKey(9), config)
    assert checkpoints.params_equal(a, b)


@pytest.mark.parametrize("name", sorted(METHOD_OF))
def test_the_switch_gives_a_state_the_online_config_trains_and_saves(name, tmp_path):
    learner, _, state = _trained(name)
    _, online = _configs_of(name)
    for optimizers in ("restore", "reset"):
        switched = learner.switch(state, online, optimizers)
        assert type(switched) is learner.state_type
        after, info = learners.update(learner, switched, _batch(3), jax.random.PRNGKey(5), online)
        assert bool(info["finite"]) and not checkpoints.params_equal(after, switched)
        loaded, _, _ = checkpoints.load(checkpoints.save(tmp_path / f"{optimizers}.ckpt", after, online))
        assert checkpoints.params_equal(after, loaded)


@pytest.mark.parametrize("name", sorted(METHOD_OF))
def test_seeds_vmapped_equal_separate_updates(name):
    config, _ = _configs_of(name)
    learner = learners.learner_for(config)
    alone = [learner.create(jax.random.PRNGKey(s), OBS, ACT, config) for s in (0, 1)]
    batches, keys = [_batch(s) for s in (0, 1)], [jax.random.PRNGKey(20 + s) for s in (0, 1)]
    together, _ = learners.update_seeds(
        learner, learners.stack(alone), learners.stack(batches), jnp.stack(keys), config
    )
    for k in (0, 1):
        single, _ = learners.update(learner, alone[k], batches[k], keys[k], config)
        for a, b in zip(jax.tree_util.tree_leaves(learners.unstack(together, k)), jax.tree_util.tree_leaves(single)):
            if np.issubdtype(np.asarray(a).dtype, np.floating):
                np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6)
            else:
                np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert not checkpoints.params_equal(learners.unstack(together, 0), learners.unstack(together, 1))


@pytest.mark.parametrize("name", sorted(METHOD_OF))
def test_the_same_key_gives_the_same_update(name):
    """(IQL's and PEX's offline updates read no key: their losses use the data's actions only.)"""
    learner, config, state = _trained(name, updates=0)
    a, ia = learners.update(learner, state, _batch(0), jax.random.PRNGKey(1), config)
    b, ib = learners.update(learner, state, _batch(0), jax.random.PRNGKey(1), config)
    assert checkpoints.params_equal(a, b) and all(np.array_equal(ia[k], ib[k]) for k in ia)
    assert not checkpoints.params_equal(a, state)
