import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from treemocap.body import PARTS, get_body, neutral_pose
from treemocap.camera import Camera, default_camera
from treemocap.render import (occluded_parts, rasterize, render_buffers, render_labels,
                              render_silhouettes)
from treemocap.skeleton import angle_slice

CAM_R = np.eye(3)


def pinhole(width=320, height=240, f=200.0, cx=None, cy=None):
    cx = (width - 1) / 2 if cx is None else cx
    cy = (height - 1) / 2 if cy is None else cy
    return Camera(width, height, f, f, cx, cy, CAM_R, np.zeros(3))


def icosphere(level):
    t = (1 + 5 ** 0.5) / 2
    v = [(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0), (0, -1, t), (0, 1, t), (0, -1, -t),
         (0, 1, -t), (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)]
    f = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4),
         (11, 10, 2), (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8),
         (3, 8, 9), (4, 9, 5), (2, 4, 11), (6, 2, 10), (8, 6, 7), (9, 8, 1)]
    verts = [np.array(p, float) / np.linalg.norm(p) for p in v]
    for _ in range(level):
        mid, out = {}, []

        def m(a, b):
            key = (min(a, b), max(a, b))
            if key not in mid:
                p = verts[a] + verts[b]
                verts.append(p / np.linalg.norm(p))
                mid[key] = len(verts) - 1
            return mid[key]

        for a, b, c in f:
            ab, bc, ca = m(a, b), m(b, c), m(c, a)
            out += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        f = out
    return np.array(verts), np.array(f)


def box(lo, hi):
    """Closed outward-wound box between corners lo and hi."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    v = np.array([[hi[i] if (k >> i) & 1 else lo[i] for i in range(3)] for k in range(8)])
    quads = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
    tris = []
    for a, b, c, d in quads:
        tris += [(a, b, c), (a, c, d)]
    return v, np.array(tris)


def reference_labels(points_cam, triangles, labels, camera):
    """Slow reference: every pixel centre against every triangle (no culling), nearest 1/z.

    A centre on an edge counts for a top edge (horizontal, inside below) or a left edge
    (inside to its right) only.
    """
    h, w = camera.height, camera.width
    x = camera.fx * points_cam[:, 0] / points_cam[:, 2] + camera.cx
    y = camera.fy * points_cam[:, 1] / points_cam[:, 2] + camera.cy
    iz = 1 / points_cam[:, 2]
    out = np.zeros((h, w), np.uint8)
    zbuf = np.zeros((h, w))
    for tri, lab in zip(triangles, labels):
        tx, ty = x[tri], y[tri]
        area = (tx[1] - tx[0]) * (ty[2] - ty[0]) - (ty[1] - ty[0]) * (tx[2] - tx[0])
        if area == 0:
            continue
        if area < 0:  # either winding: reorder so the inside has positive edge values
            tri, tx, ty, area = tri[[0, 2, 1]], tx[[0, 2, 1]], ty[[0, 2, 1]], -area
        u0, u1 = max(int(np.ceil(tx.min())), 0), min(int(np.floor(tx.max())), w - 1)
        v0, v1 = max(int(np.ceil(ty.min())), 0), min(int(np.floor(ty.max())), h - 1)
        if u0 > u1 or v0 > v1:
            continue
        uu, vv = np.meshgrid(np.arange(u0, u1 + 1), np.arange(v0, v1 + 1))
        lam, inside = [], np.ones(uu.shape, bool)
        for k in range(3):
            a, b = (k + 1) % 3, (k + 2) % 3
            dx, dy = tx[b] - tx[a], ty[b] - ty[a]
            e = dx * (vv - ty[a]) - dy * (uu - tx[a])
            top_left = dy < 0 or (dy == 0 and dx > 0)
            inside &= (e > 0) | ((e == 0) & top_left)
            lam.append(e / area)
        lam = np.array(lam)
        z = np.einsum("k...,k->...", lam, iz[tri])
        win = inside & (z > zbuf[v0:v1 + 1, u0:u1 + 1])
        zbuf[v0:v1 + 1, u0:u1 + 1][win] = z[win]
        out[v0:v1 + 1, u0:u1 + 1][win] = lab
    return out


def sphere_area(center, r, f):
    """Exact image area of a sphere's perspective silhouette (an ellipse), focal f."""
    d = np.linalg.norm(center)
    sin_a = r / d
    cos_a = math.sqrt(1 - sin_a**2)
    cos_t = center[2] / d
    return math.pi * f * f * sin_a**2 * cos_a / (cos_t**2 - sin_a**2) ** 1.5


@pytest.mark.parametrize("center", [(0.0, 0.0, 3.0), (0.9, -0.5, 2.5), (-1.2, 0.8, 3.0)])
def test_sphere_silhouette_area(center):
    verts, tris = icosphere(4)
    r = 0.4
    cam = pinhole()
    labels, depth, _ = rasterize(verts * r + center, tris, np.full(len(tris), 3, np.uint8), cam)
    assert set(np.unique(labels)) == {0, 3}
    assert (labels > 0).sum() == pytest.approx(sphere_area(np.array(center), r, cam.fx), rel=0.02)
    assert np.isinf(depth[labels == 0]).all()


