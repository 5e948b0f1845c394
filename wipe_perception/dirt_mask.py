"""The dirt mask of paper §VI: colour filtering of the camera image, projected onto the table.

Step 1 of the paper's pipeline (§III, Fig. 2) for spills and crumbs: pixels whose HSV colour lies
in one of the dirt colour ranges are back-projected through the depth image and the camera
intrinsics, moved into the ``table`` frame with the camera pose, and rasterised into the 64×64
table-frame mask of DESIGN.md (pixel (r, c) covers x ∈ [c·w̄/64, (c+1)·w̄/64), y ∈ [r·h̄/64, ...);
255 = dirty). Because colour filtering gives a sparse set of particles, the mask is inflated by
two pixels before it reaches the RL policy (§VI, "we inflate the detected particles by two pixels").

Conventions: colour ranges use OpenCV's 8-bit HSV (H ∈ [0, 179], S, V ∈ [0, 255]), one range
being ``(h_lo, s_lo, v_lo, h_hi, s_hi, v_hi)``; a range with ``h_lo > h_hi`` wraps through red.
Depth is the z-depth in metres of REP 118 (32FC1; 0, NaN or inf = no return). The camera frame
is the optical frame (z forward, x right, y down). Pure numpy / OpenCV: no ROS here.
"""

from __future__ import annotations

import cv2
import numpy as np

MASK_SHAPE = (64, 64)


def hsv_ranges_from_flat(flat) -> np.ndarray:
    """Reshape a flat list of 6·k numbers (a ROS double-array parameter) into (k, 6) ranges."""
    arr = np.asarray(flat, dtype=float).reshape(-1)
    if arr.size % 6 or not np.all(np.isfinite(arr)):
        raise ValueError(f"HSV ranges need 6 finite numbers per range, got {arr.size} values")
    ranges = arr.reshape(-1, 6)
    if np.any(ranges < 0) or np.any(ranges[:, [0, 3]] > 179) or np.any(ranges[:, [1, 2, 4, 5]] > 255):
        raise ValueError("HSV ranges must lie in H ∈ [0, 179], S, V ∈ [0, 255] (OpenCV 8-bit HSV)")
    return ranges


def color_mask(rgb: np.ndarray, hsv_ranges) -> np.ndarray:
    """Boolean (H, W) mask of the pixels of an RGB uint8 image inside any of the HSV ranges."""
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"expected an (H, W, 3) uint8 RGB image, got {rgb.shape} {rgb.dtype}")
    hsv = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2HSV)
    out = np.zeros(rgb.shape[:2], dtype=bool)
    for h_lo, s_lo, v_lo, h_hi, s_hi, v_hi in hsv_ranges_from_flat(hsv_ranges):
        hue_spans = [(h_lo, h_hi)] if h_lo <= h_hi else [(h_lo, 179), (0, h_hi)]
        for a, b in hue_spans:
            out |= cv2.inRange(hsv, np.array([a, s_lo, v_lo]), np.array([b, s_hi, v_hi])) > 0
    return out


