"""Small helpers the learner tests share."""

import jax.numpy as jnp

from enoto.bench import synthetic_data


def tiny_batch(seed: int = 0, size: int = 8) -> dict:
    """A batch of ``size`` synthetic transitions, observations 5-d and actions 2-d, as jax arrays."""
    return {k: jnp.asarray(v) for k, v in synthetic_data(size, 5, 2, seed).items()}


def cli_main(capsys, *args) -> tuple[int, str, str]:
    """`enoto ARGS` in this process: (exit code, stdout, stderr)."""
    import pytest

    from enoto import cli

    with pytest.raises(SystemExit) as e:
        cli.main([str(a) for a in args])
        raise SystemExit(0)
    out = capsys.readouterr()
    return e.value.code, out.out, out.err
