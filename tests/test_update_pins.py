"""The float32 updates compute what they computed when the pins were written (see
tests/pins/update_pins.py): the guard for speed work that must not change results.

The pinned outputs are computed once, in a fresh process without the persistent compilation
cache: inside the full suite's process, writing these executables to the cache crashed twice
(a segfault and an abort in jax's ``compilation_cache``, 2026-12-15), while the same
computations passed alone. That process compiles at XLA's default optimisation level, which the
rest of the suite lowers to compile faster (tests/conftest.py): the pins guard what users run."""

import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest
from pins.update_pins import ALGOS, PIN_FILE

# one pytest-xdist worker runs this file's tests, so its module fixture is built once (`make test`: --dist loadgroup)
pytestmark = pytest.mark.xdist_group("pins")

_SCRIPT = """
import os
import sys
assert "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""), "the pins compute at XLA's defaults"
import jax
import numpy as np
jax.config.update("jax_enable_compilation_cache", False)
sys.path.insert(0, {tests!r})
from pins.update_pins import ALGOS, pinned_outputs
np.savez({out!r}, **{{k: v for a in ALGOS for k, v in pinned_outputs(a).items()}})
"""


def production_xla_flags() -> str:
    """The suite's XLA_FLAGS without its lowered optimisation level (tests/conftest.py)."""
    flags = os.environ.get("XLA_FLAGS", "").split()
    return " ".join(f for f in flags if not f.startswith("--xla_backend_optimization_level"))


@pytest.fixture(scope="module")
def computed(tmp_path_factory) -> dict[str, np.ndarray]:
    out = tmp_path_factory.mktemp("pins") / "computed.npz"
    code = _SCRIPT.format(tests=str(pathlib.Path(__file__).parent), out=str(out))
    proc = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=900,
        env=dict(os.environ, XLA_FLAGS=production_xla_flags()),
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    with np.load(out) as f:
        return dict(f)


@pytest.mark.parametrize("algo", ALGOS)
def test_float32_update_matches_its_pins(algo, computed):
    stored = np.load(PIN_FILE)
    expected = {k: stored[k] for k in stored.files if k.startswith(f"{algo}/")}
    got = {k: v for k, v in computed.items() if k.startswith(f"{algo}/")}
    assert expected, f"no pins stored for {algo}"
    assert sorted(got) == sorted(expected), "the state's or the metrics' structure changed"
    for key in expected:
        np.testing.assert_allclose(got[key], expected[key], rtol=2e-5, atol=2e-6, err_msg=key)


def test_the_pins_compute_at_xlas_default_optimisation_level(monkeypatch):
    """The suite's lowered LLVM level (tests/conftest.py) never reaches the pins' process; its other flags do."""
    monkeypatch.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=1 --xla_backend_optimization_level=0")
    assert production_xla_flags() == "--xla_force_host_platform_device_count=1"
