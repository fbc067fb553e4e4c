"""The dataset's file encodings: 16-bit PNG with ``sBIT`` (MSB-aligned DN), single-channel float
OpenEXR radiance, deterministic ``.npz`` ground truth. docs/dataset.md ("PNG layout", "Ground truth")
describes what each file holds.
"""
from __future__ import annotations

import io
import math
import os
import struct
import tempfile
import zipfile
import zlib
from pathlib import Path

import cv2
import numpy as np
import OpenEXR

from bsl_dataset.errors import DatasetError, read_bytes

__all__ = [
    "EXR_RADIANCE_UNITS",
    "decode_png16",
    "encode_exr",
    "encode_npz",
    "encode_png16",
    "exr_attributes",
    "png_significant_bits",
    "read_exr",
    "read_exr_attributes",
]


def _png_chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def encode_png16(dn: np.ndarray, bit_depth: int | None = None) -> bytes:
    """Encode a single-channel image of digital numbers as a 16-bit PNG.

    The PNG specification's layout (section 12.5, "sample depth rescaling"): the
    ``bit_depth`` significant bits are the sample's *top* bits and ``sBIT`` says how
    many there are. So the file holds ``dn << (16 - bit_depth)`` (MSB-aligned, as a
    camera's Mono12-in-16 pixel format), viewers show the full range, and a reader
    that honours ``sBIT`` (pypng ``asDirect()``, :func:`decode_png16`) gets the DN back;
    a raw 16-bit read (OpenCV ``IMREAD_UNCHANGED``) gets ``dn << (16 - bit_depth)``.

    Parameters
    ----------
    dn : numpy.ndarray, shape (H, W), uint16
        Digital numbers.
    bit_depth : int, optional
        The sensor's ADC bits (1..16): the samples are shifted left by
        ``16 - bit_depth`` and ``bit_depth`` is written as the ``sBIT`` chunk.
        Every DN must be below ``2**bit_depth``. Without it the DN are stored as
        they are, with no ``sBIT`` (all 16 bits significant).

    Returns
    -------
    bytes
        PNG file contents (lossless, deterministic).
    """
    if not isinstance(dn, np.ndarray) or dn.dtype != np.uint16 or dn.ndim != 2:
        raise ValueError(f"encode_png16 needs a uint16 (H, W) array, got {getattr(dn, 'dtype', type(dn))} "
                         f"shape {getattr(dn, 'shape', None)}")
    shift = 0
    if bit_depth is not None:
        if isinstance(bit_depth, bool) or not isinstance(bit_depth, (int, np.integer)) or not 1 <= bit_depth <= 16:
            raise ValueError(f"encode_png16: bit_depth: expected an integer 1..16, got {bit_depth!r}")
        if dn.size and int(dn.max()) >= 1 << int(bit_depth):
            raise ValueError(f"encode_png16: DN {int(dn.max())} does not fit in bit_depth {bit_depth}")
        shift = 16 - int(bit_depth)
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(dn << np.uint16(shift) if shift else dn))
    if not ok:
        raise DatasetError("OpenCV failed to encode a PNG")
    data = buf.tobytes()
    if bit_depth is None:
        return data
    # sBIT goes before IDAT (PNG spec 11.3.3.4); right after IHDR (8-byte signature + 25-byte IHDR chunk)
    ihdr_end = 8 + 8 + struct.unpack(">I", data[8:12])[0] + 4
    return data[:ihdr_end] + _png_chunk(b"sBIT", bytes([int(bit_depth)])) + data[ihdr_end:]


def png_significant_bits(data: bytes) -> int | None:
    """The ``sBIT`` of a greyscale PNG (its bytes): significant bits per sample, None without the chunk
    (or for a file that is not a PNG: the decoder says so)."""
    pos = 8
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        return None
    while pos + 8 <= len(data):
        length = struct.unpack(">I", data[pos:pos + 4])[0]
        kind = data[pos + 4:pos + 8]
        if kind == b"sBIT" and length >= 1 and pos + 9 <= len(data):
            return data[pos + 8]
        if kind in (b"IDAT", b"IEND"):  # sBIT comes before the image data
            return None
        pos += 12 + length
    return None


def decode_png16(path, msb_aligned: bool = True) -> np.ndarray:
    """Read a 16-bit single-channel PNG as digital numbers.

    Parameters
    ----------
    path : str or os.PathLike
        PNG file.
    msb_aligned : bool
        True (the layout :func:`encode_png16` writes, the PNG specification's):
        a file with ``sBIT`` = b < 16 holds ``DN << (16 - b)``; the DN are returned
        (shifted back). False: the samples are returned as stored, ``sBIT`` ignored
        (datasets of format ``bsl-dataset/1``, which stored 12-bit DN unshifted).

    Returns
    -------
    numpy.ndarray, shape (H, W), uint16
        DN (0 .. 2**b - 1).

    Raises
    ------
    DatasetError
        If the file is missing, not a decodable image, not 16-bit single channel,
        or (``msb_aligned``) has samples whose bits below its ``sBIT`` are set (an
        unshifted ``bsl-dataset/1`` file: read it with ``open_dataset``).
    """
    raw = read_bytes(path, "image")
    img = cv2.imdecode(np.frombuffer(raw, dtype=np.uint8), cv2.IMREAD_UNCHANGED) if raw else None
    if img is None:
        raise DatasetError(f"image {path} is corrupt or not a PNG")
    if img.dtype != np.uint16 or img.ndim != 2:
        chans = 1 if img.ndim == 2 else img.shape[2]
        raise DatasetError(f"image {path} is {img.dtype} with {chans} channel(s); expected 16-bit single channel")
    bits = png_significant_bits(raw) if msb_aligned else None
    if bits is None or not 1 <= bits < 16:
        return img
    shift = np.uint16(16 - bits)
    if np.any(img & np.uint16((1 << int(shift)) - 1)):
        raise DatasetError(f"image {path}: its sBIT says {bits} significant bits but the low {int(shift)} bits are "
                           f"set: the DN are stored unshifted (a bsl-dataset/1 file); read it through open_dataset, "
                           f"or with decode_png16(path, msb_aligned=False)")
    return img >> shift


