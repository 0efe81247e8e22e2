"""Image files through OpenImageIO: PNG (8-bit) and OpenEXR (half or float), atomically.

This is the only module of the project that imports OpenImageIO.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

from lw_usd.errors import FileNotFound, LangwidereError, OutputError
from lw_usd.procs import create_temporary

__all__ = ["IMAGE_FORMATS", "write_image", "read_image"]

#: File extensions written and read, and their OpenImageIO format names.
IMAGE_FORMATS = {".png": "png", ".exr": "openexr"}


def write_image(path: str | os.PathLike[str], rgb: np.ndarray, *, exr_type: str = "half") -> Path:
    """Write an RGB image to PNG or EXR, chosen by the extension, atomically.

    The pixels go to a temporary file in the target folder that is renamed into place, so
    the target is either untouched or complete. Identical input gives identical bytes (no
    time stamps or host names are written).

    Parameters
    ----------
    path : path-like
        Ends in ``.png`` (8-bit sRGB-display values) or ``.exr`` (values written as given).
    rgb : (h, w, 3) float in [0, 1] or uint8
        Float values are clipped to [0, 1] for PNG and rounded to the nearest 8-bit level;
        uint8 is written to PNG as is and divided by 255 for EXR.
    exr_type : {"half", "float"}
        Pixel type of EXR files.

    Returns
    -------
    Path
        The written file.

    Raises
    ------
    OutputError
        Unknown extension, missing folder, not writable, or a bad array.
    """
    target = Path(path)
    ext = target.suffix.lower()
    if ext not in IMAGE_FORMATS:
        raise OutputError(
            f"@{target}@: unknown image extension {target.suffix!r}; "
            f"expected one of {', '.join(IMAGE_FORMATS)}"
        )
    if exr_type not in ("half", "float"):
        raise OutputError(f"@{target}@: exr_type must be 'half' or 'float'; got {exr_type!r}")
    pixels = _prepare(target, np.asarray(rgb), ext, exr_type)
    folder = target.parent if str(target.parent) else Path(".")
    if not folder.is_dir():
        raise OutputError(f"@{target}@: folder @{folder}@ does not exist")
    if target.is_dir():
        raise OutputError(f"@{target}@: is a folder, expected an image file path")
    try:
        temp_name = os.fspath(create_temporary(target, ext))
    except OSError as error:
        raise OutputError(f"@{target}@: cannot write to @{folder}@: {error.strerror}") from None
    try:
        _write_oiio(temp_name, pixels, ext, exr_type, target)
        os.replace(temp_name, target)
    except BaseException:
        Path(temp_name).unlink(missing_ok=True)
        raise
    return target


def read_image(path: str | os.PathLike[str]) -> np.ndarray:
    """Read an image file as RGB floats.

    Parameters
    ----------
    path : path-like
        Any format OpenImageIO reads (PNG and EXR are the ones written here).

    Returns
    -------
    (h, w, 3) float32
        8-bit files are scaled to [0, 1]; float files as stored. Grey images are repeated to
        three channels, alpha and extra channels are dropped.

    Raises
    ------
    FileNotFound
        The file does not exist.
    LangwidereError
        OpenImageIO cannot read it.
    """
    source = Path(path)
    if not source.is_file():
        raise FileNotFound(f"@{source}@: image file does not exist")
    image = oiio.ImageInput.open(str(source))
    if image is None:
        raise LangwidereError(f"@{source}@: cannot read image: {oiio.geterror()}")
    try:
        spec = image.spec()
        pixels = image.read_image(0, 0, 0, spec.nchannels, oiio.FLOAT)
    finally:
        image.close()
    if pixels is None:
        raise LangwidereError(f"@{source}@: cannot read image pixels: {oiio.geterror()}")
    pixels = np.asarray(pixels, dtype=np.float32).reshape(spec.height, spec.width, -1)
    if pixels.shape[2] < 3:
        pixels = np.repeat(pixels[:, :, :1], 3, axis=2)
    return np.ascontiguousarray(pixels[:, :, :3])


def _prepare(target: Path, rgb: np.ndarray, ext: str, exr_type: str) -> np.ndarray:
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.shape[0] < 1 or rgb.shape[1] < 1:
        raise OutputError(f"@{target}@: image must be (h, w, 3); got shape {rgb.shape}")
    if rgb.dtype == np.uint8:
        if ext == ".png":
            return np.ascontiguousarray(rgb)
        values = rgb.astype(np.float32) / 255.0
    elif np.issubdtype(rgb.dtype, np.floating):
        if not np.isfinite(rgb).all():
            raise OutputError(f"@{target}@: image has non-finite pixel values")
        values = rgb.astype(np.float32)
        if ext == ".png":
            return np.round(np.clip(values, 0.0, 1.0) * 255.0).astype(np.uint8)
    else:
        raise OutputError(f"@{target}@: image must be float or uint8; got {rgb.dtype}")
    return np.ascontiguousarray(values.astype(np.float16 if exr_type == "half" else np.float32))


def _write_oiio(name: str, pixels: np.ndarray, ext: str, exr_type: str, target: Path) -> None:
    height, width = pixels.shape[:2]
    if ext == ".png":
        spec = oiio.ImageSpec(width, height, 3, oiio.UINT8)
        spec.attribute("png:compressionLevel", 6)
    else:
        spec = oiio.ImageSpec(width, height, 3, oiio.HALF if exr_type == "half" else oiio.FLOAT)
        spec.attribute("compression", "zip")
    out = oiio.ImageOutput.create(name)
    if out is None:
        raise OutputError(f"@{target}@: no image writer: {oiio.geterror()}")
    try:
        if not out.open(name, spec):
            raise OutputError(f"@{target}@: cannot open for writing: {out.geterror()}")
        if not out.write_image(pixels):
            raise OutputError(f"@{target}@: cannot write pixels: {out.geterror()}")
    finally:
        out.close()
