"""Gait analysis, pure computation (numpy in, numpy out; never rerun): fusion, filtering,
events, step parameters, mocap reference, agreement statistics. Built in issues 3 and 6."""
