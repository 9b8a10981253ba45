"""Compressible Neo-Hookean solid (fortran/elastic.f90): the elastic material of the solver's
verification tests and of the brittle Kalthoff-Winkler case. Implements the material protocol of
``pyotm.material``."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import _kernels
from .._threads import using_threads
from .steel import skip_mask


#: the choices of ``NeoHookean.erosion_energy``: the kernel's ``tensile`` switch of each
EROSION_ENERGIES = {"total": 0, "tensile": 1}


@dataclass(frozen=True)
class NeoHookean:
    """``W = mu/2 (tr C - 3) - mu ln J + lambda/2 (ln J)^2`` per unit reference volume [J/m^3].

    Built from Young's modulus ``E`` [Pa], Poisson's ratio ``nu`` and ``density`` rho0 [kg/m^3].
    ``erosion_energy`` chooses the ``energy_density`` the update reports (the W eigenerosion
    reads; the stress is the same): ``"total"`` (default) W itself, ``"tensile"`` its tensile
    part W+ of the spectral split (Miehe, Welschinger & Hofacker 2010) in principal stretches
    c_i = lambda_i^2 (eigenvalues of B = F F^T),
    ``W+ = sum_{c_i > 1} mu/2 (c_i - 1 - ln c_i) + lambda/2 <ln J>+^2`` (W is the same sum over
    every i with ln J unclipped), so that compression releases nothing (docs/eigenerosion.md).
    """

    E: float
    nu: float
    density: float
    erosion_energy: str = "total"

    def __post_init__(self):
        for name, value, ok, valid in (("E", self.E, self.E > 0, "> 0 Pa"),
                                       ("nu", self.nu, -1 < self.nu < 0.5, "in (-1, 0.5)"),
                                       ("density", self.density, self.density > 0, "> 0 kg/m^3")):
            if not (np.isfinite(value) and ok):
                raise ValueError(f"NeoHookean: {name} = {value!r} is not valid; it must be {valid}")
        if self.erosion_energy not in EROSION_ENERGIES:
            raise ValueError(f"NeoHookean: erosion_energy = {self.erosion_energy!r} is not valid; "
                             f"it must be one of {', '.join(EROSION_ENERGIES)}")

    @property
    def shear_modulus(self) -> float:
        return self.E / (2 * (1 + self.nu))

    @property
    def lame_lambda(self) -> float:
        return self.E * self.nu / ((1 + self.nu) * (1 - 2 * self.nu))

    def initial_state(self, m: int) -> dict[str, np.ndarray]:
        return {}

    def update(self, F_old, F_new, dt, internal, stress, energy_density, threads=None,
               skip=None) -> None:
        """Cauchy stress and strain-energy density (W or W+, ``erosion_energy``) at ``F_new``
        (the model has no history); points of the bool mask ``skip`` are left untouched."""
        with using_threads(threads):
            _kernels.neo_hookean(self.shear_modulus, self.lame_lambda,
                                 EROSION_ENERGIES[self.erosion_energy], F_new.T,
                                 skip_mask(skip, len(F_new)), stress.T, energy_density)

    def wave_speed(self, internal) -> float:
        """Small-strain longitudinal wave speed ``sqrt((lambda + 2 mu) / rho0)`` [m/s]."""
        return float(np.sqrt((self.lame_lambda + 2 * self.shear_modulus) / self.density))
