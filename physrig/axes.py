"""Axis conventions shared by the stages.

Rigs and meshes are in metres, +Y up, facing +Z (glTF's axes). The fit's head pose is
camera-from-rig in OpenCV's camera axes (x right, y down, z forward, the way pixels
run); the renderer's camera is OpenGL's (x right, y up, looking down -z).
"""

from __future__ import annotations

import numpy as np

#: OpenCV camera axes to OpenGL's: a half-turn about x, and so its own inverse (it takes
#: OpenGL's axes back to OpenCV's too). Read-only.
CV_TO_GL = np.diag([1.0, -1.0, -1.0])
CV_TO_GL.setflags(write=False)
