"""Procedural meshes for the synthetic scenes (numpy only, no mitsuba).

Every shape is a closed, outward-facing triangle mesh in an object frame with z up and the
base resting on z = 0, in metres. Hollow objects (cups, glasses, bottles, ...) are surfaces
of revolution of a wall cross-section, so the glass has real thickness: outer wall, rim,
inner wall, inner bottom and outer bottom are all there, and a ray crosses two interfaces
per wall, as it does in real glassware.

A profile is an open polyline of (radius, height) points that starts and ends on the axis
(radius 0); revolving it about z gives a closed surface. Traversing it from the outer
bottom, up the outside, over the rim and down the inside gives outward normals.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: segments around the axis of a surface of revolution
LATHE_SEGMENTS = 48
#: adjacent profile segments whose normals differ by less than this share a smooth normal
SMOOTH_ANGLE_DEG = 35.0
#: segments of a round corner (rims, bottom edges)
CORNER_SEGMENTS = 3

#: families seen in training (ClearGrasp's "known" objects)
KNOWN_FAMILIES = ("cup", "tumbler", "bottle", "bowl", "box", "sphere", "cylinder")
#: families only in the ``test_novel`` split
NOVEL_FAMILIES = ("wineglass", "jar", "vase")
ALL_FAMILIES = KNOWN_FAMILIES + NOVEL_FAMILIES
#: opaque distractor shapes
DISTRACTOR_FAMILIES = ("box", "sphere", "cylinder")


@dataclass
class Mesh:
    """A triangle mesh: ``vertices`` (V,3) float32 metres, ``normals`` (V,3) float32 unit
    shading normals, ``faces`` (F,3) uint32 counter-clockwise seen from outside."""

    vertices: np.ndarray
    normals: np.ndarray
    faces: np.ndarray

    def transformed(self, rotation: np.ndarray, translation: np.ndarray) -> Mesh:
        """The mesh moved by ``x -> rotation @ x + translation`` (rotation 3x3 orthonormal)."""
        vertices = self.vertices @ rotation.T + translation
        normals = self.normals @ rotation.T
        return Mesh(vertices.astype(np.float32), normals.astype(np.float32), self.faces)

    def signed_volume(self) -> float:
        """Enclosed volume in m^3; positive when the faces point outwards."""
        a, b, c = (self.vertices[self.faces[:, i]].astype(np.float64) for i in range(3))
        return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def _segment_normals(profile: np.ndarray) -> np.ndarray:
    """Outward (r, z) unit normals of each profile segment (the tangent turned clockwise)."""
    d = np.diff(profile, axis=0)
    n = np.stack([d[:, 1], -d[:, 0]], axis=1)
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)


def lathe(profile: np.ndarray, segments: int = LATHE_SEGMENTS) -> Mesh:
    """Revolve an (N,2) profile of (radius, height) points about the z axis.

    The first and last points must lie on the axis (radius 0). Each profile segment becomes
    its own strip of quads so that sharp corners stay sharp; across a corner gentler than
    ``SMOOTH_ANGLE_DEG`` the shading normal is shared, so curved walls look smooth.
    """
    profile = np.asarray(profile, dtype=np.float64)
    if profile.ndim != 2 or profile.shape[1] != 2 or len(profile) < 3:
        raise ValueError("a lathe profile needs at least 3 (radius, height) points")
    if abs(profile[0, 0]) > 1e-9 or abs(profile[-1, 0]) > 1e-9:
        raise ValueError("a lathe profile must start and end on the axis (radius 0)")
    seg_n = _segment_normals(profile)
    cos_smooth = np.cos(np.radians(SMOOTH_ANGLE_DEG))
    theta = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
    cos_t, sin_t = np.cos(theta), np.sin(theta)
    vertices, normals, faces = [], [], []
    count = 0
    for s in range(len(profile) - 1):
        ends = []
        for end, nb in ((s, s - 1), (s + 1, s + 1)):
            n = seg_n[s]
            if 0 <= nb < len(seg_n) and float(seg_n[nb] @ seg_n[s]) > cos_smooth:
                n = seg_n[s] + seg_n[nb]
                n = n / np.linalg.norm(n)
            ends.append((profile[end], n))
        (p0, n0), (p1, n1) = ends
        if p0[0] < 1e-9 and p1[0] < 1e-9:
            continue
        ring_index = []
        for p, n in ((p0, n0), (p1, n1)):
            k = 1 if p[0] < 1e-9 else segments
            pts = np.stack([p[0] * cos_t[:k], p[0] * sin_t[:k], np.full(k, p[1])], axis=1)
            nrm = np.stack([n[0] * cos_t[:k], n[0] * sin_t[:k], np.full(k, n[1])], axis=1)
            vertices.append(pts)
            normals.append(nrm)
            ring_index.append(count + np.arange(k) if k > 1 else np.full(segments, count))
            count += k
        a, b = ring_index
        a_next, b_next = np.roll(a, -1), np.roll(b, -1)
        if p0[0] >= 1e-9:
            faces.append(np.stack([a, a_next, b_next], axis=1))
        if p1[0] >= 1e-9:
            faces.append(np.stack([a, b_next, b], axis=1))
    return Mesh(np.concatenate(vertices).astype(np.float32),
                np.concatenate(normals).astype(np.float32),
                np.concatenate(faces).astype(np.uint32))


def _round_corner(p_prev: np.ndarray, p: np.ndarray, p_next: np.ndarray, radius: float
                  ) -> list[np.ndarray]:
    """Points replacing corner ``p`` by a small arc (a chamfered bezier) of ``radius``."""
    a = p + (p_prev - p) / max(np.linalg.norm(p_prev - p), 1e-12) * radius
    b = p + (p_next - p) / max(np.linalg.norm(p_next - p), 1e-12) * radius
    t = np.linspace(0.0, 1.0, CORNER_SEGMENTS + 1)[:, None]
    return list((1 - t) ** 2 * a + 2 * (1 - t) * t * p + t ** 2 * b)


def _rounded(points: list[tuple[float, float]], radius: float) -> np.ndarray:
    """Round every interior corner of a profile whose neighbours are further than 2 radii."""
    pts = [np.asarray(p, dtype=np.float64) for p in points]
    out = [pts[0]]
    for i in range(1, len(pts) - 1):
        near = min(np.linalg.norm(pts[i] - pts[i - 1]), np.linalg.norm(pts[i + 1] - pts[i]))
        r = min(radius, 0.4 * near)
        out.extend(_round_corner(pts[i - 1], pts[i], pts[i + 1], r) if r > 1e-5 else [pts[i]])
    out.append(pts[-1])
    return np.array(out)


def hollow_profile(outer: np.ndarray, wall: float, bottom: float) -> np.ndarray:
    """Closed cross-section of a vessel from its outer wall curve.

    Args:
        outer: (N,2) (radius, height) points of the outside wall from the base edge to the
            rim, heights increasing, metres.
        wall: wall thickness in metres (the inside wall is the outer one moved inwards).
        bottom: thickness of the base in metres.

    Returns:
        The profile: axis -> base edge -> up the outside -> rim -> down the inside -> axis.
    """
    outer = np.asarray(outer, dtype=np.float64)
    inner = outer[outer[:, 1] > bottom].copy()
    inner[:, 0] = np.maximum(inner[:, 0] - wall, wall)
    inner = np.vstack([inner[::-1], [[inner[0, 0], bottom]]])
    pts = [(0.0, 0.0), *map(tuple, outer), *map(tuple, inner), (0.0, bottom)]
    return _rounded(pts, min(wall, bottom) * 0.45)


def _curve(radius_fn, height: float, n: int = 14) -> np.ndarray:
    z = np.linspace(0.0, height, n)
    return np.stack([radius_fn(z / height), z], axis=1)


def make_family(family: str, rng: np.random.Generator) -> Mesh:
    """A random instance of a shape family (see ``ALL_FAMILIES``), base on z = 0, metres."""
    u = rng.uniform
    if family == "box":
        return box(np.array([u(0.04, 0.1), u(0.04, 0.1), u(0.04, 0.12)]))
    if family == "sphere":
        return sphere(u(0.025, 0.05))
    if family == "cylinder":
        r, h = u(0.02, 0.04), u(0.06, 0.15)
        return lathe(_rounded([(0, 0), (r, 0), (r, h), (0, h)], 0.003))
    wall, bottom = u(0.002, 0.004), u(0.004, 0.012)
    if family == "cup":
        r, h, flare = u(0.035, 0.05), u(0.07, 0.11), u(1.0, 1.15)
        outer = _curve(lambda t: r * (1 + (flare - 1) * t), h, 6)
    elif family == "tumbler":
        r, h, flare = u(0.028, 0.042), u(0.09, 0.15), u(1.05, 1.3)
        outer = _curve(lambda t: r * (1 + (flare - 1) * t), h, 6)
        bottom = u(0.008, 0.016)
    elif family == "bowl":
        r, h = u(0.06, 0.09), u(0.04, 0.07)
        outer = _curve(lambda t: r * (0.45 + 0.55 * np.sin(t * np.pi / 2) ** 0.7), h)
    elif family == "bottle":
        r, h, neck = u(0.028, 0.042), u(0.15, 0.25), u(0.010, 0.015)
        shoulder, neck_start = u(0.5, 0.65), u(0.75, 0.82)

        def bottle_r(t: np.ndarray) -> np.ndarray:
            s = np.clip((t - shoulder) / (neck_start - shoulder), 0, 1)
            return np.where(t < shoulder, r, r + (neck - r) * (3 * s ** 2 - 2 * s ** 3))

        outer = _curve(bottle_r, h, 20)
        wall = min(wall, neck * 0.3)
    elif family == "jar":
        r, h, lip = u(0.04, 0.06), u(0.08, 0.13), u(0.75, 0.9)

        def jar_r(t: np.ndarray) -> np.ndarray:
            s = np.clip((t - 0.8) / 0.12, 0, 1)
            return r * (1 - (1 - lip) * (3 * s ** 2 - 2 * s ** 3))

        outer = _curve(jar_r, h, 16)
    elif family == "vase":
        r, h, waves, amp = u(0.03, 0.05), u(0.14, 0.25), u(0.8, 1.6), u(0.2, 0.4)
        outer = _curve(lambda t: r * (1 + amp * np.sin(np.pi * waves * t + 0.3)) * (1 - 0.3 * t),
                       h, 22)
    elif family == "wineglass":
        foot, stem, bowl_r = u(0.03, 0.04), u(0.003, 0.005), u(0.03, 0.042)
        stem_h, bowl_h, foot_t = u(0.05, 0.09), u(0.07, 0.1), u(0.003, 0.005)
        t = np.linspace(0.0, 1.0, 12)
        bowl_out = np.stack([bowl_r * np.sin(0.35 + 1.0 * t * np.pi / 2) ** 0.8 + stem,
                             stem_h + bowl_h * t], axis=1)
        inner_t = t[t > 0.15]
        bowl_in = np.stack([np.maximum(bowl_out[t > 0.15, 0] - wall, wall),
                            stem_h + bowl_h * inner_t], axis=1)[::-1]
        pts = [(0, 0), (foot, 0), (foot, foot_t), (stem, foot_t + 0.01), (stem, stem_h),
               *map(tuple, bowl_out), *map(tuple, bowl_in), (0, stem_h + bowl_h * 0.15)]
        return lathe(_rounded(pts, 0.0015))
    else:
        raise ValueError(f"unknown shape family {family!r} (choose from {ALL_FAMILIES})")
    return lathe(hollow_profile(outer, wall, bottom))


def box(size: np.ndarray) -> Mesh:
    """Axis-aligned box of ``size`` (sx, sy, sz) metres, base centred on the origin,
    with flat per-face normals (24 vertices)."""
    sx, sy, sz = (float(s) / 2 for s in size)
    corners = np.array([[x, y, z] for z in (0, 1) for y in (-1, 1) for x in (-1, 1)], float)
    corners = corners * [sx, sy, 2 * sz]
    quads = [(0, 2, 3, 1, (0, 0, -1)), (4, 5, 7, 6, (0, 0, 1)), (0, 1, 5, 4, (0, -1, 0)),
             (2, 6, 7, 3, (0, 1, 0)), (0, 4, 6, 2, (-1, 0, 0)), (1, 3, 7, 5, (1, 0, 0))]
    vertices, normals, faces = [], [], []
    for i, (a, b, c, d, n) in enumerate(quads):
        vertices.extend(corners[[a, b, c, d]])
        normals.extend([n] * 4)
        faces.extend([(4 * i, 4 * i + 1, 4 * i + 2), (4 * i, 4 * i + 2, 4 * i + 3)])
    return Mesh(np.array(vertices, np.float32), np.array(normals, np.float32),
                np.array(faces, np.uint32))


def sphere(radius: float, segments: int = LATHE_SEGMENTS) -> Mesh:
    """Sphere of ``radius`` metres resting on z = 0 (a lathe of a half circle)."""
    t = np.linspace(-np.pi / 2, np.pi / 2, segments // 2 + 1)
    profile = np.stack([radius * np.cos(t), radius * (1 + np.sin(t))], axis=1)
    profile[[0, -1], 0] = 0.0
    mesh = lathe(profile, segments)
    centre = np.array([0.0, 0.0, radius], np.float32)
    n = mesh.vertices - centre
    mesh.normals = (n / np.linalg.norm(n, axis=1, keepdims=True)).astype(np.float32)
    return mesh
