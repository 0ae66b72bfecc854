"""Elastic sprag of the lip: the friction coefficient above which steady sliding cannot stand.

Why this module: about a fifth of the five-parameter design space has a statically divergent
sliding state (``fem.evaluate``'s ``steady_sliding_stable`` false: a positive real root of
the linearised sliding system). The frozen-preload loci (``fem.loci``) show that the
divergence starts at a friction coefficient that does not depend on the contact penalty
(the same to 0.01 for penalty factors 100, 300 and 1000), which is the signature of a sprag
(Jarvis and Mills 1963; Spurr 1961): a structure whose tangential compliance pushes the
contact point *into* the surface when friction drags it, so that friction raises the normal
force that raises the friction.

The loop, at one contact point of the preloaded section (static, linear about the preload):
a change of the normal force ``dN`` and of the friction force ``dF = s mu dN`` (``s`` the
sliding sign of :func:`fem.preload.solve_preload`) move the contact point vertically by
``dz = C_zz dN + C_zy dF``, and the penalty gives ``dN = -k dz``. A non-zero solution exists
when ``1 + k (C_zz + s mu C_zy) = 0``; for a stiff contact (``k C_zz >> 1``) the threshold is

    mu_sprag = -C_zz / (s C_zy),

a property of the section's compliance alone, hence independent of the penalty. It is finite
only when ``s C_zy < 0`` (friction pushes the tip down into the glass); with the other sign
(a lip leaning far enough, like the baseline's at the calibrated point) friction lowers the
normal force and no friction coefficient sprags. ``C`` is the compliance of the preloaded
section (tangent with initial stress, no contact) with the vertebrae held: the full model adds
the vertebra's support, the blade's twist along its length and the levers, so its threshold
differs (measured on one design: 0.755 in the full frozen loci against 0.89 here); the sign
and the order of magnitude are what this diagnostic is for.

Hand-written because no library computes it: it is two sparse solves with the section's own
tangent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.sparse.linalg import splu

from fem.preload import Preload, _SectionSolid
from fem.section_mesh import STEEL, SectionMesh

__all__ = ["SpragCheck", "sprag_friction_coefficient"]


@dataclass(frozen=True)
class SpragCheck:
    """Compliances (m per N/m, per unit blade length) at each contact point and the threshold."""

    c_zz: tuple[float, ...]
    c_zy: tuple[float, ...]
    mu_sprag: tuple[float, ...]  # per contact point; inf where friction cannot sprag

    @property
    def friction_coefficient(self) -> float:
        """The smallest threshold over the contact points (inf: no sprag at any mu)."""
        return min(self.mu_sprag, default=math.inf)


def sprag_friction_coefficient(
    smesh: SectionMesh, preload: Preload, sliding_sign: int
) -> SpragCheck:
    """The elastic sprag threshold of the preloaded section (see the module docstring).

    ``sliding_sign`` must be the one the preload was solved with (``fem.pipeline`` passes
    ``-stroke``). Axial DOFs and the vertebrae's in-plane DOFs are held.
    """
    if sliding_sign not in (1, -1):
        raise ValueError(f"sliding_sign: accepted values are +1 and -1, got {sliding_sign}")
    solid = _SectionSolid(smesh)
    _, K, _, _ = solid.state(preload.u)
    n = solid.basis.N
    steel = np.unique(solid.basis.element_dofs[:, smesh.material == STEEL])
    held = np.unique(np.concatenate([np.arange(0, n, 3), steel[steel % 3 != 0]]))
    free = np.setdiff1d(np.arange(n), held)
    lu = splu(K.tocsr()[free][:, free].tocsc())
    c_zz, c_zy, mu = [], [], []
    for dz, dy in zip(preload.contact_dofs_z, preload.contact_dofs_y, strict=True):
        iz, iy = int(np.searchsorted(free, dz)), int(np.searchsorted(free, dy))
        unit = np.zeros(len(free))
        unit[iz] = 1.0
        zz = float(lu.solve(unit)[iz])
        unit[iz], unit[iy] = 0.0, 1.0
        zy = float(lu.solve(unit)[iz])
        c_zz.append(zz)
        c_zy.append(zy)
        mu.append(-zz / (sliding_sign * zy) if sliding_sign * zy < 0 else math.inf)
    return SpragCheck(tuple(c_zz), tuple(c_zy), tuple(mu))
