"""How camera frames are shaded: the protocol's frames, or a cheaper labelled option.

On a CPU, EGL renders with Mesa's software rasteriser, and a frame's cost is its shading, not its
pixels. ``protocol`` renders as LIBERO and robosuite do (MuJoCo's defaults: reflections and
shadows on), the frames every published number was made with. ``flat`` turns off reflections and
shadows in the offscreen render context: measured on libero_goal t00 here (llvmpipe), about half
the time a frame; of the protocol's pixels, 1.6% of agentview's and 0.1% of the wrist view's
differ after the reset, 6.3% and 26.7% after one step (reflections in the table; mean absolute
difference under 2.2 of 255; docs/simulator-paths.md). Never the default: a policy trained on the protocol's
frames sees other frames, so a run with ``flat`` is labelled in its config hash and every record.
"""

from __future__ import annotations

SHADINGS = ("protocol", "flat")
DEFAULT_SHADING = "protocol"
_OFF = {"protocol": (), "flat": ("mjRND_REFLECTION", "mjRND_SHADOW")}


def check_shading(shading: str) -> str:
    if shading not in SHADINGS:
        raise ValueError(f"unknown shading {shading!r}; expected one of {', '.join(SHADINGS)} (protocol: the frames "
                         "LIBERO renders; flat: no reflections or shadows, cheaper, other pixels)")
    return shading


def apply_shading(render_context, shading: str) -> None:
    """Set the render context's scene flags for ``shading`` (a hard reset makes a new context,
    so this runs after every reset)."""
    off = _OFF[check_shading(shading)]  # the protocol's: none, the context as robosuite made it
    import mujoco  # the simulator: only where a context exists

    for name in off:
        render_context.scn.flags[getattr(mujoco.mjtRndFlag, name)] = 0
