"""salvo.atomic's figure output: the pixels matplotlib's savefig writes, in smaller files."""

from __future__ import annotations

import io

import numpy as np
import pytest


def _figure():
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6, 3))
    ax, bx = fig.subplots(1, 2)
    x = np.linspace(0.0, 10.0, 200)
    ax.plot(x, np.sin(x), label="sin")
    ax.fill([0, 4, 4], [0, 0, 1], color="gold", alpha=0.6)
    ax.legend(loc="upper left")
    bx.scatter(x[::10], np.cos(x[::10]), s=10, alpha=0.6)
    bx.set_title("θ̇ [deg/s]")
    fig.tight_layout()
    return fig


def test_a_figure_is_written_with_savefigs_pixels_without_alpha(tmp_path):
    from PIL import Image

    from salvo.atomic import PNG_LEVEL, save_figure

    buf = io.BytesIO()
    _figure().savefig(buf, format="png", dpi=110, pil_kwargs={"compress_level": PNG_LEVEL})
    expected = Image.open(buf)
    written = Image.open(save_figure(_figure(), tmp_path / "f.png", dpi=110))
    assert written.mode == "RGB" and expected.mode == "RGBA"
    assert np.array_equal(np.asarray(written.convert("RGBA")), np.asarray(expected))
    assert written.info["dpi"] == pytest.approx((110, 110), abs=0.01)
    assert (tmp_path / "f.png").stat().st_size < buf.getbuffer().nbytes


def test_pixels_with_transparency_keep_their_alpha(tmp_path):
    from PIL import Image

    from salvo.atomic import save_pixels

    rgba = np.zeros((4, 5, 4), dtype=np.uint8)
    rgba[..., 0] = 200
    rgba[..., 3] = 255
    rgba[1, 2, 3] = 17
    again = np.asarray(Image.open(save_pixels(rgba, tmp_path / "p.png", dpi=72)))
    assert again.shape == (4, 5, 4) and np.array_equal(again, rgba)
    rgba[1, 2, 3] = 255
    opaque = np.asarray(Image.open(save_pixels(rgba, tmp_path / "q.png", dpi=72)))
    assert opaque.shape == (4, 5, 3) and np.array_equal(opaque, rgba[..., :3])


@pytest.mark.parametrize("shape", [(1, 1, 3), (7, 13, 3), (5, 2, 4), (64, 33, 4)])
def test_png_bytes_read_back_exactly_with_valid_checksums(shape):
    from PIL import Image

    from salvo.atomic import png_bytes

    pixels = np.random.default_rng(sum(shape)).integers(0, 256, shape, dtype=np.uint8)
    data = png_bytes(pixels, dpi=96)
    Image.open(io.BytesIO(data)).verify()  # every chunk's CRC, the stream complete
    image = Image.open(io.BytesIO(data))
    assert image.mode == ("RGB" if shape[2] == 3 else "RGBA")
    assert np.array_equal(np.asarray(image), pixels)
    assert image.info["dpi"] == pytest.approx((96, 96), abs=0.0127)  # whole pixels per metre
