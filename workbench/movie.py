"""Movies from a run's frame sequence: H.264 MP4 (imageio + imageio-ffmpeg) and a small GIF.

Frames are PNG files named ``frame_NNNNNN.png`` (six digits, from 0) in one folder; they are
read one at a time, so a long run's movie never needs all its frames in memory.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from PIL import Image

FRAME_PATTERN = "frame_{:06d}.png"
FRAME_GLOB = "frame_[0-9][0-9][0-9][0-9][0-9][0-9].png"


def frame_path(frames_dir: str | os.PathLike, index: int) -> Path:
    """The path of frame number ``index`` (>= 0) in ``frames_dir``."""
    if index < 0:
        raise ValueError(f"frame index {index}: must be >= 0")
    return Path(frames_dir) / FRAME_PATTERN.format(index)


def frame_files(frames_dir: str | os.PathLike) -> list[Path]:
    """The frame files in ``frames_dir``, in frame order; ValueError when there are none."""
    files = sorted(Path(frames_dir).glob(FRAME_GLOB))
    if not files:
        raise ValueError(f"{frames_dir}: no frames named {FRAME_PATTERN.format(0)}, ... to make a movie of")
    return files


def _rgb(path: Path) -> np.ndarray:
    """A frame as uint8 (H, W, 3)."""
    with Image.open(path) as image:
        return np.asarray(image.convert("RGB"))


def _even(frame: np.ndarray) -> np.ndarray:
    """``frame`` padded by one repeated edge row / column where H or W is odd (yuv420p needs even)."""
    pad_rows, pad_cols = frame.shape[0] % 2, frame.shape[1] % 2
    if pad_rows or pad_cols:
        frame = np.pad(frame, ((0, pad_rows), (0, pad_cols), (0, 0)), mode="edge")
    return frame


def _partial_path(out_path: Path) -> Path:
    """A temporary name beside ``out_path`` with the same suffix (ffmpeg picks the container by it)."""
    return out_path.with_name(f".{out_path.stem}.partial{out_path.suffix}")


def write_movie(frames_dir: str | os.PathLike, out_path: str | os.PathLike, fps: float = 30) -> Path:
    """Encode the frames of ``frames_dir`` into an H.264 (yuv420p, CRF 23) movie at ``out_path``.

    Frames are streamed to ffmpeg one by one. All must have the size of the first; odd
    heights or widths are padded by one pixel. The file appears under its name only when
    complete. Returns ``out_path``.
    """
    import imageio.v2 as iio2

    files = frame_files(frames_dir)
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    partial = _partial_path(out_path)
    first_shape = None
    try:
        with iio2.get_writer(partial, format="FFMPEG", mode="I", fps=fps, codec="libx264",
                             pixelformat="yuv420p", quality=None, macro_block_size=1,
                             ffmpeg_params=["-crf", "23", "-preset", "veryfast"]) as writer:
            for path in files:
                frame = _rgb(path)
                first_shape = first_shape or frame.shape
                if frame.shape != first_shape:
                    raise ValueError(f"{path}: frame size {frame.shape[1]}x{frame.shape[0]} differs from the "
                                     f"first frame's {first_shape[1]}x{first_shape[0]}")
                writer.append_data(_even(frame))
        os.replace(partial, out_path)
    finally:
        partial.unlink(missing_ok=True)
    return out_path


def write_gif(frames_dir: str | os.PathLike, out_path: str | os.PathLike, scale: float = 0.5,
              fps: float = 10, every: int = 1) -> Path:
    """Write every ``every``-th frame of ``frames_dir``, resized by ``scale``, as a looping GIF.

    Each frame is quantised to its own 256-colour palette. Returns ``out_path``.
    """
    if not 0 < scale <= 1:
        raise ValueError(f"scale {scale}: must be in (0, 1]")
    if every < 1:
        raise ValueError(f"every {every}: must be >= 1")
    files = frame_files(frames_dir)[::every]
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)

    def small(path: Path) -> Image.Image:
        with Image.open(path) as image:
            size = (max(1, round(image.width * scale)), max(1, round(image.height * scale)))
            return image.convert("RGB").resize(size, Image.Resampling.LANCZOS).quantize(colors=256)

    partial = _partial_path(out_path)
    try:
        small(files[0]).save(partial, format="GIF", save_all=True, append_images=(small(p) for p in files[1:]),
                             duration=round(1000 / fps), loop=0)
        os.replace(partial, out_path)
    finally:
        partial.unlink(missing_ok=True)
    return out_path
