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


def save_figure(fig, path: Path, **savefig_options) -> Path:
    """A matplotlib figure as a PNG, written atomically (rendered in memory, then renamed)."""
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", pil_kwargs={"compress_level": PNG_LEVEL}, **savefig_options)
    write_atomic(path, buf.getvalue())
    return Path(path)


def save_pixels(rgba, path: Path, dpi: float) -> Path:
    """An (H, W, 4) uint8 image (a drawn Agg canvas' buffer) as a PNG, written atomically
    as `save_figure` writes a figure without metadata: Pillow, `PNG_LEVEL`, the resolution."""
    import io

    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(rgba, "RGBA").save(buf, format="png", compress_level=PNG_LEVEL,
                                       dpi=(dpi, dpi))
    write_atomic(path, buf.getvalue())
    return Path(path)
