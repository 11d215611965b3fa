import numpy as np
import pytest

from treemocap.cache import CacheError
from treemocap.silhouette import LEVEL_SHAPES, masks_to_runs, runs_to_masks
from treemocap.camera import default_camera, rolled_camera
from treemocap.tree import (ANCHOR_STEP_M, WHOLE_HEIGHT_M, WHOLE_MARGIN, TreeConfig, canonical_anchor, foot_pixels,
                            load_tree, pair_xor, save_tree, tree_key, tree_sheet, tree_summary)


def test_pair_xor_matches_masks():
    rng = np.random.default_rng(0)
    masks = rng.random((6, 24, 32)) > 0.6
    runs = masks_to_runs(masks)
    a, b = np.array([0, 1, 2, 5]), np.array([3, 1, 4, 0])
    want = [(masks[i] ^ masks[j]).sum() for i, j in zip(a, b)]
    assert list(pair_xor(runs, a, b)) == want


def test_diameter_bound_holds_at_every_level(small_tree):
    rng = np.random.default_rng(1)
    th = small_tree.info["thresholds"]
    for lv, level in enumerate(small_tree.levels):
        area = LEVEL_SHAPES[lv][0] * LEVEL_SHAPES[lv][1]
        if lv < 2:
            below = small_tree.levels[lv + 1]
            members = [below.rep[level.children(i)] for i in range(len(level))]
        else:
            members = [small_tree.leaf_poses[level.child_offsets[i]:level.child_offsets[i + 1]]
                       for i in range(len(level))]
        # the bound is on the level's own resolution: re-render members from their poses' runs
        from treemocap.render import render_silhouettes
        from treemocap.body import get_body
        from treemocap.silhouette import pyramid

        big = [m for m in members if m.size >= 2]
        assert big, f"level {lv} has no cluster with two members"
        sample = [big[i] for i in rng.choice(len(big), size=min(40, len(big)), replace=False)]
        poses = np.concatenate(sample)
        sil = render_silhouettes(get_body("M04"), small_tree.poses[poses].astype(np.float64), small_tree.camera)
        lvl = np.stack([pyramid(s)[lv] for s in sil])
        at = 0
        for m in sample:
            g = lvl[at:at + m.size]
            at += m.size
            x = (g[:, None] ^ g[None, :]).sum(axis=(2, 3)) / area
            assert x.max() <= th[lv] + 1e-9, (lv, x.max())


def test_every_pose_reachable_exactly_once(small_tree):
    t = small_tree
    seen = []
    for top in range(len(t.levels[0])):
        for mid in t.levels[0].children(top):
            for bot in t.levels[1].children(mid):
                seen.extend(t.leaf_poses[t.levels[2].child_offsets[bot]:t.levels[2].child_offsets[bot + 1]])
    assert sorted(seen) == list(range(t.n_poses))
    for lv in (1, 2):
        par = t.levels[lv].parent
        assert np.all(np.diff(par) >= 0) and par.min() >= 0


def test_node_silhouette_is_its_representative(small_tree):
    from treemocap.body import get_body
    from treemocap.render import render_silhouettes

    lv = small_tree.levels[2]
    i = len(lv) // 2
    sil = render_silhouettes(get_body("M04"), small_tree.poses[[lv.rep[i]]].astype(np.float64), small_tree.camera)
    assert (runs_to_masks(lv.runs.subset([i]))[0] == sil[0]).mean() > 0.999


def test_save_load_and_corruption(small_tree, tmp_path):
    p = tmp_path / "t.npz"
    save_tree(p, small_tree, key="abc")
    back = load_tree(p, key="abc")
    assert [len(l) for l in back.levels] == [len(l) for l in small_tree.levels]
    assert np.array_equal(back.levels[1].runs.row, small_tree.levels[1].runs.row)
    with pytest.raises(CacheError, match="stale"):
        load_tree(p, key="other")
    data = bytearray(p.read_bytes())
    data[len(data) // 2] ^= 0xFF
    p.write_bytes(bytes(data))
    with pytest.raises(CacheError, match="corrupt|checksum"):
        load_tree(p)
    s = tree_summary(small_tree)
    assert s["nodes"][0] <= s["nodes"][1] <= s["nodes"][2] <= s["poses"]
    tree_sheet(small_tree, tmp_path / "sheet.png", rows=2, children=3)
    assert (tmp_path / "sheet.png").stat().st_size > 1000


def _whole(cam, ground):
    uv = cam.project(np.stack([ground, ground + [0.0, WHOLE_HEIGHT_M, 0.0]]))
    return uv[1, 1] >= 0 and uv[0, 1] <= (1 - WHOLE_MARGIN) * cam.height


def test_canonical_anchor_shows_a_standing_person_whole():
    cam = default_camera()  # 4:3: the origin, 3 m ahead, shows the feet
    anchor, facing = canonical_anchor(cam)
    assert np.allclose(anchor, 0.0) and facing == pytest.approx(0.0)
    wide = default_camera(1280, 720)  # 16:9: the feet at 3 m are at the bottom edge
    assert not _whole(wide, np.zeros(3))
    anchor, facing = canonical_anchor(wide)
    assert anchor[1] == 0.0 and anchor[0] == pytest.approx(0.0) and facing == pytest.approx(0.0)
    assert _whole(wide, anchor)
    assert not _whole(wide, anchor + [0.0, 0.0, ANCHOR_STEP_M])  # the nearest such place
    assert 3.0 < wide.world_to_camera(anchor)[2] < 3.6


def test_foot_pixels():
    m = np.zeros((2, 20, 30), bool)
    m[0, 5:15, 10:14] = True
    m[0, 17, 3] = True  # a lone noise pixel is ignored
    assert np.allclose(foot_pixels(m)[0], [11.5, 14.5])
    assert np.isnan(foot_pixels(m)[1]).all()


@pytest.mark.parametrize("seed", range(4))
def test_foot_pixels_match_their_definition(seed):
    """The lowest row with two or more pixels; the middle of the columns it and three rows above cover."""
    rng = np.random.default_rng(seed)
    m = rng.random((60, 24, 32)) < rng.uniform(0.002, 0.3, (60, 1, 1))
    got = foot_pixels(m)
    for i in range(len(m)):
        rows = np.flatnonzero(m[i].sum(axis=1) >= 2)
        if rows.size == 0:
            assert np.isnan(got[i]).all()
            continue
        v = rows[-1]
        cols = np.flatnonzero(m[i, max(0, v - 3):v + 1].any(axis=0))
        assert tuple(got[i]) == (0.5 * (cols[0] + cols[-1]), v + 0.5)


def test_a_rolled_camera_shares_its_level_twins_tree_key():
    level = default_camera()
    rolled = rolled_camera(level, 4.0)
    pitched = default_camera(height_m=1.2)
    keys = [tree_key("M04", c, TreeConfig(), "db") for c in (level, rolled, pitched)]
    assert keys[0] == keys[1] != keys[2]
