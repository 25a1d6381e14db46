"""The float32 updates compute what they computed when the pins were written (see
tests/pins/update_pins.py): the guard for speed work that must not change results.

Each learner's pins are recomputed in the test worker, at the suite's lowered LLVM optimisation
level (tests/conftest.py). The stored pins were written at XLA's default level (``python
tests/pins/update_pins.py`` outside the suite); the level changes only the backend's rounding, and
every recomputed leaf at level 0 lies within 0.13 of the tolerance below (largest
|got − pin| / (atol + rtol·|pin|) over all learners, AMD EPYC family 26, 2026-12-25), so a change of
what an update computes still fails where a change of compiler level does not."""

import numpy as np
import pytest
from pins.update_pins import ALGOS, PIN_FILE, pinned_outputs


@pytest.mark.parametrize("algo", ALGOS)
def test_float32_update_matches_its_pins(algo):
    stored = np.load(PIN_FILE)
    expected = {k: stored[k] for k in stored.files if k.startswith(f"{algo}/")}
    got = pinned_outputs(algo)
    assert expected, f"no pins stored for {algo}"
    assert sorted(got) == sorted(expected), "the state's or the metrics' structure changed"
    for key in expected:
        np.testing.assert_allclose(got[key], expected[key], rtol=2e-5, atol=2e-6, err_msg=key)
