"""Benchmarks of the pose database: the 5-degree rule on a few clips, and the full build.

Run: ``.venv/bin/pytest benchmarks/test_bench_mocap.py --benchmark-enable -o addopts=""``.
The full build on the shared data (read, 5-degree rule, game poses, headings; no cache) is
marked ``slow`` and runs only with ``TREEMOCAP_BENCH_SLOW=1`` so ``make bench-fast`` skips
it; it reports the median of 3 rounds and the pose counts in ``extra_info``.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from treemocap import mocap
from treemocap.cache import mocap_dir

CLIPS = ("01/01_02.bvh", "06/06_13.bvh", "05/05_18.bvh")


def _data():
    try:
        return mocap_dir()
    except ValueError:
        pytest.skip("shared mocap data not found")


def test_distinct_poses_three_clips(benchmark):
    parts = [mocap.load_clip(_data() / "bvh" / rel)[0][:, 3:] for rel in CLIPS]
    angles = np.concatenate(parts)
    angles = angles[:, mocap.active_channels(angles)]
    seq = np.repeat(np.arange(len(parts)), [len(p) for p in parts])
    mocap.distinct_poses(angles[:100])  # compile outside the timing
    kept = benchmark(mocap.distinct_poses, angles, sequences=seq)
    benchmark.extra_info.update(frames=len(angles), kept=len(kept))


@pytest.mark.slow
@pytest.mark.skipif(not os.environ.get("TREEMOCAP_BENCH_SLOW"), reason="set TREEMOCAP_BENCH_SLOW=1")
def test_build_pose_database_full(benchmark):
    folder = _data()
    mocap.distinct_poses(np.zeros((2, 3)))  # compile outside the timing
    db = benchmark.pedantic(mocap.build_pose_database, args=(folder,), rounds=3, warmup_rounds=0)
    benchmark.extra_info.update(clips=len(db.clips), frames=db.frames_read, body=db.n_body,
                                game=db.n_game, total=len(db),
                                megabytes=round(db.angles.nbytes / 1e6, 1))
