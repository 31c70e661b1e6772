import os

# MuJoCo picks its OpenGL backend at import; headless machines (CI) render through EGL
if not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")
