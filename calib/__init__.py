"""Spatial calibration, pure computation (numpy in, numpy out; never rerun): marker detection,
3D corners, Procrustes, the sensor/marker graph, ICP refinement. Built in issue 5."""
