import os

os.environ.setdefault("MUJOCO_GL", "disable")  # headless: nothing here renders
