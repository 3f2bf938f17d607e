"""Mitsuba 3 rendering of a ``SceneSpec``: colour, exact ground truth, and the background.

Three renders per view:
1. colour: the ``path`` integrator (linear radiance, box pixel filter) at a few
   samples per pixel, and a one-sample ``aov`` pass for the albedo and shading normal of
   the first hit (wrapping ``path`` in ``aov`` cost about 3.5x the path alone); the
   radiance is clamped (fireflies: single samples through glass that found a light) and
   denoised with Intel Open Image Denoise guided by
   the albedo and normals, then photographed by ``tode.synth.camera`` (exposure, white
   balance, vignetting, blur, sensor noise, tone curve, JPEG);
2. ground truth: one sample exactly at each pixel centre (box filter, un-jittered
   stratified sampler) of two copies of the scene in which every surface is an
   emitter whose radiance is a vertex attribute (Mitsuba's ``mesh_attribute`` texture),
   seen by the ``path`` integrator at depth 1 (first hit only): the first copy emits the
   world position of the hit (barycentric interpolation of the vertices' positions is the
   hit point itself) -> planar depth in the camera frame; the second its interpolated
   vertex normal (Mitsuba's shading normal) plus an integer code per object (transparent
   instance, shiny distractor). This gives the ``aov`` integrator's ``position`` and
   ``sh_normal`` (checked by a test), 3-4x faster: in the scalar variant the ``aov``
   integrator costs about 2.5 us per sample, a first-hit path 0.3 us. The rare pixel whose
   ray finds no emitter (it slipped between two triangles, or met a back face) but does not
   leave the room through its open top takes the ``aov`` integrator's value;
3. background: the ``position`` AOV with the transparent objects removed (what a depth
   camera "sees through" the glass), rendered only inside the bounding box of the
   transparent-object mask: every other pixel sees the same surface with or without glass.

Cost (one core, 320x240, a few spp; see docs/synth.md): the colour render dominates. Choices
made for speed, each measured and checked by eye: meshes reach Mitsuba through its C++ PLY
loader (a mesh built in Python pays a Python-override lookup on every ray hit), textures
are looked up without bilinear interpolation (a texel is at most about two pixels at the
nearest camera distance, and the textures are band-limited to about a texel), and the environment
is black below the horizon, where no ray from inside the closed room can reach it, so no
light sample is wasted there.

Mitsuba is imported inside functions so that importing ``tode.synth`` stays light; each
process selects the variant itself (``ensure_variant``).
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tode.synth import camera, materials, shapes, textures
from tode.synth.scene import ROOM_HALF_SIZE, ROOM_HEIGHT, Light, SceneSpec, View, intrinsics

#: bumped whenever the renderer's output changes for the same settings (caches key on it);
#: 2: ground truth from emitter renders (the aov integrator's values within float rounding)
#: 3: camera elevations up to 88 degrees (nearly top-down views), distances 0.35-1.0 m
#: 4: photographic colour and new content (denoised few-sample renders through a camera
#:    model, natural textures; lights, room and objects)
#: 5: d435 / d415 glass states per scene (clear, frosted, blind: stereo.GlassState)
#: 6: smudges on clear glass (materials.sample_smudge)
#: 7: the d415's stream resolution per scene (its nearest depth and unmatched left band)
#: 8: thin-walled clear plastic vessels, some ribbed (scene.THIN_PLASTIC_SHARE)
#: 9: bottles, cups, tumblers and jars lying on their side (scene.LYING_SHARE)
#: 10: RIB_POINTS profile points per rib within the ribbed span (8-9: as many over the
#:     whole height, 3-5 a rib)
#: 11: the d415 reads the whole colour view but its left band (no 65-degree cut of both
#:     edges, which counted the band twice)
#: 12: the transparent objects' bounding box at GLASS_SPP samples per pixel before denoising
RENDERER_VERSION = 12
#: the CPU variant that works on every machine (llvm_ad_rgb fails with old system LLVMs)
VARIANT = "scalar_rgb"
#: path length of the colour render (glass needs many bounces: 2 interfaces per wall)
MAX_DEPTH = 12
#: Russian roulette from the first bounce on: paths through clear glass keep their
#: throughput and survive, diffuse inter-reflections in the closed room end early (about
#: 2x faster at 16 spp with no visible change at this sample count)
RR_DEPTH = 1
NEAR_CLIP_M = 0.01
FAR_CLIP_M = 100.0
#: ``to_srgb8`` (plain auto exposure, no camera model): the median linear luminance is
#: mapped to this value before sRGB encoding
EXPOSURE_KEY = 0.22
#: AOVs of the colour pass that guide the denoiser (first-hit albedo, shading normal)
DENOISE_AOVS = "albedo:albedo,nn:sh_normal"
#: samples per pixel of the guide pass (albedo, normals): 1, as each sample costs about as
#: much as 4 path samples in the scalar variant; OIDN prefilters the aliased edges
GUIDE_SPP = 1
#: the one-sample albedo guide is blurred by a Gaussian of this standard deviation
#: (pixels) before denoising: a texture sampled once per pixel aliases into speckle, which
#: OIDN would otherwise keep as texture detail (the normals keep the edges sharp)
GUIDE_BLUR_PX = 0.8
#: pixel filter of the denoised pass: a box, so that each pixel's noise is independent of
#: its neighbours' as OIDN expects (the Gaussian filter spreads each sample over about 4
#: pixels, and OIDN then keeps the correlated noise as texture)
DENOISE_FILTER = "box"
#: fireflies: a pixel's luminance is clamped to this multiple of the image's mean luminance
#: (metered like ``camera.exposure_scale``); the camera maps the mean to 0.18 and clips
#: at 1.5-4 (x 2^0.8 exposure bias), i.e. at 8-39 x the mean, so only energy that would
#: have been clipped white is removed, and no single lucky sample can spread a bright blob
FIREFLY_CLAMP = 16.0
#: samples per pixel of a second colour pass over the transparent objects' bounding box,
#: which replaces the few-sample pass there before denoising: at 4 spp what is seen through
#: glass is noise and the denoiser smooths it away (its fine structure at the network's
#: size 1.21, against 1.84 with this pass and 1.98 at 256 spp everywhere:
#: ``benchmarks/glass_look.py --denoise-check``), for about 0.8x the few-sample pass's time
GLASS_SPP = 128
#: the glass pass's sampler seed is the frame's plus this (its own samples)
GLASS_SEED_OFFSET = 1
#: the denoiser's albedo of transparent pixels: a smooth dielectric has no diffuse albedo
#: (the AOV is 0 there), and OIDN recommends 1 for such surfaces, keeping what is seen
#: through them as "lighting" that it may smooth but not lose
GLASS_ALBEDO = 1.0
#: OIDN quality preset ("high": the slowest and best of its CPU filters; about 0.1 s at
#: 320x240 on one core, small next to the render)
DENOISE_QUALITY = "high"
#: exposure never scales radiance by more than this (a black scene stays dark)
EXPOSURE_MAX = 50.0
#: texture lookups: "nearest" costs about 8% less colour-render time than "bilinear"; the
#: textures are band-limited (``textures.TEXTURE_BLUR_TEXELS``), and a texel spans at most
#: about two pixels at the closest views
TEXTURE_FILTER = "nearest"
#: size of the procedural environment map (latitude-longitude), pixels
ENV_SIZE = (64, 32)
#: environment kinds (``scene.ENV_KINDS``): linear RGB added per unit elevation (zenith),
#: the horizon's RGB, and the share of brightness that varies in soft blobs
ENV_LOOKS = {"sky": ((0.6, 0.7, 0.9), (0.3, 0.28, 0.25), 0.4),
             "overcast": ((0.25, 0.26, 0.28), (0.75, 0.75, 0.76), 0.15),
             "warm": ((0.2, 0.15, 0.1), (0.35, 0.27, 0.18), 0.3)}
#: ground-truth scenes emit position + this (metres) so that no radiance is negative
GT_POSITION_OFFSET_M = 100.0
#: ground-truth code of an object, added to its emitted (normal + 1) / 2 in [0, 1]: the
#: red channel carries 2 x (transparent instance, 1-based; 0 for none), the green 2 x shiny
GT_CODE_STEP = 2.0
#: the specular-path renders (``SceneRenderer.specular_hits``): path length through glass
#: (2 interfaces per wall, several walls), and no Russian roulette (it would rescale the
#: emitted codes)
SPECULAR_MAX_DEPTH = 12
NO_RUSSIAN_ROULETTE = 1000
#: the specular-path scenes add a copy of the table this far below it: objects stand on
#: the table (their bottoms at z = 0), and a ray that meets a glass bottom there before the
#: coincident table passes the table and would find nothing below it
TABLE_UNDERSIDE_M = 1e-4
#: infrared albedo of an opaque surface is coded in steps of 1 / ALBEDO_LEVELS
ALBEDO_LEVELS = 64
#: a coded unit-vector component c in [-1, 1] is emitted as (c + 1) / 4 + 1/4, i.e. in
#: [1/4, 3/4], so that a throughput a hair below 1 never moves an integer code
CODE_FRACTION_OFFSET = 0.25
#: infrared albedo of the room and of each opaque kind (diffuse: the colour's luma; plastic:
#: its diffuse part; metal: a mirror sends the dots away, little comes back diffusely)
ROOM_IR_ALBEDO = {"table": 0.55, "wall": 0.6}
PLASTIC_DIFFUSE_SHARE = 0.8
METAL_IR_ALBEDO = 0.03
#: Rec. 709 luminance weights of linear RGB
LUMA = np.array([0.2126, 0.7152, 0.0722])


def ensure_variant() -> Any:
    """Import mitsuba with ``VARIANT`` selected (once per process) and return the module."""
    import mitsuba as mi

    if mi.variant() != VARIANT:
        mi.set_variant(VARIANT)
    return mi


#: the environment variable that sets Open Image Denoise's CPU thread count (read when
#: the process's first denoiser device is made)
OIDN_THREADS_VARIABLE = "OIDN_NUM_THREADS"


def set_single_thread() -> None:
    """Make Mitsuba/Dr.Jit render, and Open Image Denoise denoise, on one thread (one core
    per worker); call it before the process's first render."""
    import drjit as dr

    os.environ[OIDN_THREADS_VARIABLE] = "1"

    dr.set_thread_count(1)


