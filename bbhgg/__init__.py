"""bbhgg: Bbox-HGG as TorchRL components (envs, transforms, replay, HGG, graphs, perception, recipes)."""
import os as _os

_os.environ.setdefault("MUJOCO_GL", "egl")  # headless by default; must be set before mujoco is first imported

__version__ = "0.1.0"
