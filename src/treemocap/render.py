"""Silhouettes and part-label images of posed body models through a pinhole camera.

Images are ``(H, W)`` arrays indexed ``[row, col]``: ``uint8`` part labels (0 = background,
``1 + body.PARTS.index(part)`` otherwise), ``bool`` silhouettes, ``float32`` depth in metres.

Convention
----------
Pixel centres sit at integer coordinates (OpenCV): pixel ``[v, u]`` covers ``[u - 0.5, u + 0.5]
x [v - 0.5, v + 0.5]``. A pixel belongs to a triangle when its centre lies inside the projected
triangle; a centre exactly on an edge belongs to it only for a top or left edge (the
Direct3D top-left rule), so triangles sharing an edge never both claim a pixel and a
mesh's silhouette has no cracks. Depth is the camera-frame z (not the ray length); it is
interpolated perspective-correctly (``1/z`` is linear in the image), and the nearest surface
wins. Back faces (seen from behind their outward normal) are culled: the meshes are closed, so
the front faces cover every silhouette pixel. Points at or behind the near plane
(:data:`NEAR_M`) are refused with ``ValueError`` rather than clipped.

Rendering a silhouette runs the same rasteriser without the depth test. The renderer works
at any camera size: for the image pyramid, render at 320 x 240 and downsample with
:func:`treemocap.silhouette.pyramid`, or render each level at ``camera.scaled(w, h)``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numba
import numpy as np

from .body import N_PARTS, BodyModel
from .camera import Camera
from .skeleton import forward_kinematics

#: Points nearer than this to the camera plane (camera-frame z, metres) are refused.
NEAR_M = 0.05


@numba.njit(cache=True, inline="always")
def _covers(e, top_left):  # pragma: no cover - numba
    """Whether an edge function value admits a pixel centre (top-left rule on ties)."""
    return e > 0.0 or (e == 0.0 and top_left)


@numba.njit(cache=True, inline="always")
def _inside(a0, x0, r0, tl0, a1, x1, r1, tl1, a2, x2, r2, tl2, u):  # pragma: no cover - numba
    return (_covers(a0 * (u - x0) + r0, tl0) and _covers(a1 * (u - x1) + r1, tl1)
            and _covers(a2 * (u - x2) + r2, tl2))


@numba.njit(cache=True, inline="always")
def _edge_bound(a, xa, r, top_left, lo, hi):  # pragma: no cover - numba
    """Narrow a row's pixel span [lo, hi] (floats) to where a (u - xa) + r admits a centre, to +-1."""
    if a > 0.0:
        lo = max(lo, math.ceil(xa - r / a))
    elif a < 0.0:
        hi = min(hi, math.ceil(xa - r / a) - 1.0)
    elif not _covers(r, top_left):
        hi = lo - 1.0
    return lo, hi


#: Triangles spanning fewer pixel columns than this are filled by testing each pixel of
#: their box, cheaper than narrowing each row's span from the edges (most triangles at 80x60).
DIRECT_SPAN = 4


@numba.njit(cache=True, inline="always")
def _setup(xs, ys, tri, w, h):  # pragma: no cover - numba
    """A triangle's pixel box and edge functions; ``umin > umax`` when it covers no pixel centre.

    Back-facing and degenerate triangles cover none (front faces have negative area with y
    down). Edge k runs from vertex k + 1 to k + 2: E_k(u, v) = a_k (u - x_k+1) + b_k (v - y_k+1),
    positive inside once the vertices are swapped to positive area; ``tl_k`` marks top or left
    edges, which own the centres on them.
    """
    i0, i1, i2 = tri[0], tri[2], tri[1]
    x0, y0, x1, y1, x2, y2 = xs[i0], ys[i0], xs[i1], ys[i1], xs[i2], ys[i2]
    area = (x1 - x0) * (y2 - y0) - (y1 - y0) * (x2 - x0)
    umin, umax, vmin, vmax = 0, -1, 0, -1
    if area > 0.0:
        umin = max(int(math.ceil(min(x0, min(x1, x2)))), 0)
        umax = min(int(math.floor(max(x0, max(x1, x2)))), w - 1)
        vmin = max(int(math.ceil(min(y0, min(y1, y2)))), 0)
        vmax = min(int(math.floor(max(y0, max(y1, y2)))), h - 1)
        if vmin > vmax:
            umax = umin - 1
    return i0, i1, i2, x0, y0, x1, y1, x2, y2, area, umin, umax, vmin, vmax


