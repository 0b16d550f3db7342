"""The drawing process: ``python -m rink_sim.render.drawworker RING CTRL ACK VIDEO``.

Started by :class:`rink_sim.render.drawproc.DrawProcess`, never by hand. It reads the frames
of a run from the feed (:func:`rink_sim.render.feed.read_feed`: the shared ring ``RING``, the
control pipe ``CTRL``, the acknowledgement pipe ``ACK``), draws each with a
:class:`~rink_sim.render.renderer.Renderer` built from the first object sent (the set-up: the
renderer's arguments, the frame rate, the frame size the parent's ffmpeg expects, and the
snapshot frame and its temporary PNG, if any) and writes it into ffmpeg's stdin, the file
descriptor ``VIDEO`` (:class:`~rink_sim.render.pipe.FramePipe`, as in one process).

Exit status: 0 when every frame is written and ffmpeg's stdin is closed; 1 on an error, with one
line on stderr; 3 when the parent went away without ending the stream. Ctrl-C is the parent's to
handle (it kills this process); SIGTERM ends it at once.
"""

from __future__ import annotations

import contextlib
import queue
import sys
import threading
from typing import Any

FFMPEG_STOPPED = "ffmpeg stopped reading"
"""How this process's error line begins its detail when ffmpeg stopped taking frames: ffmpeg's
failure is then the first cause, any other error line is (and makes ffmpeg fail on the frame it
left unfinished)."""


def draw(ring: int, ctrl: int, ack: int, video: int) -> int:
    """Draw every frame of the feed into ffmpeg's stdin ``video``; the exit status."""
    from PIL import Image

    from rink_sim.numbastart import no_scipy
    from rink_sim.render import heat, yuv
    from rink_sim.render.feed import read_feed
    from rink_sim.render.pipe import FramePipe
    from rink_sim.render.renderer import Renderer

    with no_scipy():  # numba and the kernels load while the parent builds the defence
        heat._kernel()
        yuv.kernel()
    frames = read_feed(ring, ctrl, ack)
    setup: dict[str, Any] = next(frames)
    renderer = Renderer(**setup["renderer"])
    if tuple(renderer.size) != tuple(setup["size"]):
        raise ValueError(f"frames of {renderer.size}; ffmpeg expects {tuple(setup['size'])}")
    snap_frame, snap_path = setup.get("snapshot") or (None, None)
    history = renderer.trail_history(float(setup["fps"]))
    with open(video, "wb", closefd=True) as stream:
        writer = FrameWriter(FramePipe(stream))
        writer.start()
        try:
            for message in frames:
                # a frame, or a frame and its heatmap's cells (DrawProcess.send)
                fr, cells = message if isinstance(message, tuple) else (message, None)
                image = renderer.render_image(fr, history, cells)
                writer.put(fr.frame, image)
                if snap_path is not None and fr.frame == snap_frame:
                    import numpy as np

                    # as rink_sim.render.video.write_png writes it (the parent renames it)
                    Image.fromarray(np.asarray(image), "RGB").save(snap_path, format="PNG",
                                                                   optimize=True)
                history.append(fr)
        finally:
            writer.finish()
    return 0


class FrameWriter(threading.Thread):
    """Converts the drawn frames to yuv420p and writes them into ffmpeg's stdin on a thread of
    its own (:class:`~rink_sim.render.pipe.FramePipe`), so that the drawing of the next frame
    goes on meanwhile: the conversion (~1 ms a frame) and the splicing release the GIL, and the
    drawing is the run's critical path. At most :data:`QUEUED` frames wait for it.

    :meth:`put` and :meth:`finish` raise what failed on the thread (ffmpeg gone: an OSError
    whose text begins with :data:`FFMPEG_STOPPED`).
    """

    QUEUED = 3

    def __init__(self, pipe: Any) -> None:
        super().__init__(name="frames-to-ffmpeg", daemon=True)
        self.pipe = pipe
        self._queue: queue.Queue[tuple[int, Any] | None] = queue.Queue(self.QUEUED)
        self.error: BaseException | None = None

    def run(self) -> None:
        try:
            while (item := self._queue.get()) is not None:
                frame, image = item
                try:
                    self.pipe.write_image(image)
                except OSError as e:
                    raise OSError(f"{FFMPEG_STOPPED} at frame {frame} ({e.strerror or e})"
                                  ) from e
            self.pipe.flush()
        except BaseException as e:
            self.error = e

    def put(self, frame: int, image: Any) -> None:
        """Queue drawn ``image`` (frame index ``frame``); waits while :data:`QUEUED` wait."""
        self._put((frame, image))

    def finish(self) -> None:
        """Write what is queued, flush the pipe and end the thread; raise its error."""
        if self.is_alive():
            with contextlib.suppress(BaseException):  # the error below says why
                self._put(None)
            self.join()
        if self.error is not None:
            raise self.error

    def _put(self, item: tuple[int, Any] | None) -> None:
        while True:
            if self.error is not None or not self.is_alive():
                self.join()
                raise self.error or RuntimeError("the frame writer's thread has ended")
            with contextlib.suppress(queue.Full):
                self._queue.put(item, timeout=0.05)
                return


def main(argv: list[str]) -> int:
    from rink_sim.interrupts import worker_init

    worker_init()
    from rink_sim.render.feed import child_status

    def body() -> int:
        ring, ctrl, ack, video = (int(a) for a in argv)
        return draw(ring, ctrl, ack, video)
    return child_status(body)


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