def test_sphere_depth_and_normals():
    verts, tris = icosphere(4)
    cam = pinhole()
    r, d = 0.5, 3.0
    labels, depth, normals = rasterize(verts * r + [0, 0, d], tris, np.ones(len(tris), np.uint8),
                                       cam, normals_cam=verts)
    centre = (cam.height // 2, cam.width // 2)
    assert depth[centre] == pytest.approx(d - r, abs=2e-3)
    np.testing.assert_allclose(normals[centre], [0, 0, -1], atol=0.02)
    fg = labels > 0
    np.testing.assert_allclose(np.linalg.norm(normals[fg], axis=-1), 1, atol=1e-5)
    # Pixels near the rim see a surface nearly edge-on: normal turned away from the axis.
    assert np.abs(normals[fg][:, 2]).min() < 0.3


def test_box_projected_area_exact_with_edges_on_pixel_centres():
    # Front face z = 2: x in [-0.5, 0.3] and y in [-0.3, 0.4] -> u in [110, 150), v in [95, 130).
    cam = pinhole(f=100.0, cx=135.0, cy=110.0)
    verts, tris = box([-0.5, -0.3, 2.0], [0.3, 0.4, 2.5])
    labels, depth, _ = rasterize(verts, tris, np.ones(12, np.uint8), cam)
    fg = np.argwhere(labels > 0)
    assert fg[:, 0].min() == 95 and fg[:, 0].max() == 129
    assert fg[:, 1].min() == 110 and fg[:, 1].max() == 149
    assert len(fg) == 35 * 40
    np.testing.assert_allclose(depth[labels > 0], 2.0, rtol=1e-6)


def test_box_projected_area_off_axis():
    cam = pinhole()
    verts, tris = box([0.2, 0.1, 2.0], [0.6, 0.5, 2.4])
    labels, _, _ = rasterize(verts, tris, np.ones(12, np.uint8), cam)
    assert np.array_equal(labels, reference_labels(verts, tris, np.ones(12, np.uint8), cam))
    # Silhouette = hull of the projected corners; compare with its polygon area.
    import cv2

    uv = (verts[:, :2] / verts[:, 2:] * cam.fx + [cam.cx, cam.cy]).astype(np.float32)
    hull_area = cv2.contourArea(cv2.convexHull(uv))
    assert (labels > 0).sum() == pytest.approx(hull_area, rel=0.02)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.integers(-100, 100), min_size=6, max_size=6), st.sampled_from([0.5, 1.0, 4.0]),
       st.booleans())
def test_triangle_matches_reference(xy, z, on_grid):
    # on_grid: vertices on quarter pixels (exact in floating point, like f and z), so many
    # centres lie exactly on edges and the top-left rule decides.
    cam = pinhole(64, 48, f=32.0, cx=32.0, cy=24.0)
    xy = np.array(xy, float).reshape(3, 2) / (4.0 if on_grid else 4.37)
    pts = np.column_stack([xy / cam.fx * z, np.full(3, z)])
    tri = np.array([[0, 1, 2]])
    got, _, _ = rasterize(pts, np.vstack([tri, tri[:, ::-1]]), np.array([1, 1], np.uint8), cam)
    ref = reference_labels(pts, tri, np.array([1], np.uint8), cam)
    assert np.array_equal(got, ref)


def random_poses(b, n, seed, *, spread=0.35):
    rng = np.random.default_rng(seed)
    poses = np.tile(neutral_pose(root_height_m=b.root_height_m, arm_down_deg=50), (n, 1))
    poses[:, 6:] += rng.normal(0, spread, (n, 72))
    poses[:, 3:6] += rng.normal(0, [0.2, 1.5, 0.2], (n, 3))  # turn the body about y
    return poses


def test_body_labels_match_reference_rasteriser():
    b = get_body("W07")
    cam = default_camera(320, 240)
    poses = random_poses(b, 3, seed=11)
    labels = render_labels(b, poses, cam)
    for pose, lab in zip(poses, labels):
        world = np.einsum("vab,vb->va", *_skin(b, pose))
        ref = reference_labels(cam.world_to_camera(world), b.triangles, b.triangle_part, cam)
        fg, fg_ref = lab > 0, ref > 0
        assert (fg & fg_ref).sum() / (fg | fg_ref).sum() >= 0.99
        both = fg & fg_ref
        assert (lab[both] == ref[both]).mean() >= 0.98


def _skin(b, pose):
    from treemocap.skeleton import forward_kinematics

    pos, rot = forward_kinematics(b.skeleton, pose)
    j = b.vertex_joint
    local = np.concatenate([b.vertices_local, np.ones((b.n_vertices, 1), np.float32)], axis=1)
    m = np.concatenate([rot[j], pos[j][:, :, None]], axis=2)  # (V, 3, 4)
    return m, local.astype(np.float64)


