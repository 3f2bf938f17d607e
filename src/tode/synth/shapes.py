"""Procedural meshes for the synthetic scenes (numpy only, no mitsuba).

Every shape is a closed, outward-facing triangle mesh in an object frame with z up and the
base resting on z = 0, in metres. Hollow objects (cups, glasses, bottles, ...) are surfaces
of revolution of a wall cross-section, so the glass has real thickness: outer wall, rim,
inner wall, inner bottom and outer bottom are all there, and a ray crosses two interfaces
per wall, as it does in real glassware.

A profile is an open polyline of (radius, height) points that starts and ends on the axis
(radius 0); revolving it about z gives a closed surface. Traversing it from the outer
bottom, up the outside, over the rim and down the inside gives outward normals. A closed
profile loop away from the axis revolves into a ring (a label band).

Besides the glassware: the parts that go with it (a liquid filling part of a vessel, a lid
on its rim, a label band around its wall) and hard negatives for a transparency mask
(crumpled foil, mugs with a handle, balls, a wrinkled cloth lying on the table, screens).
"""

from __future__ import annotations

from collections.abc import Callable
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
#: the hollow families (a cavity that can hold a liquid)
VESSEL_FAMILIES = ("cup", "tumbler", "bottle", "bowl", "wineglass", "jar", "vase")
#: opaque-only shapes that look like "an object on a table" without being transparent
HARD_NEGATIVE_FAMILIES = ("foil", "mug", "ball", "cloth", "screen")
#: opaque distractor shapes: primitives and the hard negatives
DISTRACTOR_FAMILIES = ("box", "sphere", "cylinder", *HARD_NEGATIVE_FAMILIES)

