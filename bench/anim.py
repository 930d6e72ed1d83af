"""Per-frame cost of the animation runtime (§4: everything O(1) per frame).

Measures, per frame, on the MakeHuman avatar (or a synthetic VRM-named skeleton
when ../shared/assets is absent):

* ``solve``: spine + shoulder extension + two-arm analytic IK (plain floats);
* ``noise``: Perlin noise for every driven joint, as local quaternions;
* ``per_frame_ik``: the whole per-frame path for the whole driven skeleton
  (staggered target sampling, animator track, spine, clavicles, two-arm IK,
  fingers, noise): the paper's runtime cost;
* ``joint_space``: the default playback (solved keys, staggered eased slerp of
  every driven joint, noise).

Prints median and minimum microseconds per frame (the machine is shared, so the
minimum is the better estimate of the code's own cost) and both as ratios to the
100 us goal.  Frame times are numpy scalars from ``np.linspace``, as the
``animate`` command's are from ``np.arange`` (the runtime converts them to floats:
numpy-scalar arithmetic made the per-frame solve about twice as slow).  The last
row, a fixed tiny numpy product, shows how loaded the machine was during the run.
Usage: ``python bench/anim.py [--frames N] [--clip NAME]``.
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
warnings.filterwarnings("ignore")

from pipeline.anim.clip import load_clip  # noqa: E402
from pipeline.anim.runtime import Animator, AnimOptions  # noqa: E402
from pipeline.anim.skeleton import Skeleton  # noqa: E402

MAKEHUMAN = Path(__file__).resolve().parents[2] / "shared/assets/makehuman_female/mh_female_ponytail.glb"


def timeit(fn, args_list, repeat=5):
    s = []
    for _ in range(repeat):
        for a in args_list:
            t0 = time.perf_counter()
            fn(a)
            s.append(time.perf_counter() - t0)
    s = np.array(s) * 1e6
    return float(np.median(s)), float(np.min(s)), float(np.percentile(s, 10))


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--clip", default="POINT")
    args = ap.parse_args()
    if MAKEHUMAN.is_file():
        from pipeline.gltf.io import load

        asset, label = load(MAKEHUMAN), "MakeHuman mh_female_ponytail.glb (163 joints)"
    else:
        from tests.builders import humanoid

        asset, label = humanoid(), "synthetic VRM skeleton"
    sk = Skeleton.from_asset(asset)
    clip = load_clip(args.clip)
    an = Animator(sk, clip, AnimOptions())
    an_ik = Animator(sk, clip, AnimOptions(interpolation="ik"))
    ts = list(np.linspace(0.0, an.duration, args.frames))
    solver = an_ik.solver
    targets = [an_ik._targets_at(t) for t in ts]

    rows = [
        ("solve (spine + clavicles + 2-arm IK)", timeit(lambda A: solver.solve(A, {}), targets)),
        ("noise (all driven joints)", timeit(an.noise.quats, ts)),
        ("per_frame_ik (whole skeleton)", timeit(an_ik.pose, ts)),
        ("joint_space (default playback)", timeit(an.pose, ts)),
    ]
    # a fixed numpy reference to show how loaded the machine was
    x = np.random.default_rng(0).normal(size=(46, 4))
    ref = timeit(lambda _: x @ x.T, ts)
    print(f"anim runtime per-frame cost: {label}, {len(an.nodes)} driven joints, clip {clip.name}, {args.frames} frames x 5")
    print(f"python {platform.python_version()}, numpy {np.__version__}, {platform.machine()}")
    print(f"{'path':40s} {'median us':>10s} {'p10 us':>8s} {'min us':>8s} {'med/100us':>10s} {'min/100us':>10s}")
    for name, (med, mn, p10) in rows:
        print(f"{name:40s} {med:10.1f} {p10:8.1f} {mn:8.1f} {med / 100.0:10.2f} {mn / 100.0:10.2f}")
    print(f"{'(reference: one 46x4 numpy matmul)':40s} {ref[0]:10.1f} {ref[2]:8.1f} {ref[1]:8.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