@dataclass
class RenderResult:
    """One view. Depths are planar z in metres; normals unit vectors in the OpenCV camera
    frame (x right, y down, z forward); all arrays (H,W[,3])."""

    rgb: np.ndarray            #: uint8 sRGB (H,W,3): the camera model's photo (JPEG content)
    radiance: np.ndarray       #: float32 linear RGB radiance (H,W,3), denoised, pre-camera
    depth: np.ndarray          #: float32 first-surface depth, glass included
    depth_behind: np.ndarray   #: float32 depth with the transparent objects removed
    normals: np.ndarray        #: float32 (H,W,3) normals of the first surface
    instance: np.ndarray       #: int16: 0 = not transparent, i = i-th transparent object
    shiny: np.ndarray          #: bool: metal / plastic distractors (sensor dropout)


def _texture(mi: Any, kind_seed: tuple[str, int], repeats: float) -> dict[str, Any]:
    tex = textures.to_linear(textures.make_texture(*kind_seed))
    return {"type": "bitmap", "bitmap": mi.Bitmap(tex), "raw": True,
            "filter_type": TEXTURE_FILTER,
            "to_uv": mi.ScalarTransform4f().scale([repeats, repeats, 1.0])}


def _environment(mi: Any, seed: int, strength: float, kind: str = "sky",
                 tint: tuple[float, float, float] = (1.0, 1.0, 1.0)) -> dict[str, Any]:
    """A latitude-longitude map of what the open top of the room lets in, ``kind``:
    "sky" (bright bluish zenith, darker horizon, soft blobs), "overcast" (a nearly uniform
    bright grey, soft indoor light) or "warm" (dim warm light, as from a lit ceiling);
    scaled by ``strength`` and ``tint`` (linear RGB).

    Row 0 is the zenith (world +z; Mitsuba's envmap has +y up in its own frame, hence the
    rotation); the rows below the horizon are black because the table and walls hide them
    from every point in the room.
    """
    rng = np.random.default_rng(seed)
    w, h = ENV_SIZE
    elev = np.linspace(1.0, -1.0, h)[:, None, None]
    zenith, horizon, blob_share = ENV_LOOKS[kind]
    sky = np.array(zenith) * np.clip(elev, 0.05, 1) + np.array(horizon)
    blobs = textures.value_noise(rng, w, octaves=2, base_cells=2)[:h, :, None]
    img = (sky * (1.0 - blob_share + 2 * blob_share * blobs) * strength
           * np.array(tint)).astype(np.float32)
    img[h // 2:] = 0.0
    return {"type": "envmap", "bitmap": mi.Bitmap(np.ascontiguousarray(img)),
            "to_world": mi.ScalarTransform4f().rotate([1, 0, 0], 90)}


#: the binary PLY layout Mitsuba's own ``Mesh.write_ply`` produces (and its loader reads)
_PLY_VERTEX = ("x", "y", "z", "nx", "ny", "nz")
_PLY_COLOUR = ("color_0", "color_1", "color_2")  # loaded as the "vertex_color" attribute
_PLY_SMUDGE = ("smudge_0",)  # loaded as materials.SMUDGE_ATTRIBUTE


def _ply(name: str, mesh: Any, folder: Path, colour: np.ndarray | None = None,
         smudge: np.ndarray | None = None) -> str:
    """Write ``mesh`` (and optional per-vertex attributes: ``vertex_color`` (V,3), the
    smudge weight (V,)) as a binary PLY into ``folder``; returns the file name. Written
    with numpy in the layout of Mitsuba's ``Mesh.write_ply`` because going through a
    Mitsuba ``Mesh`` object costs about a fifth of a scene's loading time."""
    columns = [mesh.vertices, mesh.normals] + ([colour] if colour is not None else []) + (
        [smudge[:, None]] if smudge is not None else [])
    vertices = np.ascontiguousarray(np.concatenate(columns, axis=1), dtype="<f4")
    names = (_PLY_VERTEX + (_PLY_COLOUR if colour is not None else ())
             + (_PLY_SMUDGE if smudge is not None else ()))
    faces = np.empty(len(mesh.faces), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    faces["n"] = 3
    faces["i"] = mesh.faces
    header = ("ply\nformat binary_little_endian 1.0\n"
              f"element vertex {len(vertices)}\n"
              + "".join(f"property float {n}\n" for n in names)
              + f"element face {len(faces)}\nproperty list uchar int vertex_indices\n"
              "end_header\n")
    path = folder / f"{name}.ply"
    path.write_bytes(header.encode("ascii") + vertices.tobytes() + faces.tobytes())
    return str(path)


def _mesh(mi: Any, name: str, mesh: Any, material: dict[str, Any], folder: Path
          ) -> dict[str, Any]:
    """A ``ply`` shape dict of ``mesh`` in ``material`` (a spec; a smudged glass's weight
    written as a vertex attribute), written into ``folder`` (which must exist until the
    scene is loaded)."""
    smudge = (materials.smudge_weight(material["smudge"], mesh.vertices)
              if "smudge" in material else None)
    return {"type": "ply", "filename": _ply(name, mesh, folder, smudge=smudge),
            "face_normals": False, "bsdf": materials.to_mitsuba(material)}


def _rectangle_mesh(to_world: Any, inside: np.ndarray) -> shapes.Mesh:
    """Mitsuba's ``rectangle`` ([-1, 1]^2 at z = 0) under ``to_world`` as two triangles whose
    front faces the point ``inside`` (world metres)."""
    M = np.array(to_world.matrix, dtype=np.float64)
    corners = np.array([[-1, -1, 0, 1], [1, -1, 0, 1], [1, 1, 0, 1], [-1, 1, 0, 1]]) @ M.T
    vertices = corners[:, :3]
    normal = np.cross(vertices[1] - vertices[0], vertices[3] - vertices[0])
    normal /= np.linalg.norm(normal)
    faces = np.array([[0, 1, 2], [0, 2, 3]], np.uint32)
    if np.dot(normal, inside - vertices.mean(axis=0)) < 0:
        faces, normal = faces[:, ::-1].copy(), -normal
    return shapes.Mesh(vertices.astype(np.float32), np.tile(normal, (4, 1)).astype(np.float32),
                       faces)


def _gt_scene(mi: Any, meshes: dict[str, tuple[Any, np.ndarray]], folder: Path,
              tag: str) -> Any:
    """A scene of emitting meshes: ``meshes`` maps a name to (mesh, per-vertex radiance).
    Area emitters emit on their front side only, which is the side camera rays meet:
    object meshes are closed with outward faces and the room's rectangles face its inside
    (a ray that still finds no emitter is re-rendered by :meth:`SceneRenderer.ground_truth`
    with the ``aov`` integrator)."""
    d: dict[str, Any] = {"type": "scene"}
    for name, (mesh, colour) in meshes.items():
        d[name] = {"type": "ply", "filename": _ply(f"gt_{tag}_{name}", mesh, folder, colour),
                   "face_normals": False,
                   "emitter": {"type": "area", "radiance": {"type": "mesh_attribute",
                                                            "name": "vertex_color"}}}
    return mi.load_dict(d, parallel=False, optimize=False)


def ir_albedo(material: dict[str, Any]) -> float:
    """The diffuse infrared albedo (0-1) of an opaque material spec: what a dot projected
    on it sends back (diffuse: the luma of its colour; plastic: most of that; metal: a
    mirror sends the dots away)."""
    kind = material["type"]
    if kind == "metal":
        return METAL_IR_ALBEDO
    luma = float(np.asarray(material["colour"]) @ LUMA)
    return luma * (PLASTIC_DIFFUSE_SHARE if kind == "plastic" else 1.0)


def _encode_unit(v: np.ndarray) -> np.ndarray:
    return (np.clip(v, -1.0, 1.0) + 1.0) / 4.0 + CODE_FRACTION_OFFSET


def _decode_coded(c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(integer code, unit-vector component) of emitted values ``_encode_unit(v) + 2k``."""
    code = np.floor(c / GT_CODE_STEP)
    frac = c - GT_CODE_STEP * code
    return code, (frac - CODE_FRACTION_OFFSET) * 4.0 - 1.0


def _specular_scene(mi: Any, meshes: dict[str, tuple[Any, np.ndarray | None]],
                    glass_bsdfs: dict[str, dict[str, Any]], folder: Path, tag: str) -> Any:
    """A scene in which every opaque mesh emits a per-vertex value (``meshes`` name ->
    (mesh, radiance (V,3))) and reflects nothing, and every transparent mesh keeps a
    smooth dielectric (``glass_bsdfs``), so that no path samples a light: the ``path``
    integrator then returns, per camera
    ray, the value of the first opaque surface it reaches after its specular bounces."""
    d: dict[str, Any] = {"type": "scene"}
    # a black mirror ends the path without the light sampling a smooth BSDF would do (which
    # would evaluate the vertex-attribute emitters away from any triangle hit)
    black = {"type": "conductor", "specular_reflectance": {"type": "rgb",
                                                           "value": [0.0, 0.0, 0.0]}}
    for name, (mesh, colour) in meshes.items():
        if name in glass_bsdfs:
            d[name] = {"type": "ply", "filename": _ply(f"sp_{tag}_{name}", mesh, folder),
                       "face_normals": False, "bsdf": glass_bsdfs[name]}
            continue
        d[name] = {"type": "ply", "filename": _ply(f"sp_{tag}_{name}", mesh, folder, colour),
                   "face_normals": False, "bsdf": black,
                   "emitter": {"type": "area", "radiance": {"type": "mesh_attribute",
                                                            "name": "vertex_color"}}}
    return mi.load_dict(d, parallel=False, optimize=False)


def _ir_glass_bsdf(material: dict[str, Any]) -> dict[str, Any]:
    """The glass of the specular-path scenes: smooth (rough glass's microfacets would need
    light sampling, which reads every emitter), untinted (a tint would scale the codes)."""
    kind = "thindielectric" if material["type"] == "thindielectric" else "dielectric"
    return {"type": kind, "int_ior": material["ior"], "ext_ior": materials.AIR_IOR}


@dataclass
class SpecularHits:
    """Per pixel of a view, the first opaque surface a camera ray reaches after its
    specular bounces through (and off) the glass. Arrays (H,W[,3]), world frame."""

    position: np.ndarray  #: float64 (H,W,3) world metres (0 where ``hit`` is False)
    normal: np.ndarray    #: float64 (H,W,3) unit world normal of that surface
    albedo: np.ndarray    #: float64 (H,W) its diffuse infrared albedo
    hit: np.ndarray       #: bool (H,W): the ray reached an opaque surface


def _light(mi: Any, light: Light) -> dict[str, Any]:
    """The Mitsuba dict of a light: an area panel facing down, a point light, or a window
    (a rectangle just inside wall ``light.wall`` facing the room; its local x is world up)."""
    T = mi.ScalarTransform4f
    rgb = {"type": "rgb", "value": [light.radiance * c for c in light.colour]}
    if light.kind == "point":
        return {"type": "point", "position": list(light.position), "intensity": rgb}
    if light.kind == "window":
        to_world = T().translate(list(light.position)).rotate([0, 0, 1], 90 * light.wall).rotate(
            [0, 1, 0], -90).scale([light.height_m / 2, light.size_m / 2, 1.0])
    else:
        to_world = T().translate(list(light.position)).rotate([1, 0, 0], 180).scale(
            [light.size_m / 2] * 2 + [1.0])
    return {"type": "rectangle", "to_world": to_world,
            "emitter": {"type": "area", "radiance": rgb}}


def _scene_dict(mi: Any, spec: SceneSpec, folder: Path) -> dict[str, Any]:
    """The Mitsuba scene dict of ``spec`` with every object (mesh files go to ``folder``)."""
    T = mi.ScalarTransform4f
    L = ROOM_HALF_SIZE
    table_tex = _texture(mi, spec.table_texture, 2 * L / spec.table_tile_m)
    table_bsdf: dict[str, Any] = {"type": "diffuse", "reflectance": table_tex}
    if spec.table_shiny:
        table_bsdf = {"type": "roughplastic", "distribution": "ggx", "alpha": 0.08,
                      "diffuse_reflectance": table_tex}
    d: dict[str, Any] = {
        "type": "scene",
        "table": {"type": "rectangle", "to_world": T().scale([L, L, 1.0]), "bsdf": table_bsdf},
        "env": _environment(mi, spec.env_seed, spec.env_strength, spec.env_kind,
                            spec.env_tint),
    }
    wall_bsdf = {"type": "twosided", "bsdf": {
        "type": "diffuse",
        "reflectance": _texture(mi, spec.wall_texture, 2 * L / spec.wall_tile_m)}}
    for i in range(4):
        d[f"wall{i}"] = {"type": "rectangle", "bsdf": wall_bsdf,
                         "to_world": T().rotate([0, 0, 1], 90 * i).translate(
                             [L, 0, ROOM_HEIGHT / 2]).rotate([0, 1, 0], -90).scale(
                             [ROOM_HEIGHT / 2, L, 1.0])}
    for i, light in enumerate(spec.lights):
        d[f"light{i}"] = _light(mi, light)
    for obj in spec.objects:
        d[obj.name] = _mesh(mi, obj.name, obj.mesh, obj.material, folder)
    return d


def _sensor(mi: Any, view: View, width: int, height: int, gt: bool, spp: int, seed: int,
            crop: tuple[int, int, int, int] | None = None, rfilter: str | None = None) -> Any:
    """The camera of ``view``: ``gt`` selects one un-jittered sample at each pixel centre
    with a box filter, else ``spp`` independent samples with the Gaussian filter (or
    ``rfilter``). ``crop`` (left, top, width, height) in pixels renders only that window."""
    sampler = ({"type": "stratified", "sample_count": 1, "jitter": False} if gt
               else {"type": "independent", "sample_count": spp, "seed": seed})
    film: dict[str, Any] = {"type": "hdrfilm", "width": width, "height": height,
                            "pixel_format": "rgb",
                            "rfilter": {"type": rfilter or ("box" if gt else "gaussian")}}
    if crop is not None:
        film.update(crop_offset_x=crop[0], crop_offset_y=crop[1], crop_width=crop[2],
                    crop_height=crop[3])
    return mi.load_dict({
        "type": "perspective", "fov": view.fov_x_deg, "fov_axis": "x",
        "near_clip": NEAR_CLIP_M, "far_clip": FAR_CLIP_M,
        "to_world": mi.ScalarTransform4f().look_at(origin=view.origin.tolist(),
                                                   target=view.target.tolist(), up=[0, 0, 1]),
        "film": film, "sampler": sampler})


def _sees_sky(view: View, width: int, height: int) -> np.ndarray:
    """(H,W) bool: pixels whose centre ray leaves the room through its open top."""
    K = intrinsics(width, height, view.fov_x_deg)
    v, u = np.mgrid[0:height, 0:width].astype(np.float64)
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1)
    rays = rays @ view.world_to_camera()[:3, :3]  # camera -> world directions
    up = rays[..., 2] > 0
    t = np.where(up, (ROOM_HEIGHT - view.origin[2]) / np.where(up, rays[..., 2], 1.0), 0.0)
    x, y = view.origin[0] + t * rays[..., 0], view.origin[1] + t * rays[..., 1]
    return up & (np.abs(x) < ROOM_HALF_SIZE) & (np.abs(y) < ROOM_HALF_SIZE)


def _planar_depth(world: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Camera-frame z (metres) of world points (...,3) under world->camera ``T`` (4,4)."""
    return world.astype(np.float64) @ T[2, :3] + T[2, 3]


def _camera_normals(world: np.ndarray, T: np.ndarray) -> np.ndarray:
    """World normals (...,3) rotated into the camera frame of ``T`` and made unit length."""
    normals = world.astype(np.float64) @ T[:3, :3].T
    return normals / np.maximum(np.linalg.norm(normals, axis=-1, keepdims=True), 1e-12)


def _bounding_box(mask: np.ndarray) -> tuple[int, int, int, int] | None:
    """(left, top, width, height) in pixels of the True pixels of ``mask``; None if none."""
    rows, cols = np.nonzero(mask.any(axis=1))[0], np.nonzero(mask.any(axis=0))[0]
    if rows.size == 0:
        return None
    return (int(cols[0]), int(rows[0]), int(cols[-1] - cols[0] + 1),
            int(rows[-1] - rows[0] + 1))


def to_srgb8(linear: np.ndarray) -> np.ndarray:
    """Auto-exposed 8-bit sRGB of a linear (H,W,3) radiance image."""
    lum = linear @ LUMA
    scale = min(EXPOSURE_KEY / max(float(np.median(lum)), 1e-6), EXPOSURE_MAX)
    c = np.clip(linear * scale, 0.0, 1.0)
    srgb = np.where(c <= textures.SRGB_LINEAR_LIMIT / textures.SRGB_SLOPE, c * textures.SRGB_SLOPE,
                    (1 + textures.SRGB_OFFSET) * c ** (1 / textures.SRGB_GAMMA)
                    - textures.SRGB_OFFSET)
    return np.round(srgb * 255).astype(np.uint8)


def clamp_fireflies(radiance: np.ndarray) -> np.ndarray:
    """``radiance`` (H,W,3) with each pixel's luminance limited to ``FIREFLY_CLAMP`` times
    the image's metered mean luminance (hue kept: the pixel is scaled as a whole)."""
    lum = radiance @ LUMA.astype(np.float32)
    limit = FIREFLY_CLAMP * camera.EXPOSURE_KEY / camera.exposure_scale(radiance)
    scale = np.minimum(1.0, limit / np.maximum(lum, 1e-12))
    return (radiance * scale[..., None]).astype(np.float32)


def denoise(radiance: np.ndarray, albedo: np.ndarray, normal: np.ndarray,
            glass: np.ndarray) -> np.ndarray:
    """Clamp the fireflies of a few-sample render and denoise it with Intel Open Image
    Denoise (``RT`` filter, HDR, guided by ``albedo`` and ``normal``, all (H,W,3)); pixels
    of ``glass`` (H,W) bool take ``GLASS_ALBEDO``, and the albedo is blurred by
    ``GUIDE_BLUR_PX``. Returns float32 (H,W,3) linear radiance.
    OIDN is deterministic on one machine; its last bits may differ between instruction
    sets (AVX2, AVX-512)."""
    import cv2
    import pyoidn

    guide = np.where(glass[..., None], np.float32(GLASS_ALBEDO), albedo).astype(np.float32)
    guide = cv2.GaussianBlur(guide, (0, 0), GUIDE_BLUR_PX)
    out = pyoidn.denoise(np.ascontiguousarray(clamp_fireflies(radiance)),
                         np.ascontiguousarray(guide),
                         np.ascontiguousarray(normal, dtype=np.float32), hdr=True,
                         quality=DENOISE_QUALITY)
    return np.maximum(np.asarray(out, dtype=np.float32), 0.0)


class SceneRenderer:
    """Loads a scene once (with and without its glass) and renders views of it.

    ``specular``: also load the scenes of :meth:`specular_hits` and :meth:`surface` (the
    physically simulated depth sensors need them)."""

    def __init__(self, spec: SceneSpec, width: int, height: int, specular: bool = False
                 ) -> None:
        self.mi = ensure_variant()
        self.spec = spec
        self.width, self.height = width, height
        glass = [o.name for o in spec.objects if o.transparent]
        shiny = {o.name for o in spec.objects
                 if not o.transparent and o.material["type"] in materials.SHINY_KINDS}
        with tempfile.TemporaryDirectory(prefix="tode-synth-") as folder:
            d = _scene_dict(self.mi, spec, Path(folder))
            # serial loading without Mitsuba's shape merging keeps the order of the emitters
            # fixed (either shuffles it between runs, and with it which light each sample
            # picks: the same frame would come out with other pixels)
            self.scene = self.mi.load_dict(d, parallel=False, optimize=False)
            self.background = self.mi.load_dict({k: v for k, v in d.items() if k not in glass},
                                                parallel=False, optimize=False)
            room_centre = np.array([0.0, 0.0, ROOM_HEIGHT / 2])
            meshes = {k: _rectangle_mesh(v["to_world"], room_centre) for k, v in d.items()
                      if isinstance(v, dict) and v.get("type") == "rectangle"}
            meshes.update({o.name: o.mesh for o in spec.objects})
            codes = {name: np.array([glass.index(name) + 1 if name in glass else 0,
                                     name in shiny, 0.0]) * GT_CODE_STEP for name in meshes}
            self.gt_position = _gt_scene(self.mi, {
                k: (m, m.vertices + GT_POSITION_OFFSET_M) for k, m in meshes.items()},
                Path(folder), "position")
            self.gt_normal = _gt_scene(self.mi, {
                k: (m, (m.normals + 1.0) / 2.0 + codes[k]) for k, m in meshes.items()},
                Path(folder), "normal")
            self.specular = specular
            if specular:
                self._load_specular(spec, meshes, glass, Path(folder))
        self.path = self.mi.load_dict({"type": "path", "max_depth": MAX_DEPTH,
                                       "rr_depth": RR_DEPTH})
        self.first_hit = self.mi.load_dict({"type": "path", "max_depth": 1})
        self.guides = self.mi.load_dict({"type": "aov", "aovs": DENOISE_AOVS})
        self.aov = self.mi.load_dict({"type": "aov",
                                      "aovs": "pp:position,nn:sh_normal,si:shape_index"})
        self.aov_position = self.mi.load_dict({"type": "aov", "aovs": "pp:position"})
        ids = [shape.id() for shape in self.scene.shapes()]
        # the shape_index AOV is 0 where nothing is hit and i + 1 on scene.shapes()[i]
        self._instance_lut = np.array([0] + [glass.index(i) + 1 if i in glass else 0
                                             for i in ids], np.int16)
        self._shiny_lut = np.array([False] + [i in shiny for i in ids])

    def _load_specular(self, spec: SceneSpec, meshes: dict[str, Any], glass: list[str],
                       folder: Path) -> None:
        opaque_albedo = {o.name: ir_albedo(o.material) for o in spec.objects
                         if not o.transparent}
        for name in meshes:
            if name not in opaque_albedo and name not in glass:
                opaque_albedo[name] = ROOM_IR_ALBEDO["table" if name == "table" else "wall"]
        glass_bsdfs = {o.name: _ir_glass_bsdf(o.material) for o in spec.objects
                       if o.transparent}
        table = meshes["table"]
        meshes = {**meshes, "table_under": shapes.Mesh(
            table.vertices - np.array([0.0, 0.0, TABLE_UNDERSIDE_M], np.float32),
            table.normals, table.faces)}
        opaque_albedo["table_under"] = opaque_albedo["table"]
        self.specular_position = _specular_scene(self.mi, {
            k: (m, m.vertices + GT_POSITION_OFFSET_M) for k, m in meshes.items()},
            glass_bsdfs, folder, "position")

        def coded(name: str, mesh: Any) -> np.ndarray:
            level = np.round(opaque_albedo.get(name, 0.0) * ALBEDO_LEVELS)
            return _encode_unit(mesh.normals) + np.array([level, 0.0, 1.0]) * GT_CODE_STEP

        self.specular_surface = _specular_scene(self.mi, {
            k: (m, coded(k, m)) for k, m in meshes.items()}, glass_bsdfs, folder, "surface")
        self.opaque_position = _gt_scene(self.mi, {
            k: (m, m.vertices + GT_POSITION_OFFSET_M) for k, m in meshes.items()
            if k not in glass}, folder, "opaque")
        self.specular_path = self.mi.load_dict({"type": "path",
                                                "max_depth": SPECULAR_MAX_DEPTH,
                                                "rr_depth": NO_RUSSIAN_ROULETTE})

    def specular_hits(self, view: View, width: int, height: int, seed: int) -> SpecularHits:
        """Follow one camera ray per pixel (jittered in the pixel by ``seed``) of ``view``
        at ``width`` x ``height`` through the glass, choosing reflection or refraction at
        each interface by its Fresnel weight, to the first opaque surface. Needs
        ``specular=True``."""
        if not self.specular:
            raise RuntimeError("SceneRenderer(specular=True) is needed for specular_hits")
        sensor = _sensor(self.mi, view, width, height, gt=False, spp=1, seed=seed,
                         rfilter="box")
        position = np.array(self.mi.render(self.specular_position, sensor=sensor,
                                           integrator=self.specular_path, spp=1,
                                           seed=seed), dtype=np.float64)[..., :3]
        surface = np.array(self.mi.render(self.specular_surface, sensor=sensor,
                                          integrator=self.specular_path, spp=1, seed=seed),
                           dtype=np.float64)[..., :3]
        code, unit = _decode_coded(surface)
        hit = (code[..., 2] >= 1) & position.any(axis=-1)
        normal = unit / np.maximum(np.linalg.norm(unit, axis=-1, keepdims=True), 1e-12)
        world = np.where(hit[..., None], position - GT_POSITION_OFFSET_M, 0.0)
        return SpecularHits(position=world, normal=np.where(hit[..., None], normal, 0.0),
                            albedo=np.where(hit, code[..., 0] / ALBEDO_LEVELS, 0.0), hit=hit)

    def surface(self, view: View, width: int, height: int, glass: bool) -> np.ndarray:
        """World position (H,W,3) float64 of the first surface at each pixel centre of
        ``view`` at ``width`` x ``height``, with the glass (``glass``) or without it; NaN
        where the ray leaves the room. Needs ``specular=True`` (a projector's shadow map)."""
        if not self.specular:
            raise RuntimeError("SceneRenderer(specular=True) is needed for surface")
        sensor = _sensor(self.mi, view, width, height, gt=True, spp=1, seed=0)
        scene = self.gt_position if glass else self.opaque_position
        position = np.array(self.mi.render(scene, sensor=sensor, integrator=self.first_hit,
                                           spp=1), dtype=np.float64)[..., :3]
        hit = position.any(axis=-1)
        return np.where(hit[..., None], position - GT_POSITION_OFFSET_M, np.nan)

    def colour(self, view: View, spp: int, seed: int,
               size: tuple[int, int] | None = None) -> np.ndarray:
        """Linear RGB radiance (H,W,3) float32 of ``view``, ``spp`` samples per pixel, at
        the renderer's size or ``size`` (width, height)."""
        width, height = size or (self.width, self.height)
        sensor = _sensor(self.mi, view, width, height, gt=False, spp=spp, seed=seed)
        out = self.mi.render(self.scene, sensor=sensor, integrator=self.path, spp=spp,
                             seed=seed)
        return np.nan_to_num(np.array(out)[..., :3])

    def guided_colour(self, view: View, spp: int, seed: int
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``view`` at the renderer's size for the denoiser: linear RGB radiance (H,W,3)
        float32 with ``spp`` samples per pixel (box filter: independent noise per pixel),
        and from a separate ``GUIDE_SPP`` pass of the ``aov`` integrator the first hit's
        diffuse albedo (H,W,3) in [0, 1] (0 on glass and where nothing is hit) and world
        shading normal (H,W,3) in [-1, 1]. Two passes because wrapping ``path`` in ``aov``
        costs about 3.5x the path alone in the scalar variant; the guides' own sampling
        noise (aliased edges) is prefiltered by OIDN."""
        sensor = _sensor(self.mi, view, self.width, self.height, gt=False, spp=spp, seed=seed,
                         rfilter=DENOISE_FILTER)
        radiance = np.array(self.mi.render(self.scene, sensor=sensor, integrator=self.path,
                                           spp=spp, seed=seed), dtype=np.float32)[..., :3]
        sensor = _sensor(self.mi, view, self.width, self.height, gt=False, spp=GUIDE_SPP,
                         seed=seed, rfilter=DENOISE_FILTER)
        guides = np.nan_to_num(np.array(self.mi.render(self.scene, sensor=sensor,
                                                       integrator=self.guides, spp=GUIDE_SPP,
                                                       seed=seed), dtype=np.float32))
        return (np.nan_to_num(radiance), np.clip(guides[..., 0:3], 0.0, 1.0),
                np.clip(guides[..., 3:6], -1.0, 1.0))

    def glass_pass(self, view: View, radiance: np.ndarray, glass: np.ndarray, spp: int,
                   seed: int) -> np.ndarray:
        """``radiance`` (H,W,3) with the bounding box of ``glass`` (H,W) bool rendered again
        at ``GLASS_SPP`` samples per pixel (box filter, sampler seed ``seed`` +
        ``GLASS_SEED_OFFSET``); unchanged without glass or when ``spp`` is not fewer."""
        box = _bounding_box(glass)
        if box is None or spp >= GLASS_SPP:
            return radiance
        left, top, width, height = box
        pass_seed = seed + GLASS_SEED_OFFSET
        sensor = _sensor(self.mi, view, self.width, self.height, gt=False, spp=GLASS_SPP,
                         seed=pass_seed, crop=box, rfilter=DENOISE_FILTER)
        crop = np.array(self.mi.render(self.scene, sensor=sensor, integrator=self.path,
                                       spp=GLASS_SPP, seed=pass_seed), dtype=np.float32)
        out = radiance.copy()
        out[top:top + height, left:left + width] = np.nan_to_num(crop[..., :3])
        return out

    def ground_truth(self, view: View) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Exact first-surface planar depth (H,W) metres, camera-frame unit normals (H,W,3),
        transparent-object instance (H,W) int16 (0 = none) and shiny-distractor mask (H,W)."""
        sensor = _sensor(self.mi, view, self.width, self.height, gt=True, spp=1, seed=0)
        position = np.array(self.mi.render(self.gt_position, sensor=sensor,
                                           integrator=self.first_hit, spp=1))[..., :3]
        coded = np.array(self.mi.render(self.gt_normal, sensor=sensor,
                                        integrator=self.first_hit, spp=1))[..., :3]
        hit = position.any(axis=-1)  # every surface emits position + offset > 0
        T = view.world_to_camera()
        depth = np.where(hit, _planar_depth(position.astype(np.float64) - GT_POSITION_OFFSET_M, T),
                         0.0)
        code = np.floor(coded[..., :2] / GT_CODE_STEP)
        unit = (coded.astype(np.float64) - GT_CODE_STEP * np.concatenate(
            [code, np.zeros_like(code[..., :1])], axis=-1)) * 2.0 - 1.0
        normals = _camera_normals(unit, T)
        normals[~hit] = 0.0
        instance = np.where(hit, code[..., 0], 0).astype(np.int16)
        shiny = hit & (code[..., 1] > 0)
        # a ray that finds no emitter either leaves through the open top of the room (no
        # surface: depth 0) or, at a few grazing silhouette pixels, slipped between two
        # triangles: those take the aov integrator's answer, one pixel at a time
        missed = ~hit
        if missed.any():
            missed &= ~_sees_sky(view, self.width, self.height)
        for row, col in zip(*np.nonzero(missed), strict=True):
            sensor = _sensor(self.mi, view, self.width, self.height, gt=True, spp=1, seed=0,
                             crop=(int(col), int(row), 1, 1))
            out = np.array(self.mi.render(self.scene, sensor=sensor, integrator=self.aov,
                                          spp=1))[0, 0]
            index = int(np.clip(np.round(out[6]), 0, len(self._instance_lut) - 1))
            if index == 0:
                continue
            depth[row, col] = _planar_depth(out[0:3], T)
            normals[row, col] = _camera_normals(out[3:6], T)
            instance[row, col] = self._instance_lut[index]
            shiny[row, col] = self._shiny_lut[index]
        return depth.astype(np.float32), normals.astype(np.float32), instance, shiny

    def behind(self, view: View, depth: np.ndarray, instance: np.ndarray) -> np.ndarray:
        """Planar depth (H,W) metres with the transparent objects removed: rendered inside
        the bounding box of ``instance > 0``, ``depth`` everywhere else (the same surface)."""
        behind = depth.copy()
        box = _bounding_box(instance > 0)
        if box is None:
            return behind
        left, top, w, h = box
        sensor = _sensor(self.mi, view, self.width, self.height, gt=True, spp=1, seed=0,
                         crop=box)
        out = np.array(self.mi.render(self.background, sensor=sensor,
                                      integrator=self.aov_position, spp=1))
        T = view.world_to_camera()
        z = _planar_depth(out[..., 0:3], T)
        behind[top:top + h, left:left + w] = z.astype(np.float32)
        return behind

    def render(self, view: View, spp: int, seed: int) -> RenderResult:
        """Render ``view`` with ``spp`` samples per pixel and sampler ``seed``."""
        depth, normals, instance, shiny = self.ground_truth(view)
        radiance, albedo, shading = self.guided_colour(view, spp, seed)
        radiance = self.glass_pass(view, radiance, instance > 0, spp, seed)
        linear = denoise(radiance, albedo, shading, instance > 0)
        rgb = camera.photograph(linear, camera.camera_rng(seed))
        return RenderResult(rgb=rgb, radiance=linear, depth=depth,
                            depth_behind=self.behind(view, depth, instance), normals=normals,
                            instance=instance, shiny=shiny)
