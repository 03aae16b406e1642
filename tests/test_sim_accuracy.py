"""The analysis of simulated avenue walks against their truth (bench/sim_accuracy.py): robust
fusion beats the paper's mean, two-sided beats one-sided, and robust two-sided meets issue 3's
targets (RMS step length and width <= 1.5 cm, step time <= 15 ms)."""

import importlib.util
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "bench" / "sim_accuracy.py"


def load_bench():
    spec = importlib.util.spec_from_file_location("sim_accuracy", BENCH)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
def test_simulated_agreement_with_truth(tmp_path):
    bench = load_bench()
    session = bench.simulate_study(tmp_path, n_subjects=10, seed=11)
    results = {(f, s): bench.agreement(session, f, s)
               for f in ("paper", "robust") for s in ("all", "left")}
    robust, paper = results["robust", "all"], results["paper", "all"]
    assert robust.n_matched >= 70 and robust.n_extra == 0
    assert robust.rms["step_length_m"] <= 0.015
    assert robust.rms["step_width_m"] <= 0.015
    assert robust.rms["step_time_s"] <= 0.015
    for parameter in ("step_length_m", "step_width_m", "step_time_s", "stride_length_m"):
        assert robust.rms[parameter] < paper.rms[parameter], parameter
        # one-sided tracking is worse than two-sided (the paper's Tables 2 and 3)
        assert results["paper", "left"].rms[parameter] > paper.rms[parameter], parameter
