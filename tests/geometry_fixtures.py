"""Small meshes with known answers, built inline (no files), and DeepSDF-like query points.

Everything is deterministic (seeded) and about unit size, so "normalised units" and the
meshes' own units coincide to within a factor ~1.
"""

from __future__ import annotations

import math

import numpy as np
import trimesh


def rng(seed: int = 0) -> np.random.Generator:
    return np.random.Generator(np.random.PCG64(seed))


def box(extents=(1.0, 0.8, 0.6), centre=(0.0, 0.0, 0.0)):
    m = trimesh.creation.box(extents=extents)
    return np.asarray(m.vertices) + np.asarray(centre), np.asarray(m.faces)


def box_sdf(points, extents=(1.0, 0.8, 0.6), centre=(0.0, 0.0, 0.0)):
    """Exact SDF of an axis-aligned box, negative inside."""
    q = np.abs(np.asarray(points) - centre) - np.asarray(extents) / 2.0
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
    inside = np.minimum(q.max(axis=1), 0.0)
    return outside + inside


def sphere(subdivisions=4, radius=1.0, centre=(0.0, 0.0, 0.0)):
    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return np.asarray(m.vertices) + np.asarray(centre), np.asarray(m.faces)


def capsule(p0, p1, radius, count=(24, 24)):
    """A closed capsule mesh from p0 to p1 (trimesh builds it along +z)."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    axis = p1 - p0
    height = float(np.linalg.norm(axis))
    m = trimesh.creation.capsule(height=height, radius=radius, count=count)
    # trimesh's capsule spans z in [-height/2 - r, height/2 + r], centred at the origin
    z = np.array([0.0, 0.0, 1.0])
    T = trimesh.geometry.align_vectors(z, axis / height)
    T[:3, 3] = 0.5 * (p0 + p1)
    m.apply_transform(T)
    return np.asarray(m.vertices), np.asarray(m.faces)


def capsule_sdf(points, p0, p1, radius):
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    d = p1 - p0
    t = np.clip(((points - p0) @ d) / (d @ d), 0.0, 1.0)
    return np.linalg.norm(points - (p0 + t[:, None] * d), axis=1) - radius


def concatenate(*meshes):
    """Several closed parts in one vertex/face list (no boolean union: parts overlap)."""
    verts, faces, off = [], [], 0
    for v, f in meshes:
        verts.append(v)
        faces.append(f + off)
        off += len(v)
    return np.vstack(verts), np.vstack(faces)


def capsule_union():
    """Three overlapping closed capsules (a tripod); analytic union SDF available."""
    caps = [((-0.6, 0.0, 0.0), (0.6, 0.0, 0.0), 0.25),
            ((0.0, -0.5, -0.2), (0.0, 0.5, 0.3), 0.2),
            ((-0.3, -0.3, -0.5), (0.4, 0.3, 0.5), 0.15)]
    mesh = concatenate(*(capsule(a, b, r) for a, b, r in caps))
    return mesh, caps


def mug():
    """Cylinder body plus a torus handle that pierces the body wall: ray parity fails here."""
    body = trimesh.creation.cylinder(radius=0.4, height=1.0, sections=64)
    handle = trimesh.creation.torus(major_radius=0.3, minor_radius=0.08,
                                    major_sections=48, minor_sections=16)
    handle.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    handle.apply_translation([0.45, 0.0, 0.0])  # the torus ring passes through the wall
    return concatenate((np.asarray(body.vertices), np.asarray(body.faces)),
                       (np.asarray(handle.vertices), np.asarray(handle.faces)))


def open_sphere(subdivisions=4):
    """A sphere with two holes (faces removed near both poles): an open mesh."""
    v, f = sphere(subdivisions)
    z = v[f].mean(axis=1)[:, 2]
    return v, f[(z < 0.85) & (z > -0.9)]


def deepsdf_points(vertices, faces, n_surface=4000, n_uniform=600, seed=0, scale=None):
    """Query points like the reference sampler's: two noise levels around the surface + uniform.

    ``scale`` (default: the mesh's bounding radius) sets the noise levels' unit.
    """
    g = rng(seed)
    m = trimesh.Trimesh(vertices, faces, process=False)
    centre = 0.5 * (vertices.min(0) + vertices.max(0))
    radius = scale or float(np.linalg.norm(vertices - centre, axis=1).max())
    surf, _ = trimesh.sample.sample_surface(m, n_surface, seed=seed)
    pts = [surf + g.normal(0, 0.0707 * radius, surf.shape),
           surf + g.normal(0, 0.0224 * radius, surf.shape),
           centre + g.uniform(-radius, radius, (n_uniform, 3))]
    return np.vstack(pts)


# ---------------------------------------------------------------- the double-sided test's camera
# Written out from its definition (not taken from sdfprep), for the tests that replay its rays.
GOLDEN_ANGLE = 2.0 * math.pi / ((1.0 + math.sqrt(5.0)) / 2.0) ** 2  # 137.5 degrees


def spiral(n):
    """The golden-angle spiral, point by point: direction k of n has height
    z = 1 - (2k + 1) / n and azimuth (k + 1/2) golden angles."""
    out = []
    for k in range(n):
        z = 1.0 - (2 * k + 1) / n
        rho = math.sqrt(1.0 - z * z)
        a = (k + 0.5) * GOLDEN_ANGLE
        out.append([rho * math.cos(a), rho * math.sin(a), z])
    return np.array(out)


def image_axes(forward):
    """The image axes of a camera looking along `forward`: e1 level (perpendicular to z,
    e1 = forward x z / |.|), except within ~26 degrees of the poles (|forward_z| >= 0.9),
    where e1 = forward x x / |.|; e2 = forward x e1. Written out component by component."""
    fx, fy, fz = forward
    if abs(fz) < 0.9:
        e1 = np.array([fy, -fx, 0.0]) / math.hypot(fx, fy)
    else:
        e1 = np.array([0.0, fz, -fy]) / math.hypot(fy, fz)
    e2 = np.array([fy * e1[2] - fz * e1[1], fz * e1[0] - fx * e1[2], fx * e1[1] - fy * e1[0]])
    return e1, e2


def pixel_centres(res):
    return np.array([-1.0 + (k + 0.5) * 2.0 / res for k in range(res)])


def ray_triangle(origins, direction, a, b, c):
    """Moller-Trumbore for every (ray, triangle), float64: origins (R, 3), one direction (3,),
    corners (T, 3) each. Returns (bary, t), both (R, T): the smallest barycentric coordinate
    of the ray's crossing of the triangle's plane (>= 0: inside the triangle) and its depth
    along the ray."""
    ab, ac = b - a, c - a
    p = np.cross(direction, ac)
    det = (ab * p).sum(axis=1)
    s = origins[:, None, :] - a[None]
    u = (s * p).sum(axis=2) / det
    q = np.cross(s, ab[None])
    w = (q * direction).sum(axis=2) / det
    t = (q * ac[None]).sum(axis=2) / det
    return np.minimum(np.minimum(u, w), 1.0 - u - w), t