#: a liquid keeps this gap (metres) to the inner wall and floor of its vessel, so that its
#: surface never coincides with the glass
LIQUID_GAP_M = 0.001
#: a lid keeps this gap (metres) to the rim it covers (radially and above)
LID_GAP_M = 0.0005
#: lid (and bottle cap) wall thickness, metres, and its skirt as a share of the straight
#: top part of the vessel's wall it slides over
LID_THICKNESS_M = (0.0015, 0.003)
LID_SKIRT_SHARE = (0.3, 0.9)
#: a label band stands this far off the outer wall (metres) and is this thick
LABEL_GAP_M = 0.0003
LABEL_THICKNESS_M = 0.0003
#: a label band starts this far above the base (clear of the rounded bottom edge), and a
#: straight wall shorter than LABEL_MIN_BAND_M takes no label, metres
LABEL_BASE_MARGIN_M = 0.008
LABEL_MIN_BAND_M = 0.01
#: mugs: wall thickness (metres, thicker than glass so the handle's ends sit inside it),
#: handle tube radius, handle arc radius as a share of the height, and how deep (share of
#: the wall) the handle's ends reach into the wall
MUG_WALL_M = (0.004, 0.006)
MUG_RADIUS_M = (0.035, 0.045)
MUG_HEIGHT_M = (0.08, 0.11)
MUG_BOTTOM_M = (0.005, 0.01)
#: the handle's centre height (share of the mug's height) and how far it reaches out (share
#: of its arc radius)
MUG_HANDLE_CENTRE_SHARE = (0.48, 0.55)
MUG_HANDLE_REACH = 0.8
MUG_HANDLE_TUBE_M = (0.003, 0.0045)
MUG_HANDLE_ARC_SHARE = (0.28, 0.38)
MUG_HANDLE_DEPTH_SHARE = 0.6
#: sides of a swept tube (mug handles) and points along its path
TUBE_SIDES = 12
TUBE_PATH_POINTS = 16
#: crumpled foil: ball radius (metres), vertical squash, and the crumple depth as a share
#: of the radius, from this many folds (random planes) of this wavelength (metres)
FOIL_RADIUS_M = (0.02, 0.045)
FOIL_SQUASH = (0.45, 1.0)
FOIL_CRUMPLE_SHARE = (0.08, 0.2)
FOIL_FOLDS = 12
FOIL_WAVELENGTH_M = (0.01, 0.04)
FOIL_SEGMENTS = 32
#: share of foil pieces that are a flat wrinkled sheet instead of a ball
FOIL_SHEET_SHARE = 0.4
#: foil sheets: side (metres), wrinkle height (metres)
FOIL_SHEET_SIZE_M = (0.08, 0.2)
FOIL_SHEET_WRINKLE_M = (0.002, 0.008)
#: cloth: side (metres), fold height (metres), thickness (metres), folds, fold wavelength
CLOTH_SIZE_M = (0.15, 0.35)
CLOTH_FOLD_M = (0.004, 0.025)
CLOTH_THICKNESS_M = 0.0015
CLOTH_FOLDS = 6
CLOTH_WAVELENGTH_M = (0.03, 0.15)
#: a sheet's height falls to its thickness within this distance of its edge, metres
SHEET_EDGE_M = 0.02
#: grid points along each side of a sheet's height field
SHEET_GRID = 40
#: thin-walled plastic vessels (PET bottles, disposable cups and tumblers, plastic jars):
#: the families that come so, their wall and base thickness (metres: a PET wall is
#: 0.25-0.4 mm, kept above the renderer's ray offsets here), the share of them that are
#: ribbed (rings pressed into the straight wall) and the ribs' count over the ribbed span,
#: depth (metres, inwards) and the span (shares of the straight wall's height)
THIN_WALL_FAMILIES = ("bottle", "cup", "tumbler", "jar")
THIN_WALL_M = (0.0004, 0.0008)
THIN_BOTTOM_M = (0.0008, 0.002)
RIB_SHARE = 0.6
RIB_COUNT = (3, 10)
RIB_DEPTH_M = (0.0008, 0.0025)
RIB_SPAN = (0.12, 0.88)
#: profile points per rib of a ribbed wall, spaced alike over its whole height (the ribs'
#: curve needs them; a plain wall's family keeps its own count)
RIB_POINTS = 6
#: balls: radius, metres
BALL_RADIUS_M = (0.025, 0.07)
#: screens: share standing upright (a tablet or monitor facing +x) vs lying flat (a phone
#: or tablet face up); long side, aspect (short / long), thickness, bezel (metres); the
#: glossy front panel is a thin box this thick on the front face
SCREEN_STANDING_SHARE = 0.5
SCREEN_LONG_M = (0.12, 0.3)
SCREEN_ASPECT = (0.45, 0.75)
SCREEN_THICKNESS_M = (0.007, 0.02)
SCREEN_BEZEL_M = (0.003, 0.012)
SCREEN_PANEL_M = 0.0005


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


def merge(meshes: list[Mesh]) -> Mesh:
    """One mesh holding all of ``meshes`` (each closed, so the union is too)."""
    offsets = np.cumsum([0] + [len(m.vertices) for m in meshes[:-1]])
    return Mesh(np.concatenate([m.vertices for m in meshes]).astype(np.float32),
                np.concatenate([m.normals for m in meshes]).astype(np.float32),
                np.concatenate([m.faces + np.uint32(o) for m, o in zip(meshes, offsets,
                                                                      strict=True)]))


@dataclass
class Shape:
    """A family instance and what its parts need (object frame, metres).

    ``cavity``: (M,2) (radius, height) points of the inner wall from the cavity floor's edge
    up to the rim (heights increasing), with the floor meeting the axis at ``floor_z``;
    ``rim``: (outer radius, top height, length of the straight wall below the top) where a
    lid fits; ``band``: (low, high, radius) of a straight part of the outer wall where a
    label fits; ``panel``: a screen's glossy front.
    """

    mesh: Mesh
    cavity: np.ndarray | None = None
    floor_z: float = 0.0
    rim: tuple[float, float, float] | None = None
    band: tuple[float, float, float] | None = None
    panel: Mesh | None = None


