"""The embedded MuJoCo world: procedural places, a Jackal-like robot, its camera and odometry.

`sim` knows nothing of the rest of ving. The method reaches it only through the robot
interface (observe / act / stop); ground truth is behind `SimWorld.ground_truth()`, which only
evaluation code and the scripted stand-in for a human driver may call.
"""

import os

# MuJoCo picks its GL backend when it is first imported; headless machines need EGL (Mesa's
# llvmpipe on a CPU, the driver on a GPU). One llvmpipe thread per process keeps one process
# per core. Both are defaults only: the environment wins.
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "1")
