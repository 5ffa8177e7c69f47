"""Atomic file output: an interrupted run leaves the old file or the new one, never half."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def write_atomic(path: Path, data: bytes | str) -> None:
    """Write via a temporary file in the same folder and rename: old or new, never half."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    raw = data.encode("utf-8") if isinstance(data, str) else data
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(raw)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


#: zlib level of the PNGs written, not Pillow's 6: paper_strike's four figures drew in
#: 0.61 s instead of 0.70 s, for files 14 % larger (measured)
PNG_LEVEL = 1


def save_figure(fig, path: Path, dpi: float) -> Path:
    """A matplotlib figure drawn at dpi on its Agg canvas (the figure keeps that dpi) and
    written by `save_pixels`: the pixels savefig would write."""
    import numpy as np
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = fig.canvas if isinstance(fig.canvas, FigureCanvasAgg) else FigureCanvasAgg(fig)
    fig.set_dpi(dpi)
    canvas.draw()
    return save_pixels(np.asarray(canvas.buffer_rgba()), path, dpi)


def save_pixels(rgba, path: Path, dpi: float) -> Path:
    """An (H, W, 4) uint8 image (a drawn Agg canvas' buffer) as a PNG written atomically,
    without metadata: Pillow, `PNG_LEVEL`, the resolution. An opaque image (every figure
    here) goes without its alpha channel: the same pixels, files 8-12 % smaller and the four
    figures of a plan 7 % less CPU (paper_strike, alternating in one process, measured)."""
    import io

    import numpy as np
    from PIL import Image

    rgba = np.asarray(rgba)
    opaque = bool((rgba[..., 3] == 255).all())
    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(rgba[..., :3]) if opaque else rgba).save(
        buf, format="png", compress_level=PNG_LEVEL, dpi=(dpi, dpi))
    write_atomic(path, buf.getvalue())
    return Path(path)