def _segment_normals(profile: np.ndarray) -> np.ndarray:
    """Outward (r, z) unit normals of each profile segment (the tangent turned clockwise)."""
    d = np.diff(profile, axis=0)
    n = np.stack([d[:, 1], -d[:, 0]], axis=1)
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)


def lathe(profile: np.ndarray, segments: int = LATHE_SEGMENTS, loop: bool = False) -> Mesh:
    """Revolve an (N,2) profile of (radius, height) points about the z axis.

    The first and last points must lie on the axis (radius 0), or with ``loop`` the profile
    is a closed counter-clockwise loop away from the axis (its last point joins its first),
    which revolves into a ring. Each profile segment becomes its own strip of quads so that
    sharp corners stay sharp; across a corner gentler than ``SMOOTH_ANGLE_DEG`` the shading
    normal is shared, so curved walls look smooth.
    """
    profile = np.asarray(profile, dtype=np.float64)
    if profile.ndim != 2 or profile.shape[1] != 2 or len(profile) < 3:
        raise ValueError("a lathe profile needs at least 3 (radius, height) points")
    if loop:
        if profile[:, 0].min() < 1e-9:
            raise ValueError("a lathe loop must stay off the axis (radius > 0)")
        profile = np.vstack([profile, profile[:1]])
    elif abs(profile[0, 0]) > 1e-9 or abs(profile[-1, 0]) > 1e-9:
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


def _cavity(outer: np.ndarray, wall: float, bottom: float) -> np.ndarray:
    """(M,2) inner wall of a vessel, from the floor's edge (height ``bottom``) up to the rim:
    the outer wall above the base moved ``wall`` metres inwards."""
    inner = outer[outer[:, 1] > bottom].copy()
    inner[:, 0] = np.maximum(inner[:, 0] - wall, wall)
    return np.vstack([[inner[0, 0], bottom], inner])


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
    inner = _cavity(outer, wall, bottom)[::-1]
    pts = [(0.0, 0.0), *map(tuple, outer), *map(tuple, inner), (0.0, bottom)]
    return _rounded(pts, min(wall, bottom) * 0.45)


def _curve(radius_fn, height: float, n: int = 14) -> np.ndarray:
    z = np.linspace(0.0, height, n)
    return np.stack([radius_fn(z / height), z], axis=1)


def make_family(family: str, rng: np.random.Generator) -> Mesh:
    """The mesh of a random instance of a shape family (``ALL_FAMILIES`` or
    ``HARD_NEGATIVE_FAMILIES``), base on z = 0, metres (a screen without its front)."""
    return make_object(family, rng).mesh