def test_silhouettes_are_label_foreground_and_level_cameras():
    b = get_body("C04")
    cam = default_camera(320, 240)
    poses = random_poses(b, 4, seed=5)
    sil = render_silhouettes(b, poses, cam)
    assert sil.dtype == bool and sil.shape == (4, 240, 320)
    assert np.array_equal(sil, render_labels(b, poses, cam) > 0)
    coarse = render_silhouettes(b, poses, cam.scaled(80, 60))
    assert coarse.shape == (4, 60, 80)
    assert coarse.sum() == pytest.approx(sil.sum() / 16, rel=0.15)


def test_render_buffers_agree_with_labels():
    b = get_body("M02")
    cam = default_camera(320, 240)
    pose = neutral_pose(root_height_m=b.root_height_m, arm_down_deg=60)
    labels, depth, normals = render_buffers(b, pose, cam)
    assert np.array_equal(labels, render_labels(b, pose[None], cam)[0])
    fg = labels > 0
    assert np.isfinite(depth[fg]).all() and np.isinf(depth[~fg]).all()
    assert 2.7 < depth[fg].min() < depth[fg].max() < 3.3  # subject about 3 m away
    nz = normals[fg][:, 2]  # front faces look back at the camera; rims are seen edge-on
    assert np.median(nz) < -0.7 and np.quantile(nz, 0.99) < 0.1
    np.testing.assert_allclose(np.linalg.norm(normals[fg], axis=-1), 1, atol=1e-4)


def test_occluded_arm_behind_torso():
    b = get_body("M04")
    cam = default_camera(320, 240)
    pose = neutral_pose(root_height_m=b.root_height_m, arm_down_deg=88)
    pose[angle_slice("Hips")][1] = np.pi / 2  # facing +x: the left side is away from the camera
    labels = render_labels(b, pose[None], cam)
    occ = occluded_parts(labels)
    assert occ.shape == (1, len(PARTS))
    hidden = {PARTS[k] for k in np.flatnonzero(occ[0])}
    assert {"l_upper_arm", "l_forearm"} <= hidden
    assert not hidden & {"torso", "head", "r_upper_arm", "r_forearm", "r_thigh"}
    front = neutral_pose(root_height_m=b.root_height_m, arm_down_deg=60)
    assert not occluded_parts(render_labels(b, front[None], cam)[0]).any()
    visible = np.zeros((1, len(PARTS)), bool)
    assert not occluded_parts(labels, visible_parts=visible).any()


def test_bad_input():
    b = get_body("M01")
    cam = default_camera(320, 240)
    pose = neutral_pose(root_height_m=b.root_height_m)
    near = pose.copy()
    near[2] = 3.0  # root at the camera
    with pytest.raises(ValueError, match=r"poses\[1\].*near plane"):
        render_labels(b, np.stack([pose, near]), cam)
    with pytest.raises(ValueError, match="near plane"):
        render_buffers(b, near, cam)
    with pytest.raises(ValueError, match="78"):
        render_silhouettes(b, np.zeros((2, 77)), cam)
    with pytest.raises(ValueError, match="labels"):
        occluded_parts(np.full((4, 4), 99, np.uint8))


def test_outline_hidden_parts_include_an_arm_in_front_of_the_body():
    """Seen side on, the near arm hangs inside the torso's outline: in view, yet the
    silhouette does not show it; the far arm is hidden either way."""
    from treemocap.render import outline_hidden_parts

    b = get_body("M04")
    cam = default_camera(320, 240)
    pose = neutral_pose(root_height_m=b.root_height_m, arm_down_deg=88)
    pose[angle_slice("Hips")][1] = np.pi / 2
    labels = render_labels(b, pose[None], cam)
    hidden = {PARTS[k] for k in np.flatnonzero(outline_hidden_parts(labels)[0])}
    behind = {PARTS[k] for k in np.flatnonzero(occluded_parts(labels)[0])}
    assert behind <= hidden
    assert {"r_upper_arm", "r_forearm"} <= hidden - behind
    assert not hidden & {"head", "r_thigh", "r_shin"}
    front = neutral_pose(root_height_m=b.root_height_m, arm_down_deg=60)
    assert not outline_hidden_parts(render_labels(b, front[None], cam)[0]).any()
    assert outline_hidden_parts(np.zeros((8, 8), np.uint8)).all()


def test_coverage_bits_are_the_groups_silhouettes(jittered_poses):
    from treemocap.render import render_coverage

    body = get_body("M04")
    cam = default_camera(160, 120)
    p = jittered_poses(body, 3, seed=2)
    group = np.random.default_rng(2).random(body.n_triangles) < 0.5
    cover = render_coverage(body, p, cam, np.where(group, 1, 2).astype(np.uint8))
    assert set(np.unique(cover)) <= {0, 1, 2, 3} and (cover == 3).any()
    assert np.array_equal(cover != 0, render_silhouettes(body, p, cam))
    with pytest.raises(ValueError, match="triangle_bits"):
        render_coverage(body, p, cam, np.ones(5, np.uint8))