@numba.njit(cache=True, inline="always")
def _edges(x0, y0, x1, y1, x2, y2):  # pragma: no cover - numba
    """Edge coefficients (a_k, b_k) and top-left flags of a positive-area triangle (see :func:`_setup`)."""
    a0, b0 = y1 - y2, x2 - x1
    a1, b1 = y2 - y0, x0 - x2
    a2, b2 = y0 - y1, x1 - x0
    tl0 = a0 > 0.0 or (a0 == 0.0 and b0 > 0.0)
    tl1 = a1 > 0.0 or (a1 == 0.0 and b1 > 0.0)
    tl2 = a2 > 0.0 or (a2 == 0.0 and b2 > 0.0)
    return a0, b0, a1, b1, a2, b2, tl0, tl1, tl2


@numba.njit(cache=True, inline="always")
def _row_span(a0, x1, r0, tl0, a1, x2, r1, tl1, a2, x0, r2, tl2, umin, umax):  # pragma: no cover
    """Pixel span [lo, hi] of one row from the edge lines, its ends checked per pixel."""
    flo, fhi = _edge_bound(a0, x1, r0, tl0, float(umin), float(umax))
    flo, fhi = _edge_bound(a1, x2, r1, tl1, flo, fhi)
    flo, fhi = _edge_bound(a2, x0, r2, tl2, flo, fhi)
    if flo > fhi + 2.0:
        return 0, -1
    lo, hi = max(int(flo) - 1, umin), min(int(fhi) + 1, umax)
    while lo <= hi and not _inside(a0, x1, r0, tl0, a1, x2, r1, tl1, a2, x0, r2, tl2, lo):
        lo += 1
    while hi >= lo and not _inside(a0, x1, r0, tl0, a1, x2, r1, tl1, a2, x0, r2, tl2, hi):
        hi -= 1
    return lo, hi


@numba.njit(cache=True)
def _rasterize(xs, ys, iz, tris, tri_label, vnormals, write_normals,
               zbuf, labels, normals_out):  # pragma: no cover - numba
    """Rasterise one image in place with the depth test. ``iz`` is 1/z per vertex; ``zbuf`` holds 1/z (0 = empty).

    Each row of a triangle's bounding box gets its pixel span from the three edge lines, then
    the span ends are checked with the exact per-pixel test, so the result is that of
    testing every pixel centre.
    """
    h, w = labels.shape
    for t in range(tris.shape[0]):
        i0, i1, i2, x0, y0, x1, y1, x2, y2, area, umin, umax, vmin, vmax = _setup(xs, ys, tris[t], w, h)
        if umin > umax:
            continue
        a0, b0, a1, b1, a2, b2, tl0, tl1, tl2 = _edges(x0, y0, x1, y1, x2, y2)
        inv_area = 1.0 / area
        lab = tri_label[t]
        for v in range(vmin, vmax + 1):
            r0, r1, r2 = b0 * (v - y1), b1 * (v - y2), b2 * (v - y0)
            lo, hi = _row_span(a0, x1, r0, tl0, a1, x2, r1, tl1, a2, x0, r2, tl2, umin, umax)
            for u in range(lo, hi + 1):
                l0 = (a0 * (u - x1) + r0) * inv_area
                l1 = (a1 * (u - x2) + r1) * inv_area
                l2 = (a2 * (u - x0) + r2) * inv_area
                z = l0 * iz[i0] + l1 * iz[i1] + l2 * iz[i2]
                if z <= zbuf[v, u]:
                    continue
                zbuf[v, u] = z
                labels[v, u] = lab
                if write_normals:
                    w0, w1, w2 = l0 * iz[i0], l1 * iz[i1], l2 * iz[i2]
                    n0 = w0 * vnormals[i0, 0] + w1 * vnormals[i1, 0] + w2 * vnormals[i2, 0]
                    n1 = w0 * vnormals[i0, 1] + w1 * vnormals[i1, 1] + w2 * vnormals[i2, 1]
                    n2 = w0 * vnormals[i0, 2] + w1 * vnormals[i1, 2] + w2 * vnormals[i2, 2]
                    s = 1.0 / math.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
                    normals_out[v, u, 0] = n0 * s
                    normals_out[v, u, 1] = n1 * s
                    normals_out[v, u, 2] = n2 * s


