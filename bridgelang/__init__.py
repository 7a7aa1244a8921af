"""bridgelang: the Plug-and-Think planner and its LIBERO benchmark harness.

Importing the package is cheap: torch, mujoco and transformers are imported only
inside the backends that need them.
"""

__version__ = "0.1.0"
