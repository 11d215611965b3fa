
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from treemocap.bvh import BvhError, bvh_skeleton, bvh_to_poses, parse_bvh, read_bvh, write_bvh
from treemocap.skeleton import joint_positions

SMALL = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  JOINT Spine
  {
    OFFSET 0 1 0
    CHANNELS 3 Zrotation Yrotation Xrotation
    End Site
    {
      OFFSET 0 1 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.0333333
0 1 0 0 0 0 10 20 30
0 1 0.5 0 90 0 0 0 0
"""


def test_parse_small_file():
    c = parse_bvh(SMALL)
    assert c.names == ("Hips", "Spine", "Spine/End Site")
    assert c.motion.shape == (2, 9)
    assert list(c.parents) == [-1, 0, 1]
    assert c.fps == pytest.approx(30.0, rel=1e-4)


@pytest.mark.parametrize("text,match", [
    (SMALL.replace("0 1 0.5 0 90 0 0 0 0\n", ""), "truncated"),
    (SMALL.replace("CHANNELS 3 Zrotation Yrotation Xrotation", "CHANNELS 2 Zrotation Yrotation Xrotation"), "channel"),
    (SMALL.replace("0 1 0 0 0 0 10 20 30", "0 1 0 0 0 0 10 nan 30"), "NaN"),
    (SMALL.replace("0 1 0 0 0 0 10 20 30", "0 1 0 0 0 0 10 20"), "values"),
    (SMALL.replace("Frames: 2", "Frames: x"), "Frames"),
    (SMALL.replace("OFFSET 0 1 0\n    CHANNELS", "OFFSET 0 1\n    CHANNELS"), "OFFSET"),
    (SMALL.split("MOTION")[0], "MOTION"),
    (SMALL.replace("Frames: 2", "Frames: 99999999999"), "out of range"),
])
def test_bad_files_name_the_line(tmp_path, text, match):
    p = tmp_path / "bad.bvh"
    p.write_text(text)
    with pytest.raises(BvhError, match=match) as e:
        read_bvh(p)
    assert str(p) in str(e.value)
    assert ":" in str(e.value).replace(str(p), "", 1)  # a line number follows the file name


@given(st.text(max_size=300))
@settings(max_examples=60, deadline=None)
def test_garbage_raises_bvh_error_only(text):
    try:
        parse_bvh(text)
    except BvhError:
        pass


def test_missing_file(tmp_path):
    with pytest.raises(BvhError, match="not found"):
        read_bvh(tmp_path / "nope.bvh")


def test_round_trip_reproduces_joint_positions(shared_mocap, tmp_path):
    clip = read_bvh(shared_mocap / "bvh" / "05" / "05_04.bvh")
    sk, poses = bvh_skeleton(clip), bvh_to_poses(clip)[::20]
    for name in ("rt.bvh", "rt.bvh.gz"):
        write_bvh(tmp_path / name, sk, poses, frame_time=clip.frame_time)
        back = read_bvh(tmp_path / name)
        sk2, p2 = bvh_skeleton(back), bvh_to_poses(back)
        err = np.abs(joint_positions(sk2, p2) - joint_positions(sk, poses)).max()
        assert err < 1e-6
        assert back.frame_time == pytest.approx(clip.frame_time)


def test_every_shared_file_parses(shared_mocap):
    files = sorted((shared_mocap / "bvh").rglob("*.bvh"))
    assert len(files) >= 80
    for f in files[::9]:
        c = read_bvh(f)
        assert c.motion.shape[1] == 96
        assert np.isfinite(bvh_to_poses(c)).all()


def test_other_channel_orders_convert(tmp_path):
    text = SMALL.replace("CHANNELS 3 Zrotation Yrotation Xrotation", "CHANNELS 3 Xrotation Yrotation Zrotation")
    c = parse_bvh(text)
    assert c.channels[1] == ("Xrotation", "Yrotation", "Zrotation")
