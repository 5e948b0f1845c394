"""The dirt mask from a synthetic RGB-D view of the table: colour filter, projection, raster, inflation."""

from __future__ import annotations

import numpy as np
import pytest
from perception_synthetic import FLOOR_RGB, TABLE_POSE, TABLE_SIZE, intrinsics, look_at, render

from wipe_perception import dirt_mask as dm

RED, BLUE = (200, 30, 30), (40, 60, 200)
RED_HSV = (170, 120, 60, 10, 255, 255)  # wraps through H = 0
BLUE_HSV = (100, 120, 60, 130, 255, 255)
CELL = TABLE_SIZE[0] / 64


def cells(r0, r1, c0, c1):
    mask = np.zeros((64, 64), np.uint8)
    mask[r0:r1, c0:c1] = 255
    return mask


@pytest.fixture(scope="module")
def view():
    """A 640×480 camera above the table's near edge, looking at its centre (every cell in view)."""
    K = intrinsics(640, 480, fov_y_deg=70.0)
    T = look_at((0.35, 0.0, 1.75), (1.1, 0.0, 0.75))
    return K, T


def test_color_mask_selects_ranges_and_wraps_hue():
    img = np.array([[RED, BLUE, (150, 150, 150), (200, 30, 60)]], np.uint8)
    assert dm.color_mask(img, RED_HSV).tolist() == [[True, False, False, True]]
    assert dm.color_mask(img, list(RED_HSV) + list(BLUE_HSV)).tolist() == [[True, True, False, True]]
    assert not dm.color_mask(img, BLUE_HSV)[0, 0]


@pytest.mark.parametrize("bad", [(0, 0, 0, 10, 255), (0, 0, 0, 200, 255, 255), (0, 0, 0, np.nan, 255, 255)])
def test_bad_hsv_ranges_are_rejected(bad):
    with pytest.raises(ValueError):
        dm.hsv_ranges_from_flat(bad)


def test_color_mask_rejects_non_rgb_images():
    with pytest.raises(ValueError):
        dm.color_mask(np.zeros((4, 4), np.uint8), RED_HSV)
    with pytest.raises(ValueError):
        dm.color_mask(np.zeros((4, 4, 3), np.float32), RED_HSV)


def test_backproject_inverts_the_pinhole_projection():
    K = intrinsics(8, 6)
    depth = np.full((6, 8), 2.0, np.float32)
    depth[0, 0], depth[1, 1], depth[2, 2] = np.nan, 0.0, np.inf
    p = dm.backproject(depth, K)
    assert len(p) == 48 - 3 and np.allclose(p[:, 2], 2.0)
    uvw = p @ K.T
    uv = uvw[:, :2] / uvw[:, 2:]
    expected = [(u, v) for v in range(6) for u in range(8) if (v, u) not in {(0, 0), (1, 1), (2, 2)}]
    assert np.allclose(uv, expected)


def test_rasterize_follows_the_design_mask_convention():
    # x picks the column, y the row; points off the table are dropped.
    xy = np.array([[0.005, 0.5], [0.999, 0.001], [1.2, 0.5], [-0.01, 0.2]])
    mask = dm.rasterize(xy, TABLE_SIZE)
    assert mask[32, 0] == 255 and mask[0, 63] == 255 and np.count_nonzero(mask) == 2
    # A non-square table scales each axis by its own edge.
    assert dm.rasterize(np.array([[1.5, 0.25]]), (2.0, 0.5))[32, 48] == 255


def test_inflate_is_a_chebyshev_dilation():
    mask = cells(30, 31, 30, 31)
    assert np.array_equal(dm.inflate(mask, 2), cells(28, 33, 28, 33))
    assert np.array_equal(dm.inflate(mask, 0), mask)