def make_object(family: str, rng: np.random.Generator, thin_wall: bool = False) -> Shape:
    """A random instance of a shape family with what its parts need (see ``Shape``).

    ``thin_wall``: a vessel of ``THIN_WALL_FAMILIES`` made of thin plastic (walls
    ``THIN_WALL_M``, ``RIB_SHARE`` of them ribbed). Its extra draws come after the
    family's own, so the same generator gives the same size and outline either way.
    """
    if thin_wall and family not in THIN_WALL_FAMILIES:
        raise ValueError(f"{family!r} has no thin-walled form (choose from "
                         f"{THIN_WALL_FAMILIES})")
    u = rng.uniform
    if family == "box":
        return Shape(box(np.array([u(0.04, 0.1), u(0.04, 0.1), u(0.04, 0.12)])))
    if family == "sphere":
        return Shape(sphere(u(0.025, 0.05)))
    if family == "ball":
        return Shape(sphere(u(*BALL_RADIUS_M)))
    if family == "cylinder":
        r, h = u(0.02, 0.04), u(0.06, 0.15)
        return Shape(lathe(_rounded([(0, 0), (r, 0), (r, h), (0, h)], 0.003)))
    if family == "foil":
        return Shape(foil(rng))
    if family == "cloth":
        return Shape(cloth(rng))
    if family == "screen":
        body, panel = screen(rng)
        return Shape(body, panel=panel)
    if family == "mug":
        return Shape(mug(rng))
    if family == "wineglass":
        return _wineglass(rng)
    wall, bottom = u(0.002, 0.004), u(0.004, 0.012)
    rim, band = None, None
    if family == "cup":
        r, h, flare = u(0.035, 0.05), u(0.07, 0.11), u(1.0, 1.15)
        radius_fn, n, straight = _flared(r, flare), 6, 1.0
    elif family == "tumbler":
        r, h, flare = u(0.028, 0.042), u(0.09, 0.15), u(1.05, 1.3)
        radius_fn, n, straight = _flared(r, flare), 6, 1.0
        bottom = u(0.008, 0.016)
    elif family == "bowl":
        r, h = u(0.06, 0.09), u(0.04, 0.07)

        def bowl_r(t: np.ndarray) -> np.ndarray:
            return r * (0.45 + 0.55 * np.sin(t * np.pi / 2) ** 0.7)

        radius_fn, n, straight = bowl_r, 14, 0.0
    elif family == "bottle":
        r, h, neck = u(0.028, 0.042), u(0.15, 0.25), u(0.010, 0.015)
        shoulder, neck_start = u(0.5, 0.65), u(0.75, 0.82)

        def bottle_r(t: np.ndarray) -> np.ndarray:
            s = np.clip((t - shoulder) / (neck_start - shoulder), 0, 1)
            return np.where(t < shoulder, r, r + (neck - r) * (3 * s ** 2 - 2 * s ** 3))

        radius_fn, n, straight = bottle_r, 20, shoulder
        wall = min(wall, neck * 0.3)
        rim = (neck, h, (1 - neck_start) * h - h / (n - 1))
        band = (bottom + LABEL_BASE_MARGIN_M, shoulder * h - h / (n - 1), r)
    elif family == "jar":
        r, h, lip = u(0.04, 0.06), u(0.08, 0.13), u(0.75, 0.9)
        lip_start, lip_end = 0.8, 0.92

        def jar_r(t: np.ndarray) -> np.ndarray:
            s = np.clip((t - lip_start) / (lip_end - lip_start), 0, 1)
            return r * (1 - (1 - lip) * (3 * s ** 2 - 2 * s ** 3))

        radius_fn, n, straight = jar_r, 16, lip_start
        rim = (r * lip, h, (1 - lip_end) * h - h / (n - 1))
        band = (bottom + LABEL_BASE_MARGIN_M, lip_start * h - h / (n - 1), r)
    elif family == "vase":
        r, h, waves, amp = u(0.03, 0.05), u(0.14, 0.25), u(0.8, 1.6), u(0.2, 0.4)

        def vase_r(t: np.ndarray) -> np.ndarray:
            return r * (1 + amp * np.sin(np.pi * waves * t + 0.3)) * (1 - 0.3 * t)

        radius_fn, n, straight = vase_r, 22, 0.0
    else:
        raise ValueError(f"unknown shape family {family!r} (choose from "
                         f"{ALL_FAMILIES + HARD_NEGATIVE_FAMILIES})")
    if band is not None and band[1] - band[0] < LABEL_MIN_BAND_M:
        band = None
    outer = _curve(radius_fn, h, n)
    if thin_wall:
        wall, bottom = u(*THIN_WALL_M), u(*THIN_BOTTOM_M)
        if rng.random() < RIB_SHARE:
            outer = _ribbed(radius_fn, h, straight, int(rng.integers(RIB_COUNT[0],
                                                                      RIB_COUNT[1] + 1)),
                            u(*RIB_DEPTH_M))
    return Shape(lathe(hollow_profile(outer, wall, bottom)), cavity=_cavity(outer, wall, bottom),
                 floor_z=bottom, rim=rim, band=band)


def _flared(radius: float, flare: float) -> Callable[[np.ndarray], np.ndarray]:
    """A wall's radius (metres) at shares of its height: ``radius`` at the base, growing
    linearly to ``radius * flare`` at the rim."""
    return lambda t: radius * (1 + (flare - 1) * t)


