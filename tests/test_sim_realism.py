"""The simulator beside the real GIST recordings (capture/sim/realism.py): every figure the
defaults are tuned to lies within a factor of two of the real one."""

import numpy as np
import pytest

from capture.sim import realism


@pytest.mark.slow
def test_simulated_figures_are_within_a_factor_of_two_of_gist(gist_root):
    simulated = realism.figures(realism.simulated_walks(12, seed=3))
    real = realism.figures(realism.gist_walks(gist_root))
    targets = [key for key, _label, _unit, note in realism.ROWS if not note]
    assert len(targets) >= 10
    for key in targets:
        ratio = simulated[key] / real[key]
        assert np.isfinite(ratio) and 0.5 <= ratio <= 2.0, (key, simulated[key], real[key])
