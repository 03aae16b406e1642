"""Capture: sensors behind one interface (simulated, replayed, real Kinect v2), the client per
sensor, the server, clock synchronization, recording and transfer. So far: the GIST file reader
that replay and `kviz import gist` build on."""