def _ribbed(radius_fn: Callable[[np.ndarray], np.ndarray], height: float, straight: float,
            count: int, depth: float) -> np.ndarray:
    """(N,2) outer wall of ``radius_fn`` (share of height -> radius, metres) with ``count``
    rings ``depth`` metres deep pressed in over ``RIB_SPAN`` of its straight part (the
    share ``straight`` of the height from the base; a bottle's shoulder and neck stay
    plain). Each rib is a raised-cosine groove."""
    low, high = (s * straight for s in RIB_SPAN)
    # RIB_POINTS per rib inside the ribbed span, as densely spaced over the whole height
    t = np.linspace(0.0, 1.0, int(np.ceil(RIB_POINTS * count / (high - low))) + 2)
    span = np.clip((t - low) / (high - low), 0.0, 1.0)
    groove = np.where((t > low) & (t < high), 0.5 - 0.5 * np.cos(2 * np.pi * count * span), 0.0)
    return np.stack([radius_fn(t) - depth * groove, t * height], axis=1)


def _wineglass(rng: np.random.Generator) -> Shape:
    u = rng.uniform
    wall = u(0.002, 0.004)
    foot, stem, bowl_r = u(0.03, 0.04), u(0.003, 0.005), u(0.03, 0.042)
    stem_h, bowl_h, foot_t = u(0.05, 0.09), u(0.07, 0.1), u(0.003, 0.005)
    t = np.linspace(0.0, 1.0, 12)
    bowl_out = np.stack([bowl_r * np.sin(0.35 + 1.0 * t * np.pi / 2) ** 0.8 + stem,
                         stem_h + bowl_h * t], axis=1)
    inner_t = t[t > 0.15]
    bowl_in = np.stack([np.maximum(bowl_out[t > 0.15, 0] - wall, wall),
                        stem_h + bowl_h * inner_t], axis=1)
    floor_z = stem_h + bowl_h * 0.15
    pts = [(0, 0), (foot, 0), (foot, foot_t), (stem, foot_t + 0.01), (stem, stem_h),
           *map(tuple, bowl_out), *map(tuple, bowl_in[::-1]), (0, floor_z)]
    return Shape(lathe(_rounded(pts, 0.0015)), cavity=bowl_in, floor_z=floor_z)


def liquid(cavity: np.ndarray, floor_z: float, fill: float) -> Mesh:
    """A liquid filling share ``fill`` (0-1) of the height of a vessel's ``cavity`` (see
    ``Shape``), ``LIQUID_GAP_M`` inside its inner wall and above its floor, flat on top."""
    r, z = cavity[:, 0], cavity[:, 1]
    low = z[0] + LIQUID_GAP_M
    top = low + fill * (z[-1] - low - LIQUID_GAP_M)
    heights = np.concatenate([[low], z[(z > low) & (z < top)], [top]])
    radii = np.maximum(np.interp(heights, z, r) - LIQUID_GAP_M, LIQUID_GAP_M)
    pts = [(0.0, floor_z + LIQUID_GAP_M), *zip(radii, heights, strict=True), (0.0, top)]
    return lathe(np.array(pts))


def lid(rim: tuple[float, float, float], rng: np.random.Generator) -> Mesh:
    """A lid (or screw cap) over a vessel's ``rim`` (outer radius, top height, straight
    length below the top; metres): a flat top ``LID_GAP_M`` above the rim and a skirt
    around the straight top of the wall, ``LID_GAP_M`` off it."""
    radius, height, straight = rim
    t = rng.uniform(*LID_THICKNESS_M)
    inner, inside = radius + LID_GAP_M, height + LID_GAP_M
    low = height - rng.uniform(*LID_SKIRT_SHARE) * straight
    pts = [(0.0, inside), (inner, inside), (inner, low), (inner + t, low),
           (inner + t, inside + t), (0.0, inside + t)]
    return lathe(_rounded(pts, 0.4 * t))