def test_cell_aligned_patches_map_to_exactly_their_cells(view):
    K, T = view
    # Patches on whole cells, inset a hair so pixel rounding cannot leak into neighbours.
    eps = 1e-3
    patches = [
        (10 * CELL + eps, 40 * CELL + eps, 14 * CELL - eps, 43 * CELL - eps, RED),
        (50 * CELL + eps, 5 * CELL + eps, 52 * CELL - eps, 9 * CELL - eps, BLUE),
    ]
    rgb, depth = render(K, T, 640, 480, patches)
    hsv = list(RED_HSV) + list(BLUE_HSV)
    mask = dm.dirt_mask(rgb, depth, K, T, TABLE_POSE, TABLE_SIZE, hsv, inflate_px=0)
    truth = cells(40, 43, 10, 14) | cells(5, 9, 50, 52)
    assert np.array_equal(mask, truth)
    inflated = dm.dirt_mask(rgb, depth, K, T, TABLE_POSE, TABLE_SIZE, hsv, inflate_px=2)
    assert np.array_equal(inflated, dm.inflate(truth, 2))
    # Only the red range: the blue patch disappears.
    red_only = dm.dirt_mask(rgb, depth, K, T, TABLE_POSE, TABLE_SIZE, RED_HSV, inflate_px=0)
    assert np.array_equal(red_only, cells(40, 43, 10, 14))


def test_dirt_off_the_table_is_ignored(view):
    # A red floor (dirt colour off the table) must not enter the mask; the table stays clean.
    K, T = view
    rgb, depth = render(K, T, 640, 480)
    on_floor = np.all(rgb == FLOOR_RGB, axis=-1)
    assert on_floor.any()
    rgb[on_floor] = RED
    mask = dm.dirt_mask(rgb, depth, K, T, TABLE_POSE, TABLE_SIZE, RED_HSV)
    assert not mask.any()


def test_moved_and_rotated_table(view):
    # The same patch in the table frame of a table moved and turned by 90°.
    K, _ = view
    pose = (1.6, -0.5, 0.7, np.pi / 2)
    T = look_at((0.35, 0.0, 1.75), (1.1, 0.0, 0.7))
    patch = (20 * CELL + 1e-3, 20 * CELL + 1e-3, 30 * CELL - 1e-3, 24 * CELL - 1e-3, RED)
    rgb, depth = render(K, T, 640, 480, [patch], table_pose=pose)
    mask = dm.dirt_mask(rgb, depth, K, T, pose, TABLE_SIZE, RED_HSV, inflate_px=0)
    assert np.array_equal(mask, cells(20, 24, 20, 30))


def test_nan_depth_and_size_mismatch(view):
    K, T = view
    rgb, depth = render(K, T, 640, 480, [(0.2, 0.2, 0.4, 0.4, RED)])
    depth[:] = np.nan
    assert not dm.dirt_mask(rgb, depth, K, T, TABLE_POSE, TABLE_SIZE, RED_HSV).any()
    with pytest.raises(ValueError):
        dm.dirt_mask(rgb, depth[:-1], K, T, TABLE_POSE, TABLE_SIZE, RED_HSV)


def test_visible_cells_and_iou(view):
    K, T = view
    _, depth = render(K, T, 640, 480)
    assert dm.visible_cells(depth, K, T, TABLE_POSE, TABLE_SIZE).mean() > 0.98  # all but a few edge cells
    # A camera looking at one corner sees only part of the table.
    T_corner = look_at((0.45, -0.6, 0.95), (0.7, -0.4, 0.75))
    _, depth = render(K, T_corner, 640, 480)
    seen = dm.visible_cells(depth, K, T_corner, TABLE_POSE, TABLE_SIZE)
    assert 0 < np.count_nonzero(seen) < 64 * 64 and seen[0, 0]
    a, b = cells(0, 10, 0, 10), cells(5, 15, 0, 10)
    assert dm.iou(a, b) == pytest.approx(50 / 150)
    assert dm.iou(a, a) == 1.0 and dm.iou(0 * a, 0 * a) == 1.0
    assert dm.iou(a, b, where=cells(0, 10, 0, 10) > 0) == pytest.approx(0.5)


