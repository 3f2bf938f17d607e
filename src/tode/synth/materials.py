"""Random materials: JSON-able specs (written to scene metadata) and their Mitsuba dicts.

A spec is a plain dict with a ``"type"``:
- transparent: ``dielectric`` (smooth glass), ``roughdielectric`` (frosted or worn glass,
  GGX roughness ``alpha``), ``thindielectric`` (a thin film); all with ``ior`` (1.33 water -
  1.6 dense flint glass) and a ``tint`` (linear RGB transmittance, 1 = clear); frosted
  glass is a ``roughdielectric`` with a high roughness (``finish`` "frosted"), a liquid a
  ``dielectric`` of IOR 1.33 (``finish`` "liquid"), a thin plastic vessel's wall a
  ``dielectric`` of a plastic's IOR (``finish`` "thin_plastic"); clear glass and thin
  plastic may carry ``smudge`` (fingerprints and grease: patches where it is blended with
  a rough film of its own material, :func:`sample_smudge`);
- opaque: ``diffuse`` (``colour``), ``plastic`` (``colour``, ``ior`` 1.5 coat, optional
  ``alpha``), ``metal`` (``metal`` name of Mitsuba's conductor table, ``alpha``), each with
  a ``finish`` naming the look it was drawn for (ceramic, steel, foil, cloth, ...; see
  ``sample_opaque``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

#: index of refraction range of the transparent objects (water to dense glass)
IOR_RANGE = (1.33, 1.6)
#: probabilities of the glass kinds ("frosted": a roughdielectric of FROSTED_ROUGHNESS)
GLASS_KINDS = {"dielectric": 0.55, "roughdielectric": 0.2, "thindielectric": 0.15,
               "frosted": 0.1}
#: GGX roughness of rough (worn) glass and of frosted glass
GLASS_ROUGHNESS = (0.02, 0.15)
FROSTED_ROUGHNESS = (0.25, 0.5)
#: a liquid: water's IOR; share of liquids that are tinted (tea, juice, wine) and the
#: lowest transmittance of a tint channel
LIQUID_IOR = 1.33
LIQUID_TINT_PROBABILITY = 0.5
LIQUID_TINT_MIN = 0.15
#: smudges (fingerprints, grease) on clear glass: the share of clear glass objects that
#: carry them, patches per object, a patch's radius (metres), its peak blend weight toward
#: the smudged film, and the film's GGX roughness
SMUDGE_PROBABILITY = 0.35
SMUDGE_PATCHES = (2, 9)
SMUDGE_RADIUS_M = (0.006, 0.02)
SMUDGE_STRENGTH = (0.3, 0.9)
SMUDGE_ROUGHNESS = (0.15, 0.4)
#: the mesh's per-vertex smudge weight, as Mitsuba names a PLY's ``smudge_0`` property
SMUDGE_ATTRIBUTE = "vertex_smudge"
#: probability that a glass object is tinted, and the lowest transmittance of a tint channel
TINT_PROBABILITY = 0.3
TINT_MIN = 0.55
#: thin-walled clear plastic (PET, polystyrene, polypropylene): its IOR range, and the
#: share of it with the faint blue or green of a bottle's resin (each channel's
#: transmittance at least PLASTIC_TINT_MIN)
PLASTIC_IOR = (1.49, 1.59)
PLASTIC_TINT_PROBABILITY = 0.25
PLASTIC_TINT_MIN = 0.85
#: opaque finishes, each drawn as (kind, colour range, roughness range):
#: "ceramic": glazed (smooth or slightly rough plastic) or matte; white / pale with
#:   CERAMIC_PALE_PROBABILITY, else coloured;
#: "painted": a saturated colour, matte or satin; "plastic": any colour, any gloss;
#: "black_plastic", "pale_matte" (white and pale diffuse), "matte" (any colour);
#: "steel" (Mitsuba's Cr), "aluminium", "metal" (any of METALS), "foil" (shiny Al);
#: "cloth" (diffuse fabric); "screen" (a dark glossy display); "label" (paper or foil-less
#: print: pale or coloured, mostly matte)
METALS = ("Al", "Au", "Cu", "Cr", "Ag")
METAL_ROUGHNESS = (0.01, 0.3)
STEEL_ROUGHNESS = (0.03, 0.2)
ALUMINIUM_ROUGHNESS = (0.05, 0.3)
FOIL_ROUGHNESS = (0.02, 0.12)
CERAMIC_PALE_PROBABILITY = 0.6
CERAMIC_GLAZED_PROBABILITY = 0.75
GLAZE_ROUGHNESS = (0.0, 0.08)
SATIN_ROUGHNESS = (0.12, 0.35)
PLASTIC_ROUGHNESS = (0.0, 0.3)
#: linear RGB reflectance ranges: any colour, pale (each channel), near black, a display
COLOUR_RANGE = (0.03, 0.8)
PALE_RANGE = (0.6, 0.9)
PALE_TINT = 0.08
BLACK_RANGE = (0.01, 0.04)
SCREEN_RANGE = (0.004, 0.015)
#: a saturated colour: one or two channels in SATURATED_HIGH, the others in SATURATED_LOW
SATURATED_LOW = (0.03, 0.25)
SATURATED_HIGH = (0.4, 0.8)
#: painted objects: share matte (else satin); labels: share pale (else coloured) and share
#: matte paper (else satin plastic)
PAINTED_MATTE_PROBABILITY = 0.5
LABEL_PALE_PROBABILITY = 0.5
LABEL_MATTE_PROBABILITY = 0.7
#: finish probabilities of opaque vessels, primitives, mugs, balls, lids, labels
VESSEL_FINISHES = {"ceramic": 0.35, "painted": 0.12, "steel": 0.15, "aluminium": 0.1,
                   "plastic": 0.15, "black_plastic": 0.05, "pale_matte": 0.08}
PRIMITIVE_FINISHES = {"matte": 0.2, "plastic": 0.2, "metal": 0.15, "pale_matte": 0.2,
                      "black_plastic": 0.15, "painted": 0.1}
MUG_FINISHES = {"ceramic": 0.55, "steel": 0.3, "painted": 0.15}
BALL_FINISHES = {"plastic": 0.35, "matte": 0.3, "pale_matte": 0.2, "painted": 0.15}
LID_FINISHES = {"plastic": 0.3, "black_plastic": 0.2, "aluminium": 0.3, "painted": 0.2}
LABEL_FINISHES = {"label": 1.0}
#: the refractive index of air outside every object
AIR_IOR = 1.000277
#: opaque kinds that make a depth sensor drop out in highlights (see sensor.py)
SHINY_KINDS = ("metal", "plastic")


def pick(rng: np.random.Generator, table: dict[str, float]) -> str:
    """A key of ``table`` (name -> probability, normalised here)."""
    names = list(table)
    return str(rng.choice(names, p=np.array(list(table.values())) / sum(table.values())))


def _round(values: Any) -> Any:
    return [round(float(v), 3) for v in values] if np.ndim(values) else round(float(values), 3)


def _tint(rng: np.random.Generator, probability: float, minimum: float) -> list[float]:
    """A transmittance (linear RGB): clear, or with ``probability`` each channel uniform in
    [``minimum``, 1]."""
    if rng.random() < probability:
        return _round(rng.uniform(minimum, 1.0, 3))
    return [1.0, 1.0, 1.0]


def sample_glass(rng: np.random.Generator) -> dict[str, Any]:
    """A random transparent material spec (``finish`` "frosted" or "clear")."""
    kind = pick(rng, GLASS_KINDS)
    tint = _tint(rng, TINT_PROBABILITY, TINT_MIN)
    spec: dict[str, Any] = {"type": "roughdielectric" if kind == "frosted" else kind,
                            "ior": _round(rng.uniform(*IOR_RANGE)), "tint": tint,
                            "finish": "frosted" if kind == "frosted" else "clear"}
    if kind == "roughdielectric":
        spec["alpha"] = _round(rng.uniform(*GLASS_ROUGHNESS))
    if kind == "frosted":
        spec["alpha"] = _round(rng.uniform(*FROSTED_ROUGHNESS))
    return spec


def sample_thin_plastic(rng: np.random.Generator) -> dict[str, Any]:
    """A clear plastic spec for a thin-walled vessel (``finish`` "thin_plastic"): a smooth
    ``dielectric`` of ``PLASTIC_IOR``, clear or faintly tinted."""
    tint = _tint(rng, PLASTIC_TINT_PROBABILITY, PLASTIC_TINT_MIN)
    return {"type": "dielectric", "ior": _round(rng.uniform(*PLASTIC_IOR)), "tint": tint,
            "finish": "thin_plastic"}


def sample_smudge(rng: np.random.Generator, vertices: np.ndarray) -> dict[str, Any]:
    """Smudges for a glass object whose mesh has ``vertices`` (V,3) metres: patches centred
    on random vertices, each ``[x, y, z, radius_m, strength]`` (world metres), and the
    smudged film's roughness ``alpha``."""
    count = int(rng.integers(SMUDGE_PATCHES[0], SMUDGE_PATCHES[1] + 1))
    centres = vertices[rng.integers(0, len(vertices), count)]
    patches = [_round([*c, rng.uniform(*SMUDGE_RADIUS_M), rng.uniform(*SMUDGE_STRENGTH)])
               for c in centres]
    return {"patches": patches, "alpha": _round(rng.uniform(*SMUDGE_ROUGHNESS))}


