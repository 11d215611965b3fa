import csv
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from treemocap import body
from treemocap.body import (PART_JOINTS, PARTS, get_body, load_bodies, loosened, neutral_pose,
                            posed_vertices, select_body)
from treemocap.skeleton import INDEX, N_ROT, angle_slice, forward_kinematics

SHARED_DATA = Path(__file__).resolve().parents[3] / "shared" / "data"  # ../shared beside the checkout
SHARED_CSV = SHARED_DATA / "bodies" / "body_sizes.csv"
CMU_07 = SHARED_DATA / "mocap" / "bvh" / "07" / "07_01.bvh"


def standing(b):
    return posed_vertices(b, neutral_pose(root_height_m=b.root_height_m))


def test_thirty_bodies_by_group():
    bodies = load_bodies()
    assert len(bodies) == 30
    assert Counter(b.group for b in bodies) == {"men": 10, "women": 14, "children": 6}
    assert len({b.id for b in bodies}) == 30


@pytest.mark.skipif(not SHARED_CSV.exists(), reason="shared body table not present")
def test_packaged_table_matches_shared_table():
    assert body.SIZES_CSV.read_text() == SHARED_CSV.read_text()


def test_sizes_come_from_the_table():
    with open(body.SIZES_CSV, newline="") as f:
        rows = {r["id"]: r for r in csv.DictReader(f)}
    for b in load_bodies():
        r = rows[b.id]
        assert b.jis_code == r["jis_code"]
        assert b.chest_m == pytest.approx(float(r["chest_cm"]) / 100)
        assert b.hip_m == pytest.approx(float(r["hip_cm"]) / 100)


def test_standing_height_matches_table_within_2_percent():
    for b in load_bodies():
        v = standing(b)
        assert v[:, 1].min() == pytest.approx(0.0, abs=1e-4)  # feet on the floor
        assert v[:, 1].max() == pytest.approx(b.height_m, rel=0.02)


def test_children_have_larger_heads():
    def head_fraction(b):
        pos = forward_kinematics(b.skeleton, neutral_pose())[0]
        return (pos[INDEX["HeadTop"], 1] - pos[INDEX["Head"], 1]) / b.height_m

    assert head_fraction(get_body("C01")) > head_fraction(get_body("C06")) > head_fraction(get_body("M03"))


def test_weights_plausible_and_ordered():
    by_id = {b.id: b for b in load_bodies()}
    for b in by_id.values():
        lo, hi = {"men": (50, 100), "women": (40, 75), "children": (12, 50)}[b.group]
        assert lo < b.weight_kg < hi, b.id
    # Same height, bigger girths -> heavier.
    assert by_id["W04"].weight_kg < by_id["W06"].weight_kg < by_id["W09"].weight_kg


def test_parts_are_closed_and_outward():
    b = get_body("M01")
    assert 1000 <= b.n_triangles <= 3000
    assert set(np.unique(b.triangle_part)) == set(range(1, len(PARTS) + 1))
    v = standing(b).astype(np.float64)
    for label in range(1, len(PARTS) + 1):
        tris = b.triangles[b.triangle_part == label]
        directed = Counter()
        for t in tris:
            for k in range(3):
                directed[(t[k], t[(k + 1) % 3])] += 1
        assert max(directed.values()) == 1, PARTS[label - 1]
        # Every edge is used once each way: shared by exactly two consistently wound triangles.
        assert all(directed[(j, i)] == 1 for i, j in directed), PARTS[label - 1]
        p = v[tris]
        volume = np.einsum("ij,ij->i", p[:, 0], np.cross(p[:, 1], p[:, 2])).sum() / 6
        assert volume > 0, PARTS[label - 1]


def test_posed_vertices_follow_their_joint():
    b = get_body("W05")
    rng = np.random.default_rng(3)
    poses = rng.normal(0, 0.5, (4, 78))
    v = posed_vertices(b, poses)
    pos, rot = forward_kinematics(b.skeleton, poses)
    k = 123
    j = b.vertex_joint[k]
    want = rot[:, j] @ b.vertices_local[k].astype(np.float64) + pos[:, j]
    np.testing.assert_allclose(v[:, k], want, atol=1e-5)
    assert posed_vertices(b, poses[0]).shape == (b.n_vertices, 3)


