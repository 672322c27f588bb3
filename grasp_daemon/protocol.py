"""The RGB-D frame wire format (docs/protocol.md): encode and decode one Zenoh sample.

Layout of one sample's payload, all integers little-endian::

    bytes 0..3   magic  b"GDF1"
    bytes 4..7   header length L (uint32)
    bytes 8..8+L header, UTF-8 JSON (FrameHeader)
    then         color: height*width*3 bytes, row-major, channel order per color_encoding
    then         depth: height*width uint16 (16UC1, millimetres) or float32 (32FC1, metres)

The payload must end exactly after the depth image.
"""

from __future__ import annotations

import json
import struct

import numpy as np
from pydantic import ValidationError

from grasp_daemon.types import DEPTH_DTYPES, INT64_MAX, Frame, FrameHeader

MAGIC = b"GDF1"
PREFIX = struct.Struct("<4sI")
FRAME_ENCODING = "application/x-grasp-daemon-rgbd"
MAX_HEADER_BYTES = 1 << 20
# 2 MP (2^21 pixels): admits 1920x1080; larger frames cost seconds and gigabytes per frame.
DEFAULT_MAX_FRAME_PIXELS = 1 << 21
# Below this share of measured pixels a frame carries no usable geometry.
DEFAULT_MIN_VALID_DEPTH = 0.05


class FrameError(ValueError):
    """A frame that cannot be used.  ``frame_id`` is set when the header could be read."""

    def __init__(self, problem: str, frame_id: int | None = None):
        self.problem = problem
        self.frame_id = frame_id
        where = f"frame {frame_id}" if frame_id is not None else "frame (id unreadable)"
        super().__init__(f"{where}: {problem}")


def encode_frame(header: FrameHeader, color: np.ndarray, depth: np.ndarray) -> bytes:
    """Serialise one frame.  ``color`` is (H, W, 3) uint8 in the header's channel order;
    ``depth`` is (H, W) uint16 millimetres or float32 metres, matching ``depth_encoding``."""
    shape = (header.height, header.width)
    if color.shape != (*shape, 3) or color.dtype != np.uint8:
        raise ValueError(f"color must be {shape[0]}x{shape[1]}x3 uint8, got {color.shape} {color.dtype}")
    depth_dtype = DEPTH_DTYPES[header.depth_encoding]
    if depth.shape != shape or depth.dtype.kind != depth_dtype.kind or depth.dtype.itemsize != depth_dtype.itemsize:
        raise ValueError(f"depth must be {shape[0]}x{shape[1]} {depth_dtype} for {header.depth_encoding}, got {depth.shape} {depth.dtype}")
    header_bytes = header.model_dump_json(exclude_none=True).encode()
    return b"".join(
        [
            PREFIX.pack(MAGIC, len(header_bytes)),
            header_bytes,
            np.ascontiguousarray(color).tobytes(),
            np.ascontiguousarray(depth, dtype=depth_dtype).tobytes(),
        ]
    )


def _frame_id_of(header_bytes: bytes) -> int | None:
    """The frame id of a header that failed validation, if it has a sane one (for the error report)."""
    try:
        raw = json.loads(header_bytes)
    except (ValueError, RecursionError):  # nesting, huge literals: the strict parser has said why
        return None
    frame_id = raw.get("frame_id") if isinstance(raw, dict) else None
    if isinstance(frame_id, int) and not isinstance(frame_id, bool) and 0 <= frame_id <= INT64_MAX:
        return frame_id
    return None


def describe_validation(error: ValidationError) -> str:
    problems = []
    for item in error.errors():
        field = ".".join(str(part) for part in item["loc"]) or "header"
        message = item["msg"]
        if item["type"] == "json_invalid":
            field, message = "header", f"not valid JSON ({message.removeprefix('Invalid JSON: ')})"
        elif item["type"] == "literal_error" and "encoding" in field:
            message = f"unknown encoding {item['input']!r} ({message})"
        elif item["type"] == "extra_forbidden":
            message = "unknown field"
        elif item["type"] in ("int_type", "float_type", "bool_type", "string_type", "list_type", "dict_type", "model_type"):
            message += f" (got {_short(item.get('input'))}; types are not coerced)"
        problems.append(f"{field}: {message}")
    return "malformed header: " + "; ".join(problems)


def _short(value: object) -> str:
    text = json.dumps(value) if isinstance(value, (str, int, float, bool)) or value is None else type(value).__name__
    return text if len(text) <= 40 else text[:37] + "..."


