"""Calibration boards (ChArUco, checkerboard) made with OpenCV's aruco module.

Board frame B (the frame of OpenCV's board object points): origin at the
board's top-left outer corner as printed, x along the columns, y along the
rows, z = x cross y, pointing *into* the board: the printed face looks along
-z. Board corners are ``(x, y, 0)`` in metres. The board target's mesh is the
rectangle [0, W] x [0, H] in B with UVs so the printed texture shows the
board exactly as ``cv2.aruco`` draws it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def aruco_dictionary(name: str):
    import cv2

    if not hasattr(cv2.aruco, name):
        raise ValueError(f"unknown aruco dictionary {name!r} (e.g. DICT_5X5_100)")
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))


@dataclass(frozen=True)
class Board:
    """A planar calibration board.

    pattern : 'charuco' or 'checkerboard'.
    squares : (columns, rows) of squares.
    square_m, marker_m : square side and (ChArUco) marker side, m.
    dictionary : aruco dictionary name (ChArUco).
    """

    pattern: str
    squares: tuple[int, int]
    square_m: float
    marker_m: float | None = None
    dictionary: str = "DICT_5X5_100"

    @property
    def size_m(self) -> tuple[float, float]:
        return self.squares[0] * self.square_m, self.squares[1] * self.square_m

    def cv_board(self):
        """The cv2.aruco.CharucoBoard (ChArUco only)."""
        import cv2

        if self.pattern != "charuco":
            raise ValueError("cv_board() is for ChArUco boards")
        return cv2.aruco.CharucoBoard(tuple(self.squares), self.square_m, self.marker_m,
                                      aruco_dictionary(self.dictionary))

    def corners_B(self) -> np.ndarray:
        """(N, 3) inner chessboard corners in B, in OpenCV's order (ids 0..N-1)."""
        cols, rows = self.squares
        j, i = np.meshgrid(np.arange(1, rows), np.arange(1, cols), indexing="ij")
        return np.stack([i.ravel() * self.square_m, j.ravel() * self.square_m, np.zeros(i.size)], axis=1)

    def texture(self, px_per_square: int = 128) -> np.ndarray:
        """uint8 (rows*px, cols*px) image of the printed board (white 255, black 0)."""
        cols, rows = self.squares
        size = (cols * px_per_square, rows * px_per_square)
        if self.pattern == "charuco":
            return self.cv_board().generateImage(size, marginSize=0, borderBits=1)
        y, x = np.mgrid[0:size[1], 0:size[0]] // px_per_square
        return np.where((x + y) % 2 == 0, 0, 255).astype(np.uint8)

    def mesh_B(self):
        """(vertices (4,3) in B, faces (2,3), uv (4,2)) of the board rectangle;
        uv (0,0) is the texture's bottom-left (Mitsuba convention: v up)."""
        W, H = self.size_m
        v = np.array([[0, 0, 0], [W, 0, 0], [W, H, 0], [0, H, 0]], float)
        uv = np.array([[0, 1], [1, 1], [1, 0], [0, 0]], float)
        f = np.array([[0, 2, 1], [0, 3, 2]])  # normal -z: towards the viewer of the printed face
        return v, f, uv


def random_board_poses(board: Board, K: np.ndarray, width: int, height: int, count: int, seed: int,
                       distance_range_m=(0.5, 1.2), max_tilt_deg: float = 40.0, n_water: float = 1.0) -> np.ndarray:
    """(count, 4, 4) poses T_L_B that keep the whole board inside the left
    view (pinhole with focal length scaled by ``n_water`` as a margin) and tilt
    it by up to ``max_tilt_deg`` about a random in-plane axis; seeded.

    The board centre is placed at a random image position and distance; its
    printed face looks back at the camera before tilting."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    W, H = board.size_m
    out = []
    tries = 0
    f = K[0, 0] * n_water
    while len(out) < count:
        tries += 1
        if tries > 1000 * count:
            raise ValueError("cannot place the board inside the view; use a smaller board or larger distances")
        z = rng.uniform(*distance_range_m)
        u = rng.uniform(0.2, 0.8) * width
        v = rng.uniform(0.2, 0.8) * height
        c = np.array([(u - K[0, 2]) / f * z, (v - K[1, 2]) / f * z, z])
        axis = rng.normal(size=3)
        axis[2] = 0
        axis /= np.linalg.norm(axis)
        tilt = np.deg2rad(rng.uniform(10.0, max_tilt_deg))
        spin = rng.uniform(-np.pi / 8, np.pi / 8)
        R = Rotation.from_rotvec(axis * tilt).as_matrix() @ Rotation.from_rotvec([0, 0, spin]).as_matrix()
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = c - R @ np.array([W / 2, H / 2, 0])
        corners = (T[:3, :3] @ np.array([[0, 0, 0], [W, 0, 0], [W, H, 0], [0, H, 0]], float).T).T + T[:3, 3]
        if np.any(corners[:, 2] < 0.1):
            continue
        uu = f * corners[:, 0] / corners[:, 2] + K[0, 2]
        vv = f * corners[:, 1] / corners[:, 2] + K[1, 2]
        if uu.min() < 0.05 * width or uu.max() > 0.95 * width or vv.min() < 0.05 * height or vv.max() > 0.95 * height:
            continue
        out.append(T)
    return np.array(out)