def test_part_joints_move_their_part():
    b = get_body("M05")
    rest = neutral_pose()
    v0 = posed_vertices(b, rest)
    for part, joints in PART_JOINTS.items():
        assert all(INDEX[j] < N_ROT for j in joints)
        pose = rest.copy()
        pose[angle_slice(joints[-1])] += 0.4
        moved = np.linalg.norm(posed_vertices(b, pose) - v0, axis=1) > 1e-3
        label = PARTS.index(part) + 1
        in_part = np.zeros(b.n_vertices, bool)
        in_part[b.triangles[b.triangle_part == label].ravel()] = True
        assert moved[in_part].any(), part


def test_loose_clothes_widen_their_parts_and_keep_the_joints():
    b = get_body("W06")
    loose = loosened(b, 0.03, ("torso", "l_thigh", "r_thigh"))
    assert loose.skeleton is b.skeleton and loose.id == b.id
    v, lv = standing(b), standing(loose)
    labels = b.triangle_part
    for part, moved in (("torso", True), ("l_thigh", True), ("head", False), ("l_foot", False)):
        idx = np.unique(b.triangles[labels == 1 + PARTS.index(part)])
        width = np.ptp(v[idx, 2])  # depth extent: no limb joins a part front or back
        assert np.ptp(lv[idx, 2]) - width == pytest.approx(0.06 if moved else 0.0, abs=0.004), part
        assert np.ptp(lv[idx, 1]) == pytest.approx(np.ptp(v[idx, 1]), abs=0.002), part  # no longer
    assert lv[:, 1].min() == pytest.approx(0.0, abs=1e-4)  # the soles stay
    assert loosened(b, 0.0, ("torso",)).vertices_local.tolist() == b.vertices_local.tolist()
    with pytest.raises(ValueError, match="thickness_m"):
        loosened(b, -0.01, ("torso",))
    with pytest.raises(ValueError, match="unknown body parts"):
        loosened(b, 0.01, ("cape",))


def test_select_body_exact_and_nearest():
    for b in load_bodies():
        got = select_body(height=b.height_m, chest=b.chest_m, waist=b.waist_m, hip=b.hip_m,
                          weight=b.weight_kg)
        assert got.id == b.id
    assert select_body(height=1.0).id == "C01"
    assert select_body(height=1.84, chest=1.01).id == "M10"


def test_select_body_and_get_body_errors():
    with pytest.raises(ValueError, match="at least one"):
        select_body()
    with pytest.raises(ValueError, match="height"):
        select_body(height=-1.0)
    with pytest.raises(ValueError, match="M01"):
        get_body("X99")
    assert get_body("C03").height_m == pytest.approx(1.20)


@pytest.mark.skipif(not CMU_07.exists(), reason="CMU mocap folder not present")
def test_bone_directions_follow_cmu_template():
    from treemocap.bvh import bvh_skeleton, read_bvh

    cmu = bvh_skeleton(read_bvh(CMU_07)).offsets
    ours = get_body("M03").skeleton.offsets
    for j in range(len(ours)):
        if np.linalg.norm(cmu[j]) < 1e-9:
            assert np.linalg.norm(ours[j]) == 0
            continue
        cos = cmu[j] @ ours[j] / np.linalg.norm(cmu[j]) / np.linalg.norm(ours[j])
        assert cos > 0.99  # symmetrized, so a degree or so off


def test_floor_follows_a_drifting_capture_floor_and_keeps_a_hop():
    from treemocap.body import mesh_floor, put_on_floor

    b = get_body("M02")
    n = 90                                               # 3 s at 30 fps
    p = np.repeat(neutral_pose(root_height_m=1.0)[None], n, axis=0)
    p[:, 1] += np.linspace(0.0, 0.12, n)                 # the capture floor rises 12 cm
    p[40:46, 1] += 0.10                                  # a 0.2 s hop
    out = put_on_floor(b, p, per_frame=False, window=30)
    low = mesh_floor(b, out)
    calm = np.r_[0:35, 51:n]
    assert np.abs(low[calm]).max() < 0.015               # on the floor (a 4 cm/s drift lags 1 cm)
    assert low[40:46].min() > 0.08                       # the hop still leaves it
    once = mesh_floor(b, put_on_floor(b, p, per_frame=False))
    assert once[calm].max() > 0.1                        # one shift leaves the end floating
    with pytest.raises(ValueError, match="window"):
        put_on_floor(b, p, per_frame=False, window=0)