def backproject(depth: np.ndarray, K: np.ndarray, pixel_mask: np.ndarray | None = None) -> np.ndarray:
    """Camera-frame points (N, 3) of the selected pixels with a valid depth (pinhole model).

    For pixel (u, v) with depth z: p = z · K⁻¹ (u, v, 1)ᵀ, taking pixel centres at integer (u, v)
    as ROS's CameraInfo does.
    """
    depth = np.asarray(depth, dtype=np.float64)
    if depth.ndim != 2:
        raise ValueError(f"expected an (H, W) depth image, got shape {depth.shape}")
    select = np.isfinite(depth) & (depth > 0.0)
    if pixel_mask is not None:
        if pixel_mask.shape != depth.shape:
            raise ValueError(f"pixel mask {pixel_mask.shape} and depth {depth.shape} differ in size")
        select &= pixel_mask
    v, u = np.nonzero(select)
    z = depth[v, u]
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    return np.column_stack(((u - cx) * z / fx, (v - cy) * z / fy, z))


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a 4×4 homogeneous transform to (N, 3) points."""
    return points @ T[:3, :3].T + T[:3, 3]


def pose_to_matrix(xyz, yaw: float = 0.0) -> np.ndarray:
    """4×4 transform of a translation and a rotation about z."""
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.eye(4)
    T[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    T[:3, 3] = xyz
    return T


def table_transform(table_pose) -> np.ndarray:
    """T_world_table of ``table_pose`` = (x, y, z_top, yaw): the table frame in the world."""
    x, y, z_top, yaw = (float(v) for v in table_pose)
    return pose_to_matrix((x, y, z_top), yaw)


def rasterize(xy: np.ndarray, table_size, shape=MASK_SHAPE) -> np.ndarray:
    """The uint8 mask (255 = dirty) of table-frame points (N, 2) in the DESIGN.md convention.

    Points outside the table are dropped.
    """
    w, h = (float(v) for v in table_size)
    rows, cols = shape
    mask = np.zeros(shape, dtype=np.uint8)
    c = np.floor(xy[:, 0] / w * cols).astype(int)
    r = np.floor(xy[:, 1] / h * rows).astype(int)
    inside = (c >= 0) & (c < cols) & (r >= 0) & (r < rows)
    mask[r[inside], c[inside]] = 255
    return mask


def inflate(mask: np.ndarray, px: int = 2) -> np.ndarray:
    """Dilate a mask by ``px`` pixels in every direction (a (2·px+1)² square: Chebyshev distance)."""
    if px <= 0:
        return mask.copy()
    return cv2.dilate(mask, np.ones((2 * px + 1, 2 * px + 1), np.uint8))


def table_points(
    depth, K, T_world_cam, table_pose, pixel_mask=None, max_height: float = 0.03, below_tol: float = 0.01
) -> np.ndarray:
    """Table-frame points (N, 3) of the selected pixels that lie on the table top.

    A point is on the table when its height above the surface is in [-below_tol, max_height]
    (crumbs stick up a little; the floor, chairs and the robot are rejected).
    """
    p_cam = backproject(depth, K, pixel_mask)
    T_table_cam = np.linalg.inv(table_transform(table_pose)) @ T_world_cam
    p_table = transform_points(T_table_cam, p_cam)
    keep = (p_table[:, 2] >= -below_tol) & (p_table[:, 2] <= max_height)
    return p_table[keep]


def cell_pixels(K, T_world_cam, table_pose, table_size, image_shape, shape=MASK_SHAPE):
    """Where each mask cell's centre appears in the image: (v, u) integer pixels (rows, cols of the
    mask's shape), its expected z-depth, and whether it lies in front of the camera inside the image."""
    w, h = (float(v) for v in table_size)
    rows, cols = shape
    x, y = np.meshgrid((np.arange(cols) + 0.5) * w / cols, (np.arange(rows) + 0.5) * h / rows)
    centres = np.stack((x, y, np.zeros_like(x)), -1).reshape(-1, 3)
    p_cam = transform_points(np.linalg.inv(T_world_cam) @ table_transform(table_pose), centres)
    z = p_cam[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.rint(K[0, 0] * p_cam[:, 0] / z + K[0, 2])
        v = np.rint(K[1, 1] * p_cam[:, 1] / z + K[1, 2])
    inside = (z > 0) & (u >= 0) & (u < image_shape[1]) & (v >= 0) & (v < image_shape[0])
    u, v = np.where(inside, u, 0).astype(int), np.where(inside, v, 0).astype(int)
    return v.reshape(shape), u.reshape(shape), z.reshape(shape), inside.reshape(shape)


def seen_cells(depth, K, T_world_cam, table_pose, table_size, shape=MASK_SHAPE, tol: float = 0.03) -> np.ndarray:
    """Boolean mask of the cells whose centre the camera sees: inside the image and not occluded
    (the depth there is the table top's, within ``tol``; dirt on it is thinner than that)."""
    v, u, z, inside = cell_pixels(K, T_world_cam, table_pose, table_size, np.shape(depth), shape)
    with np.errstate(invalid="ignore"):
        return inside & (np.abs(np.asarray(depth)[v, u] - z) <= tol)


def dirt_mask(
    rgb,
    depth,
    K,
    T_world_cam,
    table_pose,
    table_size,
    hsv_ranges,
    inflate_px: int = 2,
    max_height: float = 0.03,
    shape=MASK_SHAPE,
) -> np.ndarray:
    """The perceived, inflated 64×64 dirt mask (uint8, 255 = dirty) from one RGB-D frame.

    ``K`` is the 3×3 intrinsic matrix, ``T_world_cam`` the 4×4 pose of the optical frame in the
    world, ``table_pose`` (x, y, z_top, yaw) and ``table_size`` (w̄, h̄) the table in the world.
    A cell is dirty when a dirty pixel back-projects into it (catches dirt smaller than a cell
    where pixels are finer than cells) or when the pixel at its centre is dirty and sees the table
    top (fills the cells between pixels where, far away, pixels are coarser than cells).
    """
    rgb, depth = np.asarray(rgb), np.asarray(depth)
    if rgb.shape[:2] != depth.shape:
        raise ValueError(f"colour image {rgb.shape[:2]} and depth image {depth.shape} differ in size")
    dirty = color_mask(rgb, hsv_ranges)
    p_table = table_points(depth, K, T_world_cam, table_pose, dirty, max_height)
    mask = rasterize(p_table[:, :2], table_size, shape)
    v, u, _, _ = cell_pixels(K, T_world_cam, table_pose, table_size, depth.shape, shape)
    mask[seen_cells(depth, K, T_world_cam, table_pose, table_size, shape, max_height) & dirty[v, u]] = 255
    return inflate(mask, inflate_px)


def visible_cells(depth, K, T_world_cam, table_pose, table_size, shape=MASK_SHAPE) -> np.ndarray:
    """Boolean mask of the table cells in the camera's view: a pixel's depth lands on the cell, or
    the cell's centre is seen (:func:`seen_cells`), so the answer holds at any image resolution.

    Lets a caller restrict a comparison, or trust a clean verdict, to the part of the table in view.
    """
    p_table = table_points(depth, K, T_world_cam, table_pose, None)
    return (rasterize(p_table[:, :2], table_size, shape) > 0) | seen_cells(
        depth, K, T_world_cam, table_pose, table_size, shape
    )


class DirtMap:
    """The table's dirt as last seen, cell by cell, for a camera that never sees the whole table.

    Each frame overwrites the cells in its view (:func:`visible_cells`) with what it saw, dirty or
    clean; the cells out of view, or hidden behind the arm or the pad, keep their last observation
    instead of reading clean. Cells never seen read clean and are counted in :attr:`unseen`.
    Fused before the inflation, so inflating the result once is the same as for a single frame.
    """

    def __init__(self, shape=MASK_SHAPE):
        self.dirty = np.zeros(shape, bool)
        self.seen = np.zeros(shape, bool)

    def clear(self) -> None:
        """Forget everything (a new scene or a new task)."""
        self.dirty[:] = False
        self.seen[:] = False

    def update(self, raw_mask: np.ndarray, in_view: np.ndarray) -> None:
        """Fuse one frame's uninflated mask, trusted in the cells ``in_view`` (and wherever it saw dirt)."""
        if raw_mask.shape != self.dirty.shape or in_view.shape != self.dirty.shape:
            raise ValueError(f"mask {raw_mask.shape} and view {in_view.shape} must be {self.dirty.shape}")
        in_view = in_view | (raw_mask > 0)
        self.dirty[in_view] = raw_mask[in_view] > 0
        self.seen |= in_view

    @property
    def unseen(self) -> float:
        """Fraction of the table's cells never seen since the last :meth:`clear`."""
        return float(1.0 - self.seen.mean())

    def mask(self, inflate_px: int = 2) -> np.ndarray:
        """The fused mask, uint8 255 = dirty, inflated by ``inflate_px`` cells."""
        return inflate(np.where(self.dirty, 255, 0).astype(np.uint8), inflate_px)


def iou(a: np.ndarray, b: np.ndarray, where: np.ndarray | None = None) -> float:
    """Intersection over union of two masks (nonzero = set), optionally restricted to ``where``.

    Two empty masks agree perfectly (IoU 1).
    """
    a, b = np.asarray(a) > 0, np.asarray(b) > 0
    if where is not None:
        a, b = a & where, b & where
    union = np.count_nonzero(a | b)
    return 1.0 if union == 0 else np.count_nonzero(a & b) / union