def decode_header(payload: bytes, max_frame_pixels: int = DEFAULT_MAX_FRAME_PIXELS) -> tuple[FrameHeader, int]:
    """The header of a frame payload and the offset where the images start.

    The JSON is validated strictly (``640`` is an integer, ``"640"`` and ``640.0`` are not;
    NaN/inf and out-of-range numbers are refused), and a frame of more than
    ``max_frame_pixels`` is refused here, before its images are touched.
    """
    if len(payload) < PREFIX.size:
        raise FrameError(f"truncated payload: {len(payload)} bytes, less than the {PREFIX.size}-byte prefix")
    magic, header_length = PREFIX.unpack_from(payload)
    if magic != MAGIC:
        raise FrameError(f"not a grasp-daemon frame: magic {magic!r}, expected {MAGIC!r}")
    if header_length > MAX_HEADER_BYTES:
        raise FrameError(f"header length {header_length} exceeds {MAX_HEADER_BYTES} bytes")
    end = PREFIX.size + header_length
    if len(payload) < end:
        raise FrameError(f"truncated payload: header says {header_length} header bytes, only {len(payload) - PREFIX.size} present")
    header_bytes = payload[PREFIX.size : end]
    try:
        text = header_bytes.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise FrameError(f"malformed header: not UTF-8 ({exc})") from None
    try:
        header = FrameHeader.model_validate_json(text, strict=True)
    except ValidationError as exc:
        raise FrameError(describe_validation(exc), _frame_id_of(header_bytes)) from None
    pixels = header.width * header.height
    if pixels > max_frame_pixels:
        raise FrameError(
            f"frame of {header.width}x{header.height} = {pixels} pixels exceeds max_frame_pixels {max_frame_pixels}",
            header.frame_id,
        )
    return header, end


def decode_frame(
    payload: bytes, min_valid_depth: float = DEFAULT_MIN_VALID_DEPTH, max_frame_pixels: int = DEFAULT_MAX_FRAME_PIXELS
) -> Frame:
    """Parse and check one frame payload.

    Depth follows REP 118 for float images: NaN and ±inf mean "no measurement"
    and, like 0, become 0 (missing).  A frame with fewer than ``min_valid_depth``
    of its pixels measured is refused, as are negative depths.
    """
    header, offset = decode_header(payload, max_frame_pixels)
    color_end = offset + header.color_nbytes
    expected = color_end + header.depth_nbytes
    if len(payload) != expected:
        kind = "truncated payload" if len(payload) < expected else "payload longer than its header says"
        raise FrameError(
            f"{kind}: {len(payload) - offset} image bytes, header implies {header.color_nbytes} color "
            f"({header.width}x{header.height}x3) + {header.depth_nbytes} depth ({header.depth_encoding})",
            header.frame_id,
        )
    color = np.frombuffer(payload, np.uint8, header.color_nbytes, offset).reshape(header.height, header.width, 3)
    if header.color_encoding == "bgr8":
        color = color[:, :, ::-1]
    raw_depth = np.frombuffer(payload, DEPTH_DTYPES[header.depth_encoding], header.width * header.height, color_end)
    return frame_from_images(header, color, raw_depth.reshape(header.height, header.width), min_valid_depth)


def frame_from_images(header: FrameHeader, color_rgb: np.ndarray, raw_depth: np.ndarray,
                      min_valid_depth: float = DEFAULT_MIN_VALID_DEPTH) -> Frame:
    """The checked Frame of decoded images: ``color_rgb`` (H, W, 3) uint8 in RGB order, ``raw_depth``
    (H, W) as the header's depth encoding has it (uint16 mm or float32 m, native byte order).
    Every frame source ends here, so all frames meet the same depth rules."""
    if header.depth_encoding == "16UC1":
        depth = raw_depth.astype(np.float32) * np.float32(0.001)
        not_finite = 0
    else:
        finite = np.isfinite(raw_depth)
        not_finite = int(raw_depth.size - np.count_nonzero(finite))
        if np.any(raw_depth[finite] < 0):
            raise FrameError(f"depth has {int(np.sum(raw_depth[finite] < 0))} negative values", header.frame_id)
        depth = np.where(finite, raw_depth, 0).astype(np.float32)
    valid = int(np.count_nonzero(depth > 0))
    if valid < min_valid_depth * depth.size:
        raise FrameError(
            f"depth has only {valid} of {depth.size} pixels measured "
            f"({not_finite} NaN/inf, {depth.size - valid - not_finite} zero); need {min_valid_depth:.0%}",
            header.frame_id,
        )
    return Frame(header=header, color=np.ascontiguousarray(color_rgb), depth=depth)