def label(band: tuple[float, float, float], low: float, high: float) -> Mesh:
    """A label: a thin ring ``LABEL_GAP_M`` off a straight wall ``band`` (low, high, radius;
    metres), from height ``low`` to ``high`` (inside the band)."""
    inner = band[2] + LABEL_GAP_M
    outer = inner + LABEL_THICKNESS_M
    return lathe(np.array([(inner, low), (outer, low), (outer, high), (inner, high)]),
                 loop=True)


def tube(path: np.ndarray, radius: float, sides: int = TUBE_SIDES) -> Mesh:
    """A closed tube of ``radius`` (metres) swept along a (K,3) ``path`` in a plane
    perpendicular to y (the handle of a mug), with flat end caps."""
    tangent = np.gradient(path, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    side = np.array([0.0, 1.0, 0.0])
    normal = np.cross(tangent, side)
    a = np.linspace(0.0, 2 * np.pi, sides, endpoint=False)
    radial = (np.cos(a)[None, :, None] * normal[:, None, :]
              + np.sin(a)[None, :, None] * side[None, None, :])  # (K, sides, 3)
    rings = path[:, None, :] + radius * radial
    k = len(path)
    idx = np.arange(k * sides).reshape(k, sides)
    nxt = np.roll(idx, -1, axis=1)
    faces = [np.stack([idx[:-1], nxt[:-1], nxt[1:]], -1).reshape(-1, 3),
             np.stack([idx[:-1], nxt[1:], idx[1:]], -1).reshape(-1, 3)]
    vertices, normals = [rings.reshape(-1, 3)], [radial.reshape(-1, 3)]
    count = k * sides
    for end, sign in ((0, -1.0), (k - 1, 1.0)):
        cap = np.vstack([path[end], rings[end]])
        vertices.append(cap)
        normals.append(np.tile(sign * tangent[end], (sides + 1, 1)))
        ring = count + 1 + np.arange(sides)
        ring_next = np.roll(ring, -1)
        centre = np.full(sides, count)
        faces.append(np.stack([centre, ring_next, ring] if end == 0 else
                              [centre, ring, ring_next], -1))
        count += sides + 1
    mesh = Mesh(np.concatenate(vertices).astype(np.float32),
                np.concatenate(normals).astype(np.float32),
                np.concatenate(faces).astype(np.uint32))
    if mesh.signed_volume() < 0:
        mesh.faces = mesh.faces[:, ::-1].copy()
    return mesh


def mug(rng: np.random.Generator) -> Mesh:
    """A straight-walled mug (walls ``MUG_WALL_M``) with a C-shaped handle on its +x side
    whose ends reach into the wall."""
    u = rng.uniform
    r, h, wall, bottom = u(*MUG_RADIUS_M), u(*MUG_HEIGHT_M), u(*MUG_WALL_M), u(*MUG_BOTTOM_M)
    body = lathe(hollow_profile(_curve(lambda t: np.full_like(t, r), h, 6), wall, bottom))
    arc, tube_r = u(*MUG_HANDLE_ARC_SHARE) * h, u(*MUG_HANDLE_TUBE_M)
    centre = h * u(*MUG_HANDLE_CENTRE_SHARE)
    depth = MUG_HANDLE_DEPTH_SHARE * wall
    t = np.linspace(np.pi / 2, -np.pi / 2, TUBE_PATH_POINTS)
    bend = np.stack([r + arc * MUG_HANDLE_REACH * np.cos(t), np.zeros_like(t),
                     centre + arc * np.sin(t)], 1)
    path = np.vstack([[r - depth, 0.0, centre + arc], bend, [r - depth, 0.0, centre - arc]])
    return merge([body, tube(path, tube_r)])


def _sheet(size: tuple[float, float], height: np.ndarray, thickness: float) -> Mesh:
    """A closed slab lying on z = 0: a flat bottom, a top ``thickness`` + ``height`` (G,G)
    metres above it on a grid over ``size`` (x, y) metres centred on the origin, and sides."""
    g = height.shape[0]
    x = np.linspace(-size[0] / 2, size[0] / 2, g)
    y = np.linspace(-size[1] / 2, size[1] / 2, g)
    X, Y = np.meshgrid(x, y)  # (G,G): rows along y, columns along x
    Z = thickness + height
    dz_dy, dz_dx = np.gradient(Z, y, x)
    top_n = np.stack([-dz_dx, -dz_dy, np.ones_like(Z)], -1)
    top_n /= np.linalg.norm(top_n, axis=-1, keepdims=True)
    idx = np.arange(g * g).reshape(g, g)
    a, b, c, d = idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]
    top_f = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3),
                            np.stack([a, c, d], -1).reshape(-1, 3)])
    top_v = np.stack([X, Y, Z], -1).reshape(-1, 3)
    bottom_v = np.stack([X, Y, np.zeros_like(Z)], -1).reshape(-1, 3)
    vertices = [top_v, bottom_v]
    normals = [top_n.reshape(-1, 3), np.tile([0.0, 0.0, -1.0], (g * g, 1))]
    faces = [top_f, top_f[:, ::-1] + g * g]
    # the boundary, counter-clockwise seen from above, as (row, column) grid points
    loop = ([(0, i) for i in range(g - 1)] + [(j, g - 1) for j in range(g - 1)]
            + [(g - 1, i) for i in range(g - 1, 0, -1)] + [(j, 0) for j in range(g - 1, 0, -1)])
    count = 2 * g * g
    for (j0, i0), (j1, i1) in zip(loop, loop[1:] + loop[:1], strict=True):
        p0, p1 = top_v[idx[j0, i0]], top_v[idx[j1, i1]]
        out = np.array([p1[1] - p0[1], p0[0] - p1[0], 0.0])
        out /= np.linalg.norm(out)
        vertices.append(np.array([[p0[0], p0[1], 0.0], [p1[0], p1[1], 0.0], p1, p0]))
        normals.append(np.tile(out, (4, 1)))
        faces.append(np.array([[count, count + 1, count + 2], [count, count + 2, count + 3]]))
        count += 4
    return Mesh(np.concatenate(vertices).astype(np.float32),
                np.concatenate(normals).astype(np.float32),
                np.concatenate(faces).astype(np.uint32))


