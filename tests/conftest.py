import ctypes.util
import os

# MuJoCo picks its OpenGL backend when it is imported; headless machines (CI) render through EGL, where the
# EGL library exists (elsewhere the rendering tests skip themselves)
if not os.environ.get("DISPLAY") and ctypes.util.find_library("EGL"):
    os.environ.setdefault("MUJOCO_GL", "egl")
