"""Random materials: JSON-able specs (written to scene metadata) and their Mitsuba dicts.

A spec is a plain dict with a ``"type"``:
- transparent: ``dielectric`` (smooth glass), ``roughdielectric`` (frosted or worn glass,
  GGX roughness ``alpha``), ``thindielectric`` (a thin film); all with ``ior`` (1.33 water -
  1.6 dense flint glass) and a ``tint`` (linear RGB transmittance, 1 = clear);
- opaque distractors: ``diffuse`` (``colour``), ``plastic`` (``colour``, ``ior`` 1.5 coat,
  optional ``alpha``), ``metal`` (``metal`` name of Mitsuba's conductor table, ``alpha``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

#: index of refraction range of the transparent objects (water to dense glass)
IOR_RANGE = (1.33, 1.6)
#: probabilities of the glass kinds
GLASS_KINDS = {"dielectric": 0.6, "roughdielectric": 0.25, "thindielectric": 0.15}
#: GGX roughness of rough glass
GLASS_ROUGHNESS = (0.02, 0.15)
#: probability that a glass object is tinted, and the lowest transmittance of a tint channel
TINT_PROBABILITY = 0.3
TINT_MIN = 0.55
#: probabilities of the opaque kinds
OPAQUE_KINDS = {"diffuse": 0.4, "plastic": 0.35, "metal": 0.25}
METALS = ("Al", "Au", "Cu", "Cr", "Ag")
METAL_ROUGHNESS = (0.01, 0.3)
#: the refractive index of air outside every object
AIR_IOR = 1.000277
#: opaque kinds that make a depth sensor drop out in highlights (see sensor.py)
SHINY_KINDS = ("metal", "plastic")


def _pick(rng: np.random.Generator, table: dict[str, float]) -> str:
    names = list(table)
    return str(rng.choice(names, p=np.array(list(table.values())) / sum(table.values())))


def sample_glass(rng: np.random.Generator) -> dict[str, Any]:
    """A random transparent material spec."""
    kind = _pick(rng, GLASS_KINDS)
    tint = [1.0, 1.0, 1.0]
    if rng.random() < TINT_PROBABILITY:
        tint = [round(float(t), 3) for t in rng.uniform(TINT_MIN, 1.0, 3)]
    spec: dict[str, Any] = {"type": kind, "ior": round(float(rng.uniform(*IOR_RANGE)), 3),
                            "tint": tint}
    if kind == "roughdielectric":
        spec["alpha"] = round(float(rng.uniform(*GLASS_ROUGHNESS)), 3)
    return spec


def sample_opaque(rng: np.random.Generator) -> dict[str, Any]:
    """A random opaque distractor material spec."""
    kind = _pick(rng, OPAQUE_KINDS)
    colour = [round(float(c), 3) for c in rng.uniform(0.03, 0.8, 3)]
    if kind == "diffuse":
        return {"type": "diffuse", "colour": colour}
    if kind == "plastic":
        return {"type": "plastic", "colour": colour, "ior": 1.5,
                "alpha": round(float(rng.uniform(0.0, 0.3)), 3)}
    return {"type": "metal", "metal": str(rng.choice(METALS)),
            "alpha": round(float(rng.uniform(*METAL_ROUGHNESS)), 3)}


def to_mitsuba(spec: dict[str, Any]) -> dict[str, Any]:
    """The Mitsuba 3 BSDF dict of a material spec (plain dicts; ``mi.load_dict`` ready)."""
    kind = spec["type"]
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