def encode_exr(radiance: np.ndarray, attributes: dict | None = None) -> bytes:
    """Encode a float image as a single-channel ("Y", FLOAT) OpenEXR file.

    Parameters
    ----------
    radiance : numpy.ndarray, shape (H, W), float32
        Values are stored as 32-bit floats, losslessly (ZIP compression);
        other float dtypes are cast to float32 first.
    attributes : dict of str -> str or float, optional
        Header attributes (e.g. :func:`exr_attributes`: ``units``, ``frame``, the
        standard ``expTime`` and ``aperture``); floats are stored as EXR float (32 bit).

    Returns
    -------
    bytes
        EXR file contents.
    """
    a = np.asarray(radiance)
    if a.ndim != 2 or not np.issubdtype(a.dtype, np.floating):
        raise ValueError(f"encode_exr needs a float (H, W) array, got {a.dtype} shape {a.shape}")
    a = np.ascontiguousarray(a, dtype=np.float32)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    for key, value in (attributes or {}).items():
        if not isinstance(key, str) or not key.isidentifier() or key in header or key in _EXR_RESERVED:
            raise ValueError(f"encode_exr: attribute name {key!r}: expected an identifier other than the "
                             f"required EXR attributes")
        if isinstance(value, str):
            header[key] = value
        elif isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool) \
                and math.isfinite(float(value)):
            header[key] = float(value)
        else:
            raise ValueError(f"encode_exr: attribute {key!r}: expected a string or a finite number, got {value!r}")
    with tempfile.TemporaryDirectory(prefix="bsl-exr-") as d:
        tmp = os.path.join(d, "image.exr")
        with OpenEXR.File(header, {"Y": a}) as f:
            f.write(tmp)
        return Path(tmp).read_bytes()


_EXR_RESERVED = {"channels", "dataWindow", "displayWindow", "lineOrder", "pixelAspectRatio",
                 "screenWindowCenter", "screenWindowWidth", "tiles", "chunkCount", "name", "version"}
EXR_RADIANCE_UNITS = "W m^-2 sr^-1"
"""The ``units`` attribute of every radiance EXR the renderer writes."""


def exr_attributes(camera: str, exposure_s: float, f_number: float, wavelength_nm: float) -> dict:
    """Header attributes of a rendered radiance EXR: ``units`` (:data:`EXR_RADIANCE_UNITS`,
    radiance reaching the lens), ``frame`` (the camera: ``L`` or ``R``, OpenCV axes, pixel
    centres at integer coordinates), the standard ``expTime`` (s) and ``aperture`` (f-number)
    of the sensor, and ``wavelength_nm``."""
    return {"units": EXR_RADIANCE_UNITS,
            "frame": f"{camera} (camera frame, OpenCV axes x right, y down, z forward; pixel (0, 0) centre "
                     f"of the top-left pixel)",
            "expTime": float(exposure_s), "aperture": float(f_number), "wavelength_nm": float(wavelength_nm)}


def read_exr_attributes(path) -> dict:
    """The non-structural header attributes of an OpenEXR file (str / float values), e.g. ``units``."""
    path = Path(path)
    try:
        with OpenEXR.File(str(path), header_only=True) as f:
            h = dict(f.header())
    except Exception as exc:
        raise DatasetError(f"EXR file {path} is corrupt or unreadable: {exc}") from None
    return {k: v for k, v in h.items() if k not in _EXR_RESERVED and k not in ("compression", "type")}


def read_exr(path) -> np.ndarray:
    """Read the "Y" channel of a single-channel OpenEXR file.

    Returns
    -------
    numpy.ndarray, shape (H, W), float32

    Raises
    ------
    DatasetError
        If the file is missing, corrupt, or has no single "Y" channel.
    """
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"EXR file {path} does not exist")
    try:
        with OpenEXR.File(str(path)) as f:
            channels = f.channels()
            if "Y" not in channels:
                raise DatasetError(f"EXR file {path} has channels {sorted(channels)}; expected one named 'Y'")
            px = np.array(channels["Y"].pixels, dtype=np.float32, copy=True)
    except DatasetError:
        raise
    except Exception as exc:  # OpenEXR raises plain RuntimeError/IOError on bad files
        raise DatasetError(f"EXR file {path} is corrupt or unreadable: {str(exc).splitlines()[0] if str(exc) else exc!r}") from None
    if px.ndim != 2:
        raise DatasetError(f"EXR file {path} channel 'Y' has shape {px.shape}; expected (H, W)")
    return px


def encode_npz(**arrays) -> bytes:
    """Encode arrays as a compressed ``.npz`` (readable by ``numpy.load``).

    Unlike ``numpy.savez_compressed`` the zip entries carry a fixed
    timestamp, so the same arrays always give the same bytes.

    Parameters
    ----------
    **arrays : array_like
        Name -> array; stored in the order given. Object arrays are refused.

    Returns
    -------
    bytes
    """
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name, arr in arrays.items():
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            with zf.open(info, "w", force_zip64=True) as f:
                np.lib.format.write_array(f, np.asanyarray(arr), allow_pickle=False)
    return buf.getvalue()

