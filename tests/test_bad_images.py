"""A damaged keyframe image is a one-line message naming the file, never a traceback, and
nothing is written."""

from __future__ import annotations

import io
import zlib
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner


def _photo() -> Image.Image:
    rng = np.random.default_rng(0)
    return Image.fromarray(rng.integers(0, 255, size=(96, 64, 3), dtype=np.uint8))


def truncated_jpeg(path: Path) -> Path:
    buf = io.BytesIO()
    _photo().save(buf, format="JPEG", quality=90)
    path.write_bytes(buf.getvalue()[: len(buf.getvalue()) // 2])
    return path


def png_with_bad_crc(path: Path) -> Path:
    buf = io.BytesIO()
    _photo().save(buf, format="PNG")
    data = bytearray(buf.getvalue())
    at = data.index(b"IDAT")
    length = int.from_bytes(data[at - 4 : at], "big")
    crc = at + 4 + length
    assert int.from_bytes(data[crc : crc + 4], "big") == zlib.crc32(data[at : crc])  # the chunk's real checksum ...
    data[crc] ^= 0xFF  # ... broken
    path.write_bytes(bytes(data))
    return path


def empty_image(path: Path) -> Path:
    path.write_bytes(b"")
    return path


@pytest.mark.parametrize("make", [truncated_jpeg, png_with_bad_crc, empty_image], ids=["truncated-jpeg", "bad-crc-png", "zero-bytes"])
def test_a_damaged_keyframe_image_is_one_line_naming_the_file(make, tmp_path: Path) -> None:
    from ikmo.cli import app

    image = make(tmp_path / ("broken.png" if make is png_with_bad_crc else "broken.jpg"))
    out = tmp_path / "spec.json"
    result = CliRunner().invoke(app, ["plan", "--text", "a person walks forward", "--keyframe", f"{image}@10", "-o", str(out)])
    assert result.exit_code in (1, 2), result.output
    assert result.exception is None or isinstance(result.exception, SystemExit)
    message = " ".join(result.output.split())
    assert image.name in message and "Traceback" not in result.output
    assert len([line for line in result.output.splitlines() if line.strip()]) <= 2  # one message (rich may wrap it once)
    assert not out.exists() and list(tmp_path.iterdir()) == [image]