@numba.njit(cache=True)
def _fill_coverage(xs, ys, tris, tri_bits, out):  # pragma: no cover - numba
    """OR into each pixel of ``out`` (H, W) uint8 the ``tri_bits`` of every triangle covering it."""
    h, w = out.shape
    for t in range(tris.shape[0]):
        i0, i1, i2, x0, y0, x1, y1, x2, y2, area, umin, umax, vmin, vmax = _setup(xs, ys, tris[t], w, h)
        if umin > umax:
            continue
        a0, b0, a1, b1, a2, b2, tl0, tl1, tl2 = _edges(x0, y0, x1, y1, x2, y2)
        bits = tri_bits[t]
        narrow = umax - umin < DIRECT_SPAN
        for v in range(vmin, vmax + 1):
            r0, r1, r2 = b0 * (v - y1), b1 * (v - y2), b2 * (v - y0)
            if narrow:
                for u in range(umin, umax + 1):
                    if _inside(a0, x1, r0, tl0, a1, x2, r1, tl1, a2, x0, r2, tl2, u):
                        out[v, u] |= bits
            else:
                lo, hi = _row_span(a0, x1, r0, tl0, a1, x2, r1, tl1, a2, x0, r2, tl2, umin, umax)
                for u in range(lo, hi + 1):
                    out[v, u] |= bits


@numba.njit(cache=True)
def _project(pc, fx, fy, cx, cy, near, xs, ys, iz):  # pragma: no cover - numba
    """Camera-frame points -> pixels and 1/z; False if any point is nearer than ``near``."""
    for k in range(pc.shape[0]):
        z = pc[k, 2]
        if not z > near:
            return False
        r = 1.0 / z
        xs[k] = fx * pc[k, 0] * r + cx
        ys[k] = fy * pc[k, 1] * r + cy
        iz[k] = r
    return True


@numba.njit(cache=True)
def _render_batch(local, vjoint, tris, tri_label, pos, rot, rc, tc, fx, fy, cx, cy, near,
                  depth_test, out):  # pragma: no cover - numba
    """Pose, project and rasterise N images into ``out``; returns the first bad pose or -1."""
    n_v = local.shape[0]
    h, w = out.shape[1], out.shape[2]
    pc = np.empty((n_v, 3))
    xs, ys, iz = np.empty(n_v), np.empty(n_v), np.empty(n_v)
    zbuf = np.zeros((h, w)) if depth_test else np.zeros((1, 1))
    no_normals = np.zeros((1, 3))
    no_normal_img = np.zeros((1, 1, 3), dtype=np.float32)
    # M = Rc @ R_joint and q = Rc @ p_joint + tc, per point, so Xc = M @ local + q.
    m = np.empty((rot.shape[1], 3, 3))
    q = np.empty((rot.shape[1], 3))
    for i in range(pos.shape[0]):
        for j in range(rot.shape[1]):
            for a in range(3):
                acc = tc[a]
                for b in range(3):
                    acc += rc[a, b] * pos[i, j, b]
                    s = 0.0
                    for c in range(3):
                        s += rc[a, c] * rot[i, j, c, b]
                    m[j, a, b] = s
                q[j, a] = acc
        for k in range(n_v):
            j = vjoint[k]
            for a in range(3):
                pc[k, a] = (m[j, a, 0] * local[k, 0] + m[j, a, 1] * local[k, 1]
                            + m[j, a, 2] * local[k, 2] + q[j, a])
        if not _project(pc, fx, fy, cx, cy, near, xs, ys, iz):
            return i
        if depth_test:
            zbuf[:, :] = 0.0
            _rasterize(xs, ys, iz, tris, tri_label, no_normals, False, zbuf, out[i], no_normal_img)
        else:
            _fill_coverage(xs, ys, tris, tri_label, out[i])
    return -1


