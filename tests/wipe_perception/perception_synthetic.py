"""Synthetic sensors for the perception tests: a ray-cast pinhole RGB-D camera and a sampled cloud.

The camera looks at the default scene reduced to two planes: the table top (grey, with coloured
rectangular patches in the table frame) and the floor. Independent of PyBullet, so the projection
geometry of :mod:`wipe_perception.dirt_mask` is checked against an exact answer.
"""

from __future__ import annotations

import numpy as np

from wipe_perception.dirt_mask import pose_to_matrix, table_transform

TABLE_POSE = (0.6, -0.5, 0.75, 0.0)
TABLE_SIZE = (1.0, 1.0)
TABLE_RGB = (150, 150, 150)
FLOOR_RGB = (90, 70, 50)


def intrinsics(width: int, height: int, fov_y_deg: float = 60.0) -> np.ndarray:
    """K of a pinhole camera with square pixels and the principal point at the image centre."""
    f = 0.5 * height / np.tan(np.deg2rad(fov_y_deg) / 2)
    return np.array([[f, 0.0, (width - 1) / 2], [0.0, f, (height - 1) / 2], [0.0, 0.0, 1.0]])


def look_at(eye, target) -> np.ndarray:
    """T_world_cam of an optical frame (z forward, x right, y down) at ``eye`` looking at ``target``."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    z = (target - eye) / np.linalg.norm(target - eye)
    x = np.cross([0.0, 0.0, -1.0], z)
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack((x, np.cross(z, x), z))
    T[:3, 3] = eye
    return T


def render(K, T_world_cam, width, height, patches=(), table_pose=TABLE_POSE, table_size=TABLE_SIZE):
    """RGB (H, W, 3) uint8 and z-depth (H, W) float32 of the table top and floor.

    ``patches``: ``(x0, y0, x1, y1, rgb)`` rectangles on the table top in the table frame.
    """
    u, v = np.meshgrid(np.arange(width), np.arange(height))
    rays_cam = np.stack(((u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u, float)), -1)
    rays = rays_cam @ T_world_cam[:3, :3].T
    origin = T_world_cam[:3, 3]
    T_table_world = np.linalg.inv(table_transform(table_pose))
    rgb = np.empty((height, width, 3), np.uint8)
    depth = np.full((height, width), np.inf, np.float32)
    # Floor first, then the table top overwrites where the ray meets it first.
    for plane_z, colour in ((0.0, FLOOR_RGB), (table_pose[2], TABLE_RGB)):
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (plane_z - origin[2]) / rays[..., 2]
        hit = np.isfinite(t) & (t > 0)
        p_table = (origin + t[..., None] * rays) @ T_table_world[:3, :3].T + T_table_world[:3, 3]
        if plane_z > 0:
            hit &= (p_table[..., 0] >= 0) & (p_table[..., 0] < table_size[0])
            hit &= (p_table[..., 1] >= 0) & (p_table[..., 1] < table_size[1])
        rgb[hit], depth[hit] = colour, t[hit]
        if plane_z > 0:
            for x0, y0, x1, y1, patch_rgb in patches:
                inside = hit & (p_table[..., 0] >= x0) & (p_table[..., 0] < x1)
                inside &= (p_table[..., 1] >= y0) & (p_table[..., 1] < y1)
                rgb[inside] = patch_rgb
    return rgb, depth


def box_surface(center, size, yaw, n, rng) -> np.ndarray:
    """``n`` points sampled on the four side faces and the top of an oriented box."""
    sx, sy, sz = size
    face = rng.integers(0, 5, n)
    local = rng.uniform(-0.5, 0.5, (n, 3)) * size
    local[face == 0, 0], local[face == 1, 0] = sx / 2, -sx / 2
    local[face == 2, 1], local[face == 3, 1] = sy / 2, -sy / 2
    local[face == 4, 2] = sz / 2
    return local @ pose_to_matrix((0, 0, 0), yaw)[:3, :3].T + np.asarray(center)
