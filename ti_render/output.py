"""Frames out of the program: mp4, gif or a folder of PNGs, chosen by the output path."""
import os

import imageio.v2 as imageio
import numpy as np

from ti_sim.cache import written_atomically

VIDEO_EXTENSIONS = (".mp4", ".gif")


class OutputError(ValueError):
    """The output path cannot be used; the message is one sentence."""


def output_kind(path: str) -> str:
    """'mp4', 'gif' or 'png' (a folder: a path without a file extension or ending in '/')."""
    ext = os.path.splitext(path.rstrip("/"))[1].lower()
    if path.endswith("/") or ext == "":
        return "png"
    if ext in VIDEO_EXTENSIONS:
        return ext[1:]
    raise OutputError(f"output {path!r} has extension {ext!r}; use .mp4, .gif or a folder for PNG frames.")


def check_writable(path: str) -> str:
    """Create the folder that will hold the output and check we may write there."""
    kind = output_kind(path)
    folder = path if kind == "png" else (os.path.dirname(os.path.abspath(path)) or ".")
    try:
        os.makedirs(folder, exist_ok=True)
    except OSError as err:
        raise OutputError(f"cannot create the output folder {folder!r} ({err.strerror}); choose a writable path.") from None
    if not os.access(folder, os.W_OK):
        raise OutputError(f"the output folder {folder!r} is not writable; choose a writable path.")
    if kind != "png" and os.path.isdir(path):
        raise OutputError(f"output {path!r} is a folder; give a file name ending in .mp4 or .gif.")
    return kind


class FrameWriter:
    """Appends (H, W, 3) uint8 frames to an mp4, a gif or numbered PNGs. A video is written
    to a temporary file and renamed on close, each PNG likewise: a killed run leaves no torn
    file under the output's name."""

    def __init__(self, path: str, fps: int):
        self.kind = check_writable(path)
        self.path, self.count = path, 0
        self.writer = None
        if self.kind != "png":
            self._atomic = written_atomically(path)
            temp = self._atomic.__enter__()
            if self.kind == "mp4":
                # yuv420p plays everywhere; it needs even sizes, so odd ones are padded by one pixel
                self.writer = imageio.get_writer(temp, fps=fps, codec="libx264", quality=8,
                                                 pixelformat="yuv420p", macro_block_size=2)
            else:
                self.writer = imageio.get_writer(temp, mode="I", duration=1000.0 / fps, loop=0)

    def append(self, rgb8: np.ndarray):
        if self.writer is None:
            with written_atomically(os.path.join(self.path, f"frame_{self.count:05d}.png")) as temp:
                imageio.imwrite(temp, rgb8)
        else:
            self.writer.append_data(rgb8)
        self.count += 1

    def close(self):
        if self.writer is not None:
            self.writer.close()
            self.writer = None
            self._atomic.__exit__(None, None, None)


def check_image_path(path: str) -> None:
    """A single picture (screenshot): .png or .jpg in a writable folder."""
    ext = os.path.splitext(path)[1].lower()
    if ext not in (".png", ".jpg", ".jpeg"):
        raise OutputError(f"screenshot {path!r} must end in .png or .jpg.")
    check_writable(os.path.join(os.path.dirname(os.path.abspath(path)), ""))
