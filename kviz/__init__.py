"""kviz: multi-Kinect-v2 gait capture and analysis around the Rerun viewer.

This package is the Rerun layer and the command line: the log layout, `.rrd` writers and
readers, the session store and the CLI. Importing it imports neither rerun nor open3d, so that
the pure packages (`calib`, `gait`) can use its vocabulary.
"""

__version__ = "0.1.0"