def _folds(rng: np.random.Generator, points: np.ndarray, count: int,
           wavelength: tuple[float, float], sharp: bool) -> np.ndarray:
    """Sum of ``count`` random plane waves at (...,D) ``points`` (metres), in [0, 1]: smooth
    (cloth) or with creases (``sharp``: |sin|, crumpled foil)."""
    dim = points.shape[-1]
    out = np.zeros(points.shape[:-1])
    weights = rng.uniform(0.3, 1.0, count)
    for w in weights:
        direction = rng.normal(size=dim)
        k = 2 * np.pi / rng.uniform(*wavelength) * direction / np.linalg.norm(direction)
        phase = points @ k + rng.uniform(0, 2 * np.pi)
        out += w * (np.abs(np.sin(phase)) if sharp else 0.5 * (1 + np.sin(phase)))
    return out / weights.sum()


def _edge_falloff(size: tuple[float, float], g: int) -> np.ndarray:
    """(G,G) weight rising from 0 at a sheet's edge to 1 at ``SHEET_EDGE_M`` inside it."""
    x = np.linspace(-size[0] / 2, size[0] / 2, g)
    y = np.linspace(-size[1] / 2, size[1] / 2, g)
    X, Y = np.meshgrid(x, y)
    d = np.minimum(size[0] / 2 - np.abs(X), size[1] / 2 - np.abs(Y))
    s = np.clip(d / SHEET_EDGE_M, 0.0, 1.0)
    return 3 * s ** 2 - 2 * s ** 3


