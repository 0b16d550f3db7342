"""Off-screen drawing of frames (Pillow) and their encoding to MP4 (imageio-ffmpeg).

The renderer reads :class:`~rink_sim.sim.frames.TraceFrame` snapshots; the world never imports it.
``Renderer`` and ``RenderOptions`` are imported on first use, so a process that only encodes
(``run`` draws in a second process, :mod:`rink_sim.render.drawproc`) does not load the drawing.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from rink_sim.render.options import RenderOptions
    from rink_sim.render.renderer import Renderer

__all__ = ["RenderOptions", "Renderer"]


def __getattr__(name: str) -> Any:
    if name == "Renderer":
        from rink_sim.render.renderer import Renderer

        return Renderer
    if name == "RenderOptions":
        from rink_sim.render.options import RenderOptions

        return RenderOptions
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
