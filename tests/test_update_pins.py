"""The float32 updates compute what they computed when the pins were written (see
tests/pins/update_pins.py): the guard for speed work that must not change results."""

import numpy as np
import pytest

from pins.update_pins import ALGOS, PIN_FILE, pinned_outputs


@pytest.mark.parametrize("algo", ALGOS)
def test_float32_update_matches_its_pins(algo):
    stored = np.load(PIN_FILE)
    expected = {k: stored[k] for k in stored.files if k.startswith(f"{algo}/")}
    got = pinned_outputs(algo)
    assert sorted(got) == sorted(expected), "the state's or the metrics' structure changed"
    for key in expected:
        np.testing.assert_allclose(got[key], expected[key], rtol=2e-5, atol=2e-6, err_msg=key)
