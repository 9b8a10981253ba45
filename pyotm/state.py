"""Simulation state: nodes and material points as plain structure-of-arrays (SI units).

The layout follows ``shared/design/ARCHITECTURE.md``. Every array is C-ordered and float64 (or
``np.intc`` / bool), so the kernels receive views without copies (see ``fortran/README.md``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Nodes:
    """Nodal set of the max-ent interpolation, eq. (2).

    x : (N, 3) current positions [m];  v : (N, 3) velocities [m/s];  mass : (N,) lumped mass [kg].
    fixed : (N, 3) bool, components whose velocity is prescribed (``prescribed_velocity``).
    """

    x: np.ndarray
    v: np.ndarray
    mass: np.ndarray
    fixed: np.ndarray
    prescribed_velocity: np.ndarray

    @classmethod
    def at_rest(cls, x: np.ndarray) -> "Nodes":
        x = np.ascontiguousarray(x, dtype=np.float64)
        n = len(x)
        return cls(x=x, v=np.zeros((n, 3)), mass=np.zeros(n), fixed=np.zeros((n, 3), bool),
                   prescribed_velocity=np.zeros((n, 3)))

    def __len__(self) -> int:
        return len(self.x)


@dataclass
class MaterialPoints:
    """Material points, eq. (1): they carry mass, volume and all local state.

    x : (M, 3) positions [m];  mass : (M,) [kg];  volume : (M,) current volume [m^3];
    volume0 : (M,) reference volume [m^3];  F : (M, 3, 3) deformation gradient;
    stress : (M, 3, 3) Cauchy stress [Pa];  energy_density : (M,) incremental free-energy density
    per unit *reference volume* [J/m^3] (the W of eq. 3, see docs/eigenerosion.md);
    failed : (M,) bool, eroded points (eq. 5);  spacing : (M,) nodal spacing h of the max-ent
    neighbourhood [m];  length0 : (M,) shortest node-to-node distance around the point in the
    reference configuration [m] (the length of the CFL condition);  internal : material-specific state arrays (e.g. ``plastic_strain``,
    ``temperature``), created by ``Material.initial_state``.
    """

    x: np.ndarray
    mass: np.ndarray
    volume: np.ndarray
    volume0: np.ndarray
    F: np.ndarray
    stress: np.ndarray
    energy_density: np.ndarray
    failed: np.ndarray
    spacing: np.ndarray
    length0: np.ndarray
    internal: dict[str, np.ndarray] = field(default_factory=dict)

    @classmethod
    def undeformed(cls, x, volume, density, spacing, length0=None) -> "MaterialPoints":
        """Points at rest in the reference configuration; ``length0`` defaults to ``spacing``."""
        x = np.ascontiguousarray(x, dtype=np.float64)
        m = len(x)
        volume = np.ascontiguousarray(volume, dtype=np.float64)
        return cls(
            x=x,
            mass=density * volume,
            volume=volume.copy(),
            volume0=volume.copy(),
            F=np.tile(np.eye(3), (m, 1, 1)),
            stress=np.zeros((m, 3, 3)),
            energy_density=np.zeros(m),
            failed=np.zeros(m, dtype=bool),
            spacing=np.broadcast_to(np.asarray(spacing, dtype=np.float64), (m,)).copy(),
            length0=np.broadcast_to(np.asarray(spacing if length0 is None else length0,
                                               dtype=np.float64), (m,)).copy(),
        )

    def __len__(self) -> int:
        return len(self.x)