def smudge_weight(smudge: dict[str, Any], vertices: np.ndarray) -> np.ndarray:
    """(V,) float32 in [0, 1): the blend weight toward the smudged film at each of
    ``vertices`` (V,3) metres: the strongest patch's Gaussian falloff (sigma = its
    radius) there."""
    weight = np.zeros(len(vertices))
    for x, y, z, radius, strength in smudge["patches"]:
        d2 = ((vertices - np.array([x, y, z])) ** 2).sum(axis=1)
        weight = np.maximum(weight, strength * np.exp(-0.5 * d2 / radius ** 2))
    return weight.astype(np.float32)


def sample_liquid(rng: np.random.Generator) -> dict[str, Any]:
    """A liquid inside a vessel: smooth, IOR ``LIQUID_IOR``, clear water or tinted."""
    return {"type": "dielectric", "ior": LIQUID_IOR,
            "tint": _tint(rng, LIQUID_TINT_PROBABILITY, LIQUID_TINT_MIN), "finish": "liquid"}


def _pale(rng: np.random.Generator) -> list[float]:
    """A white or pale, nearly grey colour (linear RGB)."""
    return _round(np.clip(rng.uniform(*PALE_RANGE) + rng.uniform(-PALE_TINT, PALE_TINT, 3),
                          0.0, 1.0))


