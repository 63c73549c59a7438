"""Surface materials: a Lambertian term with an optional Phong specular lobe.

For an emitter and detector that sit together, light that meets a surface at incidence ``i``
returns to the detector with the relative strength

    f(i) = diffuse * cos(i) + specular * max(cos(2 i), 0) ** shininess

(Phong's model with N.L = cos i and R.V = cos 2i). ``diffuse`` is relative to the reference
material, varnished wood, whose diffuse value is 1; the electronics' gain is stated for it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from .config import Section

__all__ = ["Material", "return_strength", "materials_from_config"]


@dataclass(frozen=True)
class Material:
    name: str
    diffuse: float = 1.0
    specular: float = 0.0
    shininess: float = 20.0

    def __post_init__(self):
        if self.diffuse < 0 or self.specular < 0 or self.shininess < 0:
            raise ValueError(f"material {self.name!r}: diffuse, specular and shininess must be >= 0")

    def scaled(self, factor: float) -> "Material":
        """The same surface with its reflectivity multiplied by ``factor`` (paint, dirt, ageing)."""
        return Material(f"{self.name}*{factor:g}", self.diffuse * factor, self.specular * factor, self.shininess)


def return_strength(cos_incidence: np.ndarray, diffuse: np.ndarray, specular: np.ndarray,
                    shininess: np.ndarray) -> np.ndarray:
    """Relative two-way return f(i) for arrays of incidence cosines and per-hit material terms.

    All arguments broadcast together; ``cos_incidence`` in [0, 1]. Returns the same shape.
    """
    c = np.clip(cos_incidence, 0.0, 1.0)
    out = diffuse * c
    cos2 = 2.0 * c * c - 1.0
    lit = (cos2 > 0.0) & (np.broadcast_to(specular, c.shape) > 0.0)
    if lit.any():            # the lobe only where it can shine: pow is the costly part
        sp, sh = np.broadcast_to(specular, c.shape)[lit], np.broadcast_to(shininess, c.shape)[lit]
        out = np.array(out, dtype=float, copy=True)
        out[lit] += sp * cos2[lit] ** sh
    return out


def materials_from_config(section: Section) -> dict[str, Material]:
    """Read a ``materials:`` mapping of name -> {diffuse, specular, shininess}."""
    out: dict[str, Material] = {}
    for name in section.keys():
        m = section.section(name)
        out[name] = Material(
            name=name,
            diffuse=m.number("diffuse", minimum=0.0),
            specular=m.number("specular", 0.0, minimum=0.0),
            shininess=m.number("shininess", 20.0, minimum=0.0),
        )
        m.done()
    if not out:
        raise section.error("materials", "at least one material is needed")
    return out


def lookup(materials: Mapping[str, Material], name: str, section: Section, key: str) -> Material:
    if name not in materials:
        raise section.error(key, f"unknown material {name!r} (known: {', '.join(sorted(materials))})")
    return materials[name]
