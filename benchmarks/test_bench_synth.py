"""Benchmark of synthetic scene writing at 640 x 480 (render, shading, shadow, noise, mp4, masks).

Run: ``.venv/bin/pytest benchmarks/test_bench_synth.py --benchmark-enable -o addopts=""``.
Frames per second (from the median) are in ``extra_info``. One process; OpenCV's encoder
may use more threads.
"""

from __future__ import annotations

import pytest

from treemocap import synth
from treemocap.body import get_body

N_FRAMES = 60


@pytest.mark.parametrize("shadow", [True, False])
def test_synthesize_640x480(benchmark, tmp_path, shadow):
    get_body(synth.DEFAULT_BODY)  # build the body models outside the timing
    cfg = synth.SynthConfig(frames=(0, N_FRAMES), shadow=shadow, background_frames=1)
    synth.synthesize(tmp_path, motion="mixed", config=synth.SynthConfig(frames=(0, 2), background_frames=1))
    benchmark.pedantic(synth.synthesize, args=(tmp_path,), kwargs={"motion": "mixed", "config": cfg},
                       rounds=3, warmup_rounds=0)
    benchmark.extra_info["frames_per_second"] = round(N_FRAMES / benchmark.stats.stats.median, 1)