def test_depth_points_lie_on_the_rendered_surfaces(view):
    from wipe_perception.obstacles import depth_points

    K, T = view
    _, depth = render(K, T, 640, 480)
    pts = depth_points(depth, K, T, stride=4)
    assert len(pts) == np.count_nonzero(np.isfinite(depth[::4, ::4]))
    on_table = np.abs(pts[:, 2] - TABLE_POSE[2]) < 1e-6
    assert np.all(on_table | (np.abs(pts[:, 2]) < 1e-6)) and on_table.any()
    # The subsampled pixels back-project exactly where the full-resolution ones do.
    full = dm.transform_points(T, dm.backproject(depth, K))
    assert np.allclose(pts[0], full[0]) and np.allclose(pts[1], full[4])


def test_coarse_pixels_leave_no_holes_in_the_mask():
    # 80x60 pixels over the 64x64 table: far cells are smaller than a pixel, so back-projecting
    # pixel centres alone leaves holes; the cell-centre look-up fills them.
    K = intrinsics(80, 60, fov_y_deg=70.0)
    T = look_at((0.35, 0.0, 1.75), (1.1, 0.0, 0.75))
    rgb, depth = render(K, T, 80, 60, [(0.1, 0.1, 0.9, 0.9, RED)])
    p_table = dm.table_points(depth, K, T, TABLE_POSE, dm.color_mask(rgb, RED_HSV))
    back_projected = dm.rasterize(p_table[:, :2], TABLE_SIZE)
    mask = dm.dirt_mask(rgb, depth, K, T, TABLE_POSE, TABLE_SIZE, RED_HSV, inflate_px=0)
    interior = cells(8, 56, 8, 56) > 0  # one cell inside the patch's edges
    assert not back_projected[interior].all()
    assert mask[interior].all()
    assert not mask[~(cells(3, 61, 3, 61) > 0)].any()  # no dirt beyond a coarse pixel of the patch
    assert dm.visible_cells(depth, K, T, TABLE_POSE, TABLE_SIZE).mean() > 0.98  # all but a few edge cells


def test_dirt_map_keeps_the_cells_out_of_view(view):
    """A full view of two blobs, then a corner view of the table wiped clean: the corner reads
    clean, the blob out of that view stays dirty; clear() forgets everything."""
    K, T = view
    T_corner = look_at((0.7, -0.4, 1.05), (0.72, -0.38, 0.75))  # 30 cm above a corner, looking down

    def frame(T_cam, patches):
        rgb, depth = render(K, T_cam, 640, 480, patches)
        raw = dm.dirt_mask(rgb, depth, K, T_cam, TABLE_POSE, TABLE_SIZE, RED_HSV, inflate_px=0)
        return raw, dm.visible_cells(depth, K, T_cam, TABLE_POSE, TABLE_SIZE)

    dirt_map = dm.DirtMap()
    assert dirt_map.unseen == 1.0 and not dirt_map.mask().any()
    first, seen_all = frame(T, [(0.6, 0.6, 0.75, 0.75, RED), (0.03, 0.03, 0.12, 0.12, RED)])
    dirt_map.update(first, seen_all)
    assert np.array_equal(dirt_map.mask(2), dm.inflate(first, 2)) and dirt_map.unseen < 0.02
    clean, seen = frame(T_corner, [])
    assert first[seen].any() and first[~seen].any()  # one blob in the corner view, one outside it
    dirt_map.update(clean, seen)
    fused = dirt_map.mask(0)
    assert not fused[seen].any()
    assert np.array_equal(fused[~seen], first[~seen])
    dirt_map.clear()
    assert dirt_map.unseen == 1.0 and not dirt_map.mask().any()
    with pytest.raises(ValueError):
        dirt_map.update(first[:32], seen)