def _sheet_grid(size: tuple[float, float]) -> np.ndarray:
    x = np.linspace(-size[0] / 2, size[0] / 2, SHEET_GRID)
    y = np.linspace(-size[1] / 2, size[1] / 2, SHEET_GRID)
    return np.stack(np.meshgrid(x, y), -1)


def cloth(rng: np.random.Generator) -> Mesh:
    """A cloth lying on the table: a sheet of ``CLOTH_SIZE_M`` with soft folds up to
    ``CLOTH_FOLD_M`` high, flat at its edges."""
    size = (rng.uniform(*CLOTH_SIZE_M), rng.uniform(*CLOTH_SIZE_M))
    folds = _folds(rng, _sheet_grid(size), CLOTH_FOLDS, CLOTH_WAVELENGTH_M, sharp=False)
    height = rng.uniform(*CLOTH_FOLD_M) * folds ** 2 * _edge_falloff(size, SHEET_GRID)
    return _sheet(size, height, CLOTH_THICKNESS_M)


def foil(rng: np.random.Generator) -> Mesh:
    """Crumpled aluminium foil: a squashed ball with creased dents (flat-shaded facets), or
    (``FOIL_SHEET_SHARE``) a flattened sheet with creased wrinkles."""
    if rng.random() < FOIL_SHEET_SHARE:
        size = (rng.uniform(*FOIL_SHEET_SIZE_M), rng.uniform(*FOIL_SHEET_SIZE_M))
        folds = _folds(rng, _sheet_grid(size), FOIL_FOLDS, FOIL_WAVELENGTH_M, sharp=True)
        height = rng.uniform(*FOIL_SHEET_WRINKLE_M) * folds * _edge_falloff(size, SHEET_GRID)
        return _sheet(size, height, CLOTH_THICKNESS_M / 3)
    radius = rng.uniform(*FOIL_RADIUS_M)
    ball = sphere(radius, FOIL_SEGMENTS)
    centre = np.array([0.0, 0.0, radius])
    offset = ball.vertices.astype(np.float64) - centre
    dents = _folds(rng, ball.vertices.astype(np.float64), FOIL_FOLDS, FOIL_WAVELENGTH_M,
                   sharp=True)
    scale = 1.0 - rng.uniform(*FOIL_CRUMPLE_SHARE) * dents
    squash = np.array([1.0, 1.0, rng.uniform(*FOIL_SQUASH)])
    vertices = offset * scale[:, None] * squash
    vertices[:, 2] -= vertices[:, 2].min()
    return _flat_shaded(vertices, ball.faces)


def _flat_shaded(vertices: np.ndarray, faces: np.ndarray) -> Mesh:
    """A mesh with three vertices per face and its face normal on each (sharp facets)."""
    tri = vertices[faces]  # (F,3,3)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    return Mesh(tri.reshape(-1, 3).astype(np.float32),
                np.repeat(n, 3, axis=0).astype(np.float32),
                np.arange(3 * len(faces), dtype=np.uint32).reshape(-1, 3))


def screen(rng: np.random.Generator) -> tuple[Mesh, Mesh]:
    """A screen: (body, front panel). Lying face up (a phone or tablet) or standing on an
    edge facing +x (a tablet or monitor); the panel is a thin box on the front face inside
    the bezel."""
    u = rng.uniform
    long = u(*SCREEN_LONG_M)
    short, thick, bezel = long * u(*SCREEN_ASPECT), u(*SCREEN_THICKNESS_M), u(*SCREEN_BEZEL_M)
    if rng.random() < SCREEN_STANDING_SHARE:
        body = box(np.array([thick, long, short]))
        panel = box(np.array([SCREEN_PANEL_M, long - 2 * bezel, short - 2 * bezel]))
        shift = np.array([(thick + SCREEN_PANEL_M) / 2, 0.0, bezel])
    else:
        body = box(np.array([long, short, thick]))
        panel = box(np.array([long - 2 * bezel, short - 2 * bezel, SCREEN_PANEL_M]))
        shift = np.array([0.0, 0.0, thick])
    return body, panel.transformed(np.eye(3), shift)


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
