"""Benchmark: core-seconds to sample and sign one hand-object sample (40,000 points).

Run:  .venv/bin/python bench/bench_sample.py            (about 3-5 minutes)
      .venv/bin/python bench/bench_sample.py --quick    (smaller baseline subsets)

Everything runs pinned to ONE thread and is timed with process CPU time (core-seconds), and
every figure is printed as a ratio against baselines measured in the same run, because the
machines are noisy and absolute times drift. Compared, for the same 40,000 points against a
hand of 1,552 faces (MANO topology stand-in, closed) and objects of ~1k, ~10k and ~30k faces
(a closed two-part mug), the ~10k mug with 0.5 % of its faces removed (open), the ~10k mug
stored twice like most ShapeNetCore.v2 models (every triangle with a reversed twin, mixed
order, twins on duplicated positions: 20k faces as stored) and the synthetic tree's messy
camera model (~29k faces as stored: 196 loose overlapping parts, a third of them two-sided,
flipped faces, holes, non-manifold fins), and a ~30k-face open bowl with a non-manifold fin
(thousands of points whose winding number is near 0.5 and needs an exact value):

* sdfprep ``sample_sdf``: point generation, certified distances, signs (after reducing
  twin faces) and nearest hand triangle for both meshes (the double-sided test is timed
  separately, per new mesh);
* floor: bare open3d ``RaycastingScene.compute_distance`` of the same points to both meshes
  (unsigned distance, no sign);
* trimesh: ``trimesh.proximity.signed_distance`` of the same points to both meshes (a
  straightforward pipeline; needs ``rtree``, in the dev extra). It is slow, so it runs on a
  subset of the points and is scaled linearly to 40,000 (the subset size is printed). Its
  signs are meaningless on two-sided meshes.

Goals (issue 11): no row above 1.5 core-s per 40,000 points; the ~10k closed row no slower
than before certified distances and twin reduction (``bench/bench_sample_ab.py`` compares
with an older revision in the same run).
"""

from __future__ import annotations

import argparse
import os
import sys

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from _common import cpu, mug, open_variant  # noqa: E402

import sdfprep  # noqa: E402
from sdfprep.synthetic.mano import synthetic_hand_mesh  # noqa: E402
from sdfprep.synthetic.obman import messy_open_model  # noqa: E402
from sdfprep.synthetic.shapes import doubled  # noqa: E402

sdfprep.pin_threads(1)


def floor_distance(hv, hf, ov, of, points):
    import open3d as o3d

    total = 0.0
    for v, f in ((hv, hf), (ov, of)):
        scene = o3d.t.geometry.RaycastingScene()
        c = 0.5 * (v.min(0) + v.max(0))
        scene.add_triangles(o3d.core.Tensor((v - c).astype(np.float32)),
                            o3d.core.Tensor(f.astype(np.uint32)))
        d = scene.compute_distance(o3d.core.Tensor((points - c).astype(np.float32)), nthreads=1)
        total += float(d.numpy().sum())
    return total


def trimesh_pipeline(hv, hf, ov, of, points):
    import trimesh

    h = trimesh.Trimesh(hv, hf, process=False)
    o = trimesh.Trimesh(ov, of, process=False)
    # trimesh: positive inside; negate to sdfprep's convention
    return (-trimesh.proximity.signed_distance(h, points),
            -trimesh.proximity.signed_distance(o, points))


def bench_objects(palm):
    """The benchmark's objects {name: (vertices (V, 3) metres, faces (F, 3))}, near the palm."""
    at = palm + [0.0, 0.05, 0.0]
    objects = {
        "~1k faces": mug(64, 24, 16, at),
        "~10k faces": mug(256, 96, 48, at),
        "~30k faces": mug(512, 192, 72, at),
    }
    objects["~10k faces, open"] = open_variant(*objects["~10k faces"])
    objects["~10k, doubled"] = doubled(*objects["~10k faces"], order="mixed", seed=0,
                                       duplicate_vertices=True)
    cv, cf = messy_open_model()
    objects["~30k messy"] = (cv * 0.12 + at, cf)  # unit diagonal -> 12 cm
    objects["~30k bowl + fin"] = open_bowl_with_fin(at)
    return objects


