"""fix_mmap_threshold: a loader that frees full-size frames per episode keeps little resident memory."""

import os
import subprocess
import sys

import pytest

# Mimics the AVD, policy and world-model loaders: read an episode's full-size frames (10-39 of
# 180x320), keep them resized to 48x80 (torch's bilinear path, with float temporaries), free them.
LOADER = """
import sys, numpy as np, psutil
if sys.argv[1] == "fixed":
    from swmctl.utils.memory import fix_mmap_threshold
    assert fix_mmap_threshold()
from swmctl.model.batching import resize_frames
rss0 = psutil.Process().memory_info().rss
rng = np.random.default_rng(0)
kept = []
for i in range(300):
    full = np.full((int(rng.integers(10, 40)), 180, 320, 3), i % 255, np.uint8)
    kept.append(resize_frames(full, (48, 80)))
    del full
print(psutil.Process().memory_info().rss - rss0, sum(k.nbytes for k in kept))
"""


def growth(mode: str) -> tuple[int, int]:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    out = subprocess.run([sys.executable, "-c", LOADER, mode], capture_output=True, text=True, check=True, env=env)
    rss, kept = out.stdout.split()
    return int(rss), int(kept)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc")
def test_a_fixed_mmap_threshold_gives_freed_frames_back():
    (fixed, kept), (default, _) = growth("fixed"), growth("default")
    assert fixed < 1.5 * kept  # the kept frames and little else
    assert default > 1.8 * fixed  # without it the freed full-size frames stay resident (measured 2.8x)
