"""An imported real walk in the real Rerun viewer (headless, software Vulkan): skeletons with
bones in each sensor's colour. Needs Debian's mesa-vulkan-drivers (installed by the setup)."""

import subprocess
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from kviz.sensor_writer import sensor_color_rgb
from kviz.view_command import rerun_binary


def screenshot(files, out: Path) -> np.ndarray:
    binary = rerun_binary()
    subprocess.run(
        # --new: never hand the files to a viewer already running on the default port
        [str(binary), "--headless", "--new", "--screenshot-to", str(out),
         "--window-size", "1200x800", *map(str, files)],
        check=True, capture_output=True, timeout=120,
    )
    return np.asarray(Image.open(out).convert("RGB")).astype(int)


def pixels_near(image: np.ndarray, rgb, tolerance=40) -> int:
    return int((np.abs(image - np.array(rgb)).max(axis=2) < tolerance).sum())


@pytest.mark.slow
@pytest.mark.viewer
def test_imported_walk_shows_skeletons_in_sensor_colours(imported_walk, tmp_path):
    image = screenshot(sorted(imported_walk.glob("K*.rrd")), tmp_path / "walk.png")
    # the first concurrent pair is in view when the viewer opens: K1 and K2, drawn as bones
    # (a few points alone would cover far fewer pixels)
    for sensor in ("K1", "K2"):
        assert pixels_near(image, sensor_color_rgb(sensor)) > 500, sensor