def _saturated(rng: np.random.Generator) -> list[float]:
    """A strong colour: one or two channels high, the rest low (linear RGB)."""
    c = rng.uniform(*SATURATED_LOW, 3)
    c[rng.choice(3, size=int(rng.integers(1, 3)), replace=False)] = rng.uniform(*SATURATED_HIGH)
    return _round(c)


def _plastic(colour: list[float], alpha: float, finish: str) -> dict[str, Any]:
    return {"type": "plastic", "colour": colour, "ior": 1.5, "alpha": _round(alpha),
            "finish": finish}


def _metal(metal: str, alpha: float, finish: str) -> dict[str, Any]:
    return {"type": "metal", "metal": metal, "alpha": _round(alpha), "finish": finish}


def sample_opaque(rng: np.random.Generator, finishes: dict[str, float] = PRIMITIVE_FINISHES
                  ) -> dict[str, Any]:
    """A random opaque material spec, its finish drawn from ``finishes`` (finish ->
    probability; the finishes are described above ``METALS``)."""
    finish = pick(rng, finishes)
    u = rng.uniform
    if finish == "ceramic":
        colour = _pale(rng) if rng.random() < CERAMIC_PALE_PROBABILITY else _saturated(rng)
        if rng.random() < CERAMIC_GLAZED_PROBABILITY:
            return _plastic(colour, u(*GLAZE_ROUGHNESS), finish)
        return {"type": "diffuse", "colour": colour, "finish": finish}
    if finish == "painted":
        if rng.random() < PAINTED_MATTE_PROBABILITY:
            return {"type": "diffuse", "colour": _saturated(rng), "finish": finish}
        return _plastic(_saturated(rng), u(*SATIN_ROUGHNESS), finish)
    if finish == "plastic":
        return _plastic(_round(u(*COLOUR_RANGE, 3)), u(*PLASTIC_ROUGHNESS), finish)
    if finish == "black_plastic":
        return _plastic(_round(u(*BLACK_RANGE, 3)), u(*SATIN_ROUGHNESS), finish)
    if finish == "screen":
        return _plastic(_round(u(*SCREEN_RANGE, 3)), 0.0, finish)
    if finish == "pale_matte":
        return {"type": "diffuse", "colour": _pale(rng), "finish": finish}
    if finish in ("matte", "cloth"):
        return {"type": "diffuse", "colour": _round(u(*COLOUR_RANGE, 3)), "finish": finish}
    if finish == "label":
        colour = _pale(rng) if rng.random() < LABEL_PALE_PROBABILITY else _saturated(rng)
        if rng.random() < LABEL_MATTE_PROBABILITY:
            return {"type": "diffuse", "colour": colour, "finish": finish}
        return _plastic(colour, u(*SATIN_ROUGHNESS), finish)
    if finish == "steel":
        return _metal("Cr", u(*STEEL_ROUGHNESS), finish)
    if finish == "aluminium":
        return _metal("Al", u(*ALUMINIUM_ROUGHNESS), finish)
    if finish == "foil":
        return _metal("Al", u(*FOIL_ROUGHNESS), finish)
    if finish == "metal":
        return _metal(str(rng.choice(METALS)), u(*METAL_ROUGHNESS), finish)
    raise ValueError(f"unknown finish {finish!r}")


