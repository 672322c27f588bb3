"""A ChArUco board: its spec, its printable image, and its pose in a camera image.

The board frame is OpenCV's: origin at the outer corner of the first square (top left of the
printed image), x along the squares' columns, y down the rows, z into the board (away from a
camera that sees the printed side).  Lengths are metres.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import cv2
import numpy as np

MIN_CORNERS = 6  # ChArUco corners a view needs for a pose (PnP on fewer is fragile)


class BoardError(ValueError):
    """A board spec that cannot be, or a view in which the board is not found."""


@dataclass(frozen=True)
class BoardSpec:
    squares_x: int
    squares_y: int
    square_m: float
    marker_m: float
    dictionary: str = "DICT_5X5_100"

    def __post_init__(self) -> None:
        if self.squares_x < 3 or self.squares_y < 3:
            raise BoardError(f"board: need at least 3x3 squares, got {self.squares_x}x{self.squares_y}")
        if not 0 < self.marker_m < self.square_m:
            raise BoardError(f"board: the marker ({self.marker_m} m) must be smaller than the square ({self.square_m} m)")
        if self.square_m > 1.0:
            raise BoardError(f"board: square {self.square_m} m is more than 1 m (lengths are metres)")
        if not hasattr(cv2.aruco, self.dictionary):
            raise BoardError(f"board: unknown ArUco dictionary {self.dictionary!r} (e.g. DICT_5X5_100, DICT_4X4_50)")
        markers = (self.squares_x * self.squares_y) // 2
        size = int(re.search(r"_(\d+)$", self.dictionary).group(1)) if re.search(r"_(\d+)$", self.dictionary) else 0
        if size and markers > size:
            raise BoardError(f"board: {self.squares_x}x{self.squares_y} squares need {markers} markers, "
                             f"{self.dictionary} has {size}")

    @classmethod
    def parse(cls, text: str) -> "BoardSpec":
        """``SXxSY,SQUARE_M,MARKER_M[,DICT]``, e.g. ``7x5,0.04,0.03,DICT_5X5_100``."""
        parts = [part.strip() for part in text.split(",")]
        match = re.fullmatch(r"(\d+)[xX](\d+)", parts[0]) if parts else None
        if match is None or len(parts) not in (3, 4):
            raise BoardError(f"board {text!r}: expected SQUARES_XxSQUARES_Y,SQUARE_M,MARKER_M[,DICTIONARY], "
                             "e.g. 7x5,0.04,0.03,DICT_5X5_100")
        try:
            square, marker = float(parts[1]), float(parts[2])
        except ValueError:
            raise BoardError(f"board {text!r}: square and marker sizes must be numbers (metres)") from None
        dictionary = parts[3].upper() if len(parts) == 4 else "DICT_5X5_100"
        if not dictionary.startswith("DICT_"):
            dictionary = "DICT_" + dictionary
        return cls(int(match.group(1)), int(match.group(2)), square, marker, dictionary)

    def __str__(self) -> str:
        return f"{self.squares_x}x{self.squares_y},{self.square_m:g},{self.marker_m:g},{self.dictionary}"

    @property
    def size_m(self) -> tuple[float, float]:
        return self.squares_x * self.square_m, self.squares_y * self.square_m

    def reference_points(self) -> np.ndarray:
        """Nine points spanning the board (corners, edge middles, centre) in the board frame."""
        width_m, height_m = self.size_m
        return np.array([[x, y, 0.0] for x in (0.0, width_m / 2, width_m) for y in (0.0, height_m / 2, height_m)])

    def cv_board(self) -> cv2.aruco.CharucoBoard:
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard((self.squares_x, self.squares_y), self.square_m, self.marker_m, dictionary)

    def image(self, pixels_per_square: int = 100, margin_squares: float = 0.5) -> np.ndarray:
        """The printable board (grey, uint8) with a white margin of ``margin_squares`` squares."""
        margin = int(round(margin_squares * pixels_per_square))
        size = (self.squares_x * pixels_per_square + 2 * margin, self.squares_y * pixels_per_square + 2 * margin)
        return self.cv_board().generateImage(size, marginSize=margin, borderBits=1)


@dataclass(frozen=True)
class BoardPose:
    camera_T_board: np.ndarray  # 4x4: board frame -> camera optical frame
    reprojection_error_px: float  # RMS over the corners used
    corners: int


def camera_matrix(fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def detect_board(image: np.ndarray, board: BoardSpec, K: np.ndarray, dist: np.ndarray | None = None,
                 name: str = "image") -> BoardPose:
    """The board's pose in ``image`` (BGR or grey); BoardError naming ``name`` when it is not found."""
    grey = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    cv_board = board.cv_board()
    detector = cv2.aruco.CharucoDetector(cv_board)
    corners, ids, _markers, marker_ids = detector.detectBoard(grey)
    found = 0 if ids is None else len(ids)
    if found < MIN_CORNERS:
        markers = 0 if marker_ids is None else len(marker_ids)
        raise BoardError(f"{name}: board {board} not found ({markers} markers, {found} ChArUco corners; "
                         f"need {MIN_CORNERS} corners) — check --board and that the board is in view")
    object_points, image_points = cv_board.matchImagePoints(corners, ids)
    dist = np.zeros(5) if dist is None else np.asarray(dist, dtype=np.float64)
    ok, rvec, tvec = cv2.solvePnP(object_points, image_points, K, dist, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        raise BoardError(f"{name}: the board's pose could not be solved from {found} corners")
    rvec, tvec = cv2.solvePnPRefineLM(object_points, image_points, K, dist, rvec, tvec)
    projected, _ = cv2.projectPoints(object_points, rvec, tvec, K, dist)
    error = float(np.sqrt(np.mean(np.sum((projected.reshape(-1, 2) - image_points.reshape(-1, 2)) ** 2, axis=1))))
    pose = np.eye(4)
    pose[:3, :3] = cv2.Rodrigues(rvec)[0]
    pose[:3, 3] = tvec.ravel()
    if pose[2, 3] <= 0:
        raise BoardError(f"{name}: the board's pose puts it behind the camera (bad intrinsics?)")
    return BoardPose(pose, error, found)