def _check_poses(poses: np.ndarray) -> np.ndarray:
    p = np.asarray(poses, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 78:
        raise ValueError(f"poses must have shape (N, 78), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError("poses must be finite")
    return p


def _render(body: BodyModel, poses: np.ndarray, camera: Camera, depth_test: bool,
            triangle_bits: np.ndarray | None = None) -> np.ndarray:
    p = _check_poses(poses)
    pos, rot = forward_kinematics(body.skeleton, p)
    out = np.zeros((p.shape[0], camera.height, camera.width), dtype=np.uint8)
    if depth_test:
        tri_label = body.triangle_part
    elif triangle_bits is None:
        tri_label = np.ones(body.n_triangles, dtype=np.uint8)
    else:
        tri_label = np.ascontiguousarray(triangle_bits, dtype=np.uint8)
        if tri_label.shape != (body.n_triangles,):
            raise ValueError(f"triangle_bits must have shape ({body.n_triangles},), got {tri_label.shape}")
    bad = _render_batch(body.vertices_local, body.vertex_joint, body.triangles, tri_label, pos, rot,
                        camera.R, camera.t, camera.fx, camera.fy, camera.cx, camera.cy, NEAR_M,
                        depth_test, out)
    if bad >= 0:
        raise ValueError(f"poses[{bad}]: the body reaches behind the camera's near plane "
                         f"(z <= {NEAR_M} m in the camera frame)")
    return out


def render_labels(body: BodyModel, poses: np.ndarray, camera: Camera) -> np.ndarray:
    """Part-label images: at each pixel the label of the nearest part.

    Parameters
    ----------
    body : BodyModel
    poses : (N, 78) float ndarray
    camera : Camera

    Returns
    -------
    (N, H, W) uint8 ndarray
        0 for background, ``1 + PARTS.index(part)`` otherwise.
    """
    return _render(body, poses, camera, True)


def render_silhouettes(body: BodyModel, poses: np.ndarray, camera: Camera) -> np.ndarray:
    """Silhouette masks of the posed body.

    Parameters
    ----------
    body : BodyModel
    poses : (N, 78) float ndarray
    camera : Camera

    Returns
    -------
    (N, H, W) bool ndarray
    """
    return _render(body, poses, camera, False).view(bool)


def render_coverage(body: BodyModel, poses: np.ndarray, camera: Camera, triangle_bits: np.ndarray) -> np.ndarray:
    """Which groups of triangles cover each pixel: the OR of their ``triangle_bits``.

    One pass gives the silhouettes of up to eight overlapping parts of a mesh at once.

    Parameters
    ----------
    body : BodyModel
    poses : (N, 78) float ndarray
    camera : Camera
    triangle_bits : (T,) uint8 ndarray
        Bit k set for the triangles of group k (T = ``body.n_triangles``).

    Returns
    -------
    (N, H, W) uint8 ndarray
        0 where no triangle covers the pixel centre.
    """
    return _render(body, poses, camera, False, triangle_bits)


def rasterize(points_cam: np.ndarray, triangles: np.ndarray, triangle_label: np.ndarray,
              camera: Camera, *, normals_cam: np.ndarray | None = None
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Rasterise one closed mesh given in the camera frame (the renderer's core, for any mesh).

    Parameters
    ----------
    points_cam : (V, 3) float ndarray
        Vertices in camera-frame metres (OpenCV axes); only the intrinsics of ``camera`` are used.
    triangles : (T, 3) int ndarray
        Outward-facing (counter-clockwise seen from outside).
    triangle_label : (T,) uint8 ndarray
        Label written for each triangle (non-zero).
    camera : Camera
    normals_cam : (V, 3) float ndarray, optional
        Vertex normals in the camera frame; if given, interpolated per pixel.

    Returns
    -------
    labels : (H, W) uint8 ndarray
    depth : (H, W) float32 ndarray
        Camera-frame z in metres, ``inf`` on the background.
    normals : (H, W, 3) float32 ndarray or None
        Unit normals (zero on the background), if ``normals_cam`` was given.
    """
    pc = np.ascontiguousarray(points_cam, dtype=np.float64)
    if pc.ndim != 2 or pc.shape[1] != 3:
        raise ValueError(f"points_cam must have shape (V, 3), got {pc.shape}")
    tris = np.ascontiguousarray(triangles, dtype=np.int64)
    if tris.ndim != 2 or tris.shape[1] != 3 or (tris.size and (tris.min() < 0 or tris.max() >= len(pc))):
        raise ValueError("triangles must be (T, 3) indices into points_cam")
    lab = np.ascontiguousarray(triangle_label, dtype=np.uint8)
    if lab.shape != (len(tris),):
        raise ValueError(f"triangle_label must have shape ({len(tris)},), got {lab.shape}")
    n = len(pc)
    xs, ys, iz = np.empty(n), np.empty(n), np.empty(n)
    if not _project(pc, camera.fx, camera.fy, camera.cx, camera.cy, NEAR_M, xs, ys, iz):
        raise ValueError(f"points_cam: points at z <= {NEAR_M} m (behind the near plane)")
    h, w = camera.height, camera.width
    labels = np.zeros((h, w), dtype=np.uint8)
    zbuf = np.zeros((h, w))
    want = normals_cam is not None
    vn = np.ascontiguousarray(normals_cam, dtype=np.float64) if want else np.zeros((1, 3))
    if want and vn.shape != pc.shape:
        raise ValueError(f"normals_cam must have shape {pc.shape}, got {vn.shape}")
    nimg = np.zeros((h, w, 3) if want else (1, 1, 3), dtype=np.float32)
    _rasterize(xs, ys, iz, tris, lab, vn, want, zbuf, labels, nimg)
    with np.errstate(divide="ignore"):
        depth = np.where(zbuf > 0, 1.0 / zbuf, np.inf).astype(np.float32)
    return labels, depth, nimg if want else None


def render_buffers(body: BodyModel, pose: np.ndarray, camera: Camera
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Labels, depth and normals of one posed body, for shading a synthetic person.

    Parameters
    ----------
    body : BodyModel
    pose : (78,) float ndarray
    camera : Camera

    Returns
    -------
    labels : (H, W) uint8 ndarray
    depth : (H, W) float32 ndarray
        Camera-frame z in metres, ``inf`` on the background.
    normals : (H, W, 3) float32 ndarray
        Camera-frame unit normals (interpolated vertex normals), zero on the background.
    """
    if np.shape(pose) != (78,):
        raise ValueError(f"pose must have shape (78,), got {np.shape(pose)}")
    p = _check_poses(np.asarray(pose, dtype=np.float64)[None])
    pos, rot = forward_kinematics(body.skeleton, p[0])
    j = body.vertex_joint
    world = np.einsum("vab,vb->va", rot[j], body.vertices_local) + pos[j]
    normals = np.einsum("vab,vb->va", rot[j], body.normals_local)
    pc = camera.world_to_camera(world)
    if not pc[:, 2].min() > NEAR_M:
        raise ValueError(f"pose: the body reaches behind the camera's near plane "
                         f"(z <= {NEAR_M} m in the camera frame)")
    return rasterize(pc, body.triangles, body.triangle_part, camera, normals_cam=normals @ camera.R.T)


def occluded_parts(labels: np.ndarray, *, visible_parts: np.ndarray | None = None) -> np.ndarray:
    """Which parts no pixel shows.

    Parameters
    ----------
    labels : (N, H, W) or (H, W) uint8 ndarray
        Part-label images (:func:`render_labels`).
    visible_parts : (N, 14) bool ndarray, optional
        Parts that would be in view unoccluded (e.g. not cut off by the image border); parts
        outside it are never reported. Default: all parts.

    Returns
    -------
    (N, 14) or (14,) bool ndarray
        ``True`` where part ``k`` (label ``k + 1``) has no pixel.
    """
    lab = np.asarray(labels)
    single = lab.ndim == 2
    lab = lab.reshape((1,) + lab.shape) if single else lab
    if lab.ndim != 3:
        raise ValueError(f"labels must have shape (N, H, W) or (H, W), got {np.shape(labels)}")
    n = lab.shape[0]
    if lab.size and lab.max() > N_PARTS:
        raise ValueError(f"labels must be in 0..{N_PARTS}, got {lab.max()}")
    keys = lab.reshape(n, -1).astype(np.int64) + (N_PARTS + 1) * np.arange(n)[:, None]
    counts = np.bincount(keys.ravel(), minlength=n * (N_PARTS + 1)).reshape(n, N_PARTS + 1)
    occ = counts[:, 1:] == 0
    if visible_parts is not None:
        vis = np.asarray(visible_parts, dtype=bool)
        if vis.shape != occ.shape:
            raise ValueError(f"visible_parts must have shape {occ.shape}, got {vis.shape}")
        occ &= vis
    return occ[0] if single else occ


def outline_hidden_parts(labels: np.ndarray, *, min_share: float = 0.2) -> np.ndarray:
    """Which parts the silhouette does not show: little of their edge is on its outline.

    A part behind the body, and equally a part in front of it (an arm across the chest),
    leaves the silhouette as it is: only edge pixels on the outline tell where a part is.
    A part counts as hidden when fewer than ``min_share`` of its edge pixels (its pixels
    with a 4-neighbour of another label) lie on the silhouette's outline (their neighbour
    is background or beyond the image), or when it has no pixel.

    Parameters
    ----------
    labels : (N, H, W) or (H, W) uint8 ndarray
        Part-label images (:func:`render_labels`).
    min_share : float

    Returns
    -------
    (N, 14) or (14,) bool ndarray
    """
    lab = np.asarray(labels)
    single = lab.ndim == 2
    lab = lab.reshape((1,) + lab.shape) if single else lab
    if lab.ndim != 3:
        raise ValueError(f"labels must have shape (N, H, W) or (H, W), got {np.shape(labels)}")
    counts = _edge_counts(np.ascontiguousarray(lab, dtype=np.uint8), N_PARTS)
    e, o = counts[:, 1:, 0], counts[:, 1:, 1]
    hidden = (e == 0) | (o < min_share * e)
    return hidden[0] if single else hidden


@numba.njit(cache=True)
def _edge_counts(lab, n_parts):  # pragma: no cover - numba
    # (N, n_parts + 1, 2): per label, its edge pixels (a 4-neighbour of another label) and
    # those on the outline (a 4-neighbour that is background or beyond the image)
    n, h, w = lab.shape
    out = np.zeros((n, n_parts + 1, 2), np.int64)
    for i in range(n):
        for v in range(h):
            for u in range(w):
                c = lab[i, v, u]
                if c == 0:
                    continue
                edge = outline = False
                for k in range(4):
                    vv = v + (k == 0) - (k == 1)
                    uu = u + (k == 2) - (k == 3)
                    nb = lab[i, vv, uu] if 0 <= vv < h and 0 <= uu < w else 0
                    edge |= nb != c
                    outline |= nb == 0
                if edge:
                    out[i, c, 0] += 1
                if outline:
                    out[i, c, 1] += 1
    return out


#: Display colours (BGR, uint8) of the labels 0..14 for sheets and overlays.
PART_COLOURS = np.array([
    (0, 0, 0), (180, 119, 31), (14, 127, 255), (44, 160, 44), (40, 39, 214), (189, 103, 148),
    (75, 86, 140), (194, 119, 227), (127, 127, 127), (34, 189, 188), (207, 190, 23),
    (232, 199, 174), (120, 187, 255), (138, 223, 152), (150, 152, 255),
], dtype=np.uint8)

#: Contact sheet layout: tile size (pixels), columns, and the shared tile camera.
SHEET_TILE = (160, 240)
SHEET_COLUMNS = 6
SHEET_EYE_M = (0.0, 0.95, 3.6)
SHEET_HFOV_DEG = 22.0


def shade(labels: np.ndarray, normals: np.ndarray, *, levels: int = 0) -> np.ndarray:
    """(H, W, 3) uint8 BGR image: part colours, Lambert-lit from the camera.

    ``levels > 0`` quantizes the lighting to that many steps (smaller image files).
    """
    light = np.clip(-normals[..., 2], 0.0, 1.0)[..., None]
    if levels > 0:
        light = np.round(light * levels) / levels
    return (PART_COLOURS[labels] * (0.35 + 0.65 * light)).astype(np.uint8)


def bodies_sheet(path: str | Path, *, bodies: Sequence[BodyModel] | None = None,
                 arm_down_deg: float = 60.0) -> np.ndarray:
    """Write a contact sheet of body models standing in the neutral pose, all to one scale.

    Parameters
    ----------
    path : str or Path
        Image file to write (any format OpenCV writes, e.g. ``.png``).
    bodies : sequence of BodyModel, optional
        Default: the 30 built-in bodies, in table order.
    arm_down_deg : float
        Arms lowered this far from the T-pose.

    Returns
    -------
    (H, W, 3) uint8 ndarray
        The sheet (BGR).
    """
    import cv2

    from .body import load_bodies, neutral_pose
    from .camera import look_at_camera

    bodies = load_bodies() if bodies is None else tuple(bodies)
    if not bodies:
        raise ValueError("bodies: need at least one body")
    w, h = SHEET_TILE
    eye = np.array(SHEET_EYE_M)
    cam = look_at_camera(eye, eye * [1.0, 1.0, 0.0], width=w, height=h, hfov_deg=SHEET_HFOV_DEG)
    rows = -(-len(bodies) // SHEET_COLUMNS)
    sheet = np.full((rows * h, SHEET_COLUMNS * w, 3), 255, np.uint8)
    floor_v = int(round(cam.project(np.zeros(3))[1]))
    for k, b in enumerate(bodies):
        labels, _, normals = render_buffers(b, neutral_pose(root_height_m=b.root_height_m,
                                                            arm_down_deg=arm_down_deg), cam)
        tile = np.where((labels > 0)[..., None], shade(labels, normals, levels=6), 255).astype(np.uint8)
        cv2.line(tile, (0, floor_v), (w - 1, floor_v), (200, 200, 200), 1)
        text = f"{b.id} {b.height_m * 100:.0f}cm {b.weight_kg:.0f}kg"
        cv2.putText(tile, text, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (40, 40, 40), 1, cv2.LINE_AA)
        r, c = divmod(k, SHEET_COLUMNS)
        sheet[r * h:(r + 1) * h, c * w:(c + 1) * w] = tile
    if not cv2.imwrite(str(path), sheet, [cv2.IMWRITE_PNG_COMPRESSION, 9]):
        raise ValueError(f"{path}: could not write the image (unknown extension or folder?)")
    return sheet