def open_bowl_with_fin(centre):
    """A ~30k-face open spherical bowl with one non-manifold fin: signed by winding numbers,
    with thousands of points near 0.5 (the rim's spanning surface) that need exact values:
    the case that took 30+ s with the O(points x faces) exact pass."""
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=6, radius=0.06)
    v, f = np.asarray(m.vertices), np.asarray(m.faces)
    f = f[v[f].mean(axis=1)[:, 2] < -0.27 * 0.06]  # the lower ~37 %: an open bowl
    fin = np.array([[f[0, 0], f[0, 1], len(v)]])  # a third face on an existing edge
    v = np.vstack([v, v[f[0, 0]] + [0.0, 0.0, 0.02]])
    return v + centre, np.vstack([f, fin])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=3, help="best of N for the fast methods")
    ap.add_argument("--ds-repeat", type=int, default=2,
                    help="best of N for the double-sided test (each run is ~1 s)")
    ap.add_argument("--quick", action="store_true", help="smaller trimesh subsets")
    ap.add_argument("--skip-double-sided", action="store_true")
    args = ap.parse_args(argv)

    hv, hf = synthetic_hand_mesh("right")
    objects = bench_objects(hv.mean(axis=0))
    subset = 2_000 if args.quick else 8_000

    print(f"sdfprep {sdfprep.__version__}, numpy {np.__version__}, 1 thread, process CPU time")
    print(f"hand: {len(hf)} faces (closed MANO-topology stand-in)\n")
    header = (f"{'object':<18}{'faces':>7}{'method':>17}{'sdfprep s':>11}"
              f"{'floor s':>9}{'trimesh s':>11}{'x floor':>9}{'trimesh/sdfprep':>17}"
              f"{'dbl-sided s':>13}")
    print(header)
    print("-" * len(header))
    rows = []
    for name, (ov, of) in objects.items():
        sdf_t, samples = cpu(
            lambda ov=ov, of=of: sdfprep.sample_sdf(hv, hf, ov, of, seed=0, threads=1),
            args.repeat)
        pts = samples.points
        floor_t, _ = cpu(lambda ov=ov, of=of, pts=pts: floor_distance(hv, hf, ov, of, pts),
                         args.repeat)
        sel = np.random.default_rng(1).choice(len(pts), subset, replace=False)
        tm_t, (tm_h, tm_o) = cpu(
            lambda ov=ov, of=of, pts=pts, sel=sel: trimesh_pipeline(hv, hf, ov, of, pts[sel]), 1)
        tm_t *= len(pts) / subset
        ds_t = float("nan")
        if not args.skip_double_sided:
            ds_t, _ = cpu(lambda ov=ov, of=of: sdfprep.double_sided_test(ov, of),
                          args.ds_repeat)
        method = samples.sign_method["object"]
        rows.append((name, len(of), method, sdf_t, floor_t, tm_t, ds_t))
        print(f"{name:<18}{len(of):>7}{method:>17}{sdf_t:>11.3f}{floor_t:>9.3f}"
              f"{tm_t:>11.2f}{sdf_t / floor_t:>9.2f}{tm_t / sdf_t:>17.1f}{ds_t:>13.2f}")
        # sanity: trimesh's signs agree with ours away from the surface
        far = np.abs(samples.sdf_obj[sel]) > 1e-4
        agree = (np.sign(tm_o[far]) == np.sign(samples.sdf_obj[sel][far])).mean()
        if agree < 0.99:
            print(f"    note: trimesh sign agreement with sdfprep on this object: {agree:.4f}")
        inside = (samples.sdf_obj[samples.source_mesh == 1] < 0).mean()
        print(f"    object points inside the object: {100 * inside:.1f} %, exact winding "
              f"evaluations: {samples.exact_winding_points}")
    hand_ds, _ = (cpu(lambda: sdfprep.double_sided_test(hv, hf), args.ds_repeat)
                  if not args.skip_double_sided else (float("nan"), None))
    print(f"\ndouble-sided test of the hand ({len(hf)} faces): {hand_ds:.2f} s")
    worst = max(r[3] for r in rows)
    print(f"slowest row: {worst:.3f} core-s per 40,000 points (goal <= 1.5)")
    print("goals: sdfprep <= 0.4 s at ~10k faces, >= 10x faster than trimesh, <= 4x the floor; "
          "double-sided <= 1.5 s per new mesh")
    return rows


if __name__ == "__main__":
    main()