def to_mitsuba(spec: dict[str, Any]) -> dict[str, Any]:
    """The Mitsuba 3 BSDF dict of a material spec (plain dicts; ``mi.load_dict`` ready)."""
    kind = spec["type"]
    if "smudge" in spec:
        # the mesh carries the per-vertex weight (render.py writes it beside the vertices)
        clean = {k: v for k, v in spec.items() if k != "smudge"}
        film = {**clean, "type": "roughdielectric", "alpha": spec["smudge"]["alpha"]}
        return {"type": "blendbsdf",
                "weight": {"type": "mesh_attribute", "name": SMUDGE_ATTRIBUTE},
                "bsdf_0": to_mitsuba(clean), "bsdf_1": to_mitsuba(film)}
    if kind in ("dielectric", "thindielectric", "roughdielectric"):
        bsdf: dict[str, Any] = {"type": kind, "int_ior": spec["ior"], "ext_ior": AIR_IOR,
                                "specular_transmittance": {"type": "rgb", "value": spec["tint"]}}
        if kind == "roughdielectric":
            bsdf.update(distribution="ggx", alpha=spec["alpha"])
        return bsdf
    if kind == "diffuse":
        return {"type": "diffuse", "reflectance": {"type": "rgb", "value": spec["colour"]}}
    if kind == "plastic":
        inner = {"int_ior": spec["ior"],
                 "diffuse_reflectance": {"type": "rgb", "value": spec["colour"]}}
        if spec["alpha"] > 0:
            return {"type": "roughplastic", "distribution": "ggx", "alpha": spec["alpha"],
                    **inner}
        return {"type": "plastic", **inner}
    if kind == "metal":
        return {"type": "roughconductor", "material": spec["metal"], "distribution": "ggx",
                "alpha": spec["alpha"]}
    raise ValueError(f"unknown material type {kind!r}")
