"""The simulated Kinect v2 rig: a digital twin of the paper's setup with ground truth.

    scenario.py     the scenario TOML and the rig presets (avenue, avenue_left)
    model.py        the shapes that pass between the parts (poses, body motion)
    body.py         the walking body: procedural gait, anthropometrics, capsules, mocap markers
    kinect_model.py what each Kinect reports of that body (view, occlusion, bias, noise, timing)
    clocks.py       each client's clock (offset, drift) and frame timing (jitter, drops)
    scene.py        the lab: floor, walls, furniture, marker boards
    render.py       depth, body index and colour images by ray casting
    truth.py        the reference system (C3D at 120 Hz) and the true steps
"""
