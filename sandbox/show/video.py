"""Headless video: frames drawn by :mod:`sandbox.show.render` streamed to ffmpeg (imageio-ffmpeg) or to PNGs.

``render_video(scenes, out, fps, size, speed, view)`` shakes one or more experiments side by side
and writes frame k at simulation time ``k·speed/fps`` (its step index computed from k, so frame
times never drift). ``out`` ending in ``.mp4`` or ``.gif`` gives a video, anything else a directory
of numbered PNG frames. Frames go to the encoder one at a time, never collected in memory; the
video is written to a temporary name and renamed when complete, so a failed render leaves
nothing half-written. No window and no display: only pygame Surfaces.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

import pygame  # noqa: E402

from ..core.errors import NumericalError  # noqa: E402
from ..core.experiment import Experiment  # noqa: E402
from ..core.progress import Progress  # noqa: E402
from .render import Renderer, frame_bytes  # noqa: E402

VIDEO_SUFFIXES = (".mp4", ".gif")


class FrameSink:
    """Where frames go: an ffmpeg process (mp4/gif) or a directory of PNGs."""

    def __init__(self, out: Path, size: tuple[int, int], fps: float):
        self.out = Path(out)
        self.size = size
        self.fps = fps
        self.frames = 0
        self.kind = self.out.suffix.lower() if self.out.suffix.lower() in VIDEO_SUFFIXES else "png"
        self._writer = None
        if self.kind == "png":
            self.out.mkdir(parents=True, exist_ok=True)
            return
        import imageio_ffmpeg

        self.out.parent.mkdir(parents=True, exist_ok=True)
        self.partial = self.out.with_name(f".{self.out.stem}.partial{self.out.suffix}")
        if self.kind == ".mp4":
            self._writer = imageio_ffmpeg.write_frames(
                str(self.partial), size, fps=fps, codec="libx264", pix_fmt_out="yuv420p", quality=None,
                macro_block_size=1, output_params=["-crf", "26", "-preset", "veryfast", "-movflags", "+faststart"],
                ffmpeg_log_level="error")
        else:  # one-pass palette so the GIF keeps its colours
            self._writer = imageio_ffmpeg.write_frames(
                str(self.partial), size, fps=fps, codec="gif", pix_fmt_out="rgb8", quality=None,
                macro_block_size=1, output_params=["-filter_complex", "split[a][b];[a]palettegen[p];[b][p]paletteuse",
                                                   "-f", "gif"], ffmpeg_log_level="error")
        self._writer.send(None)  # start ffmpeg

    def write(self, surface: pygame.Surface) -> None:
        if self.kind == "png":
            pygame.image.save(surface, str(self.out / f"frame_{self.frames:06d}.png"))
        else:
            self._writer.send(frame_bytes(surface))
        self.frames += 1

    def close(self, keep: bool = True) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None
            if keep:
                os.replace(self.partial, self.out)
            elif self.partial.exists():
                self.partial.unlink()


def render_video(experiments: list[Experiment], labels: list[str], out: Path, fps: float = 30.0,
                 size: tuple[int, int] = (1280, 720), speed: float = 1.0, view: str = "lab",
                 duration_s: float | None = None, progress: bool = True, trail: bool = True, hud: bool = True,
                 plot: bool = True) -> dict:
    """Render experiments side by side until all are done (or ``duration_s``); returns timing figures."""
    panels = len(experiments)
    panel_w = size[0] // panels
    surface = pygame.Surface(size)
    renderers = [Renderer(exp, (panel_w, size[1]), view=view, trail=trail, hud=hud, plot=plot, label=label)
                 for exp, label in zip(experiments, labels)]
    dt = experiments[0].world.dt
    limit = duration_s if duration_s is not None else max(exp.scene.duration_s for exp in experiments)
    total_frames = int(limit / speed * fps) + 1
    sink = FrameSink(out, size, fps)
    bar = Progress(total_frames, f"render {out.name}", enabled=progress)
    draw_time = 0.0
    error: NumericalError | None = None
    start = time.perf_counter()
    try:
        for frame in range(total_frames):
            target_step = int(round(frame * speed / fps / dt))  # exact frame time from the frame index
            for exp in experiments:
                if not exp.done:
                    exp.advance_to(target_step)
            tick = time.perf_counter()
            for index, renderer in enumerate(renderers):
                renderer.draw(surface, (index * panel_w, 0))
            if panels > 1:
                for index in range(1, panels):
                    pygame.draw.line(surface, (60, 60, 70), (index * panel_w, 0), (index * panel_w, size[1]), 2)
            draw_time += time.perf_counter() - tick
            sink.write(surface)
            bar.update(frame + 1, f"frame {frame + 1}/{total_frames}")
            if all(exp.done for exp in experiments) and frame * speed / fps >= max(exp.world.time_s for exp in experiments):
                break
    except NumericalError as exc:
        error = exc
    except BaseException:
        sink.close(keep=False)
        raise
    finally:
        bar.close()
    sink.close(keep=True)
    wall = time.perf_counter() - start
    figures = {"frames": sink.frames, "fps": fps, "size": list(size), "speed": speed, "wall_time_s": wall,
               "draw_ms_per_frame": 1e3 * draw_time / max(sink.frames, 1),
               "sim_time_s": max(exp.world.time_s for exp in experiments), "out": str(out)}
    if error is not None:
        raise NumericalError(str(error), {**error.diagnostics, "render": figures})
    return figures
