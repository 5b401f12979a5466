"""Accuracy of distances to slivers (thin triangles): sdfprep and libigl against exact values.

    .venv/bin/python bench/sliver_accuracy.py table               # libigl's error by quality
    .venv/bin/python bench/sliver_accuracy.py scan --seeds 3000   # the hypothesis test's meshes

``table``: single triangles (length 1, height = quality, random pose), points within
1e-9..1e-2 of an edge; per quality, the worst |libigl - exact| over 60 points per offset (the
figures of ``tolerances.SLIVER_QUALITY``), and sdfprep's (``CertifiedDistance``) beside it.
``scan``: the soups of ``tests/test_geometry_twins.py::test_distances_on_slivers_are_exact``
(40 random triangles, qualities down to 10^quality_exp) for consecutive seeds: how many fail
that test's bound (1e-6 of the distance + 1e-10 of the mesh size), for sdfprep and for libigl,
and the largest excess over the distance term in units of the size. Exact values: rational
arithmetic (the test's reference). Accuracy, not speed: no timing.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import igl  # noqa: E402

from sdfprep import MeshSDF  # noqa: E402
from sdfprep.geometry.distance import CertifiedDistance  # noqa: E402
from tests.test_geometry_twins import (  # noqa: E402
    brute_force_distance,
    exact_point_triangle_sq,
    sliver_mesh,
)


def table(points_per_offset: int = 60) -> None:
    g = np.random.default_rng(2)
    f = np.array([[0, 1, 2]])
    offsets = range(-9, -1)
    print("worst |distance - exact| / length; columns: offset 1e-9 .. 1e-2 of the length")
    for lq in range(-2, -10, -1):
        igl_row, ours_row = [], []
        for logd in offsets:
            worst_igl = worst_ours = 0.0
            for _ in range(points_per_offset):
                q_, _r = np.linalg.qr(g.normal(size=(3, 3)))
                tri = (np.array([[0, 0, 0], [1.0, 0, 0], [g.random(), 10.0 ** lq, 0]]) @ q_.T
                       + g.normal(size=3))
                e = g.integers(0, 3)
                u, w = tri[e], tri[(e + 1) % 3]
                d = g.normal(size=3)
                p = u + g.random() * (w - u) + 10.0 ** logd * d / np.linalg.norm(d)
                exact = np.sqrt(float(exact_point_triangle_sq(p, *tri)))
                sq, _, _ = igl.point_mesh_squared_distance(p[None], tri, f)
                ours, _, _ = CertifiedDistance(tri, f).query(p[None])
                worst_igl = max(worst_igl, abs(np.sqrt(sq[0]) - exact))
                worst_ours = max(worst_ours, abs(ours[0] - exact))
            igl_row.append(f"{worst_igl:.0e}")
            ours_row.append(f"{worst_ours:.0e}")
        print(f"quality 1e{lq}  libigl  {' '.join(igl_row)}")
        print(f"               sdfprep {' '.join(ours_row)}")


def scan(seeds: int, start: int, quality_exp: float) -> None:
    fails_ours = fails_igl = 0
    worst = (-np.inf, None)
    for seed in range(start, start + seeds):
        g = np.random.default_rng(seed)
        v, f = sliver_mesh(g, 40, quality_exp)
        p = np.vstack([v[g.integers(0, len(v), 150)]
                       + g.normal(0, 10.0 ** g.uniform(-6, -1), (150, 3)),
                       g.uniform(-1.5, 1.5, (50, 3))])
        got = np.abs(MeshSDF(v, f, method="exact_winding").query(p).distance)
        ref = brute_force_distance(v, f, p)
        sq, _, _ = igl.point_mesh_squared_distance(p, v, f.astype(np.int64))
        size = np.ptp(v)
        bound = 1e-6 * ref + 1e-10 * size
        fails_ours += int(np.any(np.abs(got - ref) > bound))
        fails_igl += int(np.any(np.abs(np.sqrt(sq) - ref) > bound))
        excess = float(np.max((np.abs(got - ref) - 1e-6 * ref) / size))
        if excess > worst[0]:
            worst = (excess, seed)
    print(f"quality_exp {quality_exp}, seeds {start}..{start + seeds - 1}: "
          f"sdfprep fails the bound on {fails_ours}, libigl on {fails_igl}; sdfprep's largest "
          f"excess {worst[0]:.3g} of the size (bound 1e-10; seed {worst[1]})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("mode", choices=["table", "scan"])
    ap.add_argument("--seeds", type=int, default=300)
    ap.add_argument("--start", type=int, default=1000)
    ap.add_argument("--quality-exp", type=float, default=-9.0)
    a = ap.parse_args()
    if a.mode == "table":
        table()
    else:
        scan(a.seeds, a.start, a.quality_exp)


if __name__ == "__main__":
    main()
