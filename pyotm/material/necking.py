"""Marciniak–Kuczynski (M-K) necking analysis of a stretched sheet, with any material of the
protocol: the strain at which a thin plate with a thickness groove localises into a neck.

Two zones of one plate, stretched in plane stress (σ33 = 0 in each). The bulk zone a follows the
proportional path ``F_a = diag(e^{e}, e^{ρ e}, λ3a)`` at the constant rate ``ė`` of its major
strain ``e``. The groove b, a band normal to x1 whose initial thickness is ``f0`` times the
bulk's, has ``F_b = diag(e^{e1b}, e^{ρ e}, λ3b)``: compatibility along the groove (x2) gives
it the bulk's minor strain, and equilibrium across it the same force per unit length,

    f0 λ3b σ11_b = λ3a σ11_a        (t = t0 λ3, the width along x2 common to both).

Each step solves the three unknowns λ3a, e1b, λ3b (secants, :func:`plane_stress_step` for the
plane-stress ones) with the material's own update over the same ``dt``, so the groove's higher
strain rate, its own adiabatic heating and its hardening all enter. The plate has *localised*
when the groove's strain increment reaches ``localised_ratio`` (10, the usual choice) times the
bulk's; the bulk's major strain then is the limit strain. ρ = 1 is the expanding shell's
equibiaxial stretch (groove orientation immaterial for an isotropic material); ρ = 0 is plane
strain, where for a rate-independent material and f0 → 1 the limit strain tends to the
maximum-force (Hill) strain — the check of the method (tests/test_necking.py).

The analysis is quasi-static and long-wave: no inertia (which delays necks shorter than a few
thicknesses, Mercier & Molinari 2003) and no neck width. It says whether the material law,
with a given thickness scatter, necks before a uniform membrane reaches W_crit.
Marciniak & Kuczynski, Int. J. Mech. Sci. 9 (1967) 609; Hutchinson & Neale, in *Mechanics of
Sheet Metal Forming* (1978) 127 (rate-sensitive form).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from .membrane import _positive, plane_stress_step

#: the groove has localised when its strain increment is this many times the bulk's
LOCALISED_RATIO = 10.0


@dataclass
class NeckingHistory:
    """One M-K analysis, K steps (SI units). ``limit_strain`` is the bulk major log strain at
    which the groove localised, NaN if it did not by the end."""

    strain: np.ndarray                   # (K,) bulk major log strain e
    groove_strain: np.ndarray            # (K,) groove major log strain e1b
    thickness_ratio: np.ndarray          # (K,) current t_b / t_a
    bulk_thickness_strain: np.ndarray    # (K,) ln λ3a, the bulk's log strain through the thickness
    bulk_energy_density: np.ndarray      # (K,) W of the bulk [J/m^3 of reference volume]
    groove_energy_density: np.ndarray    # (K,) W of the groove
    bulk_plastic_strain: np.ndarray      # (K,)
    groove_plastic_strain: np.ndarray    # (K,)
    groove_temperature: np.ndarray       # (K,) [K]
    limit_strain: float


def marciniak_kuczynski(model, rate: float, strain: float, f0: float, path_ratio: float = 1.0,
                        steps: int = 400, localised_ratio: float = LOCALISED_RATIO,
                        tol: float = 1e-9) -> NeckingHistory:
    """Stretch the two-zone plate of the module docstring: bulk major log strain to ``strain`` at
    ``rate`` [1/s] in ``steps`` equal steps, minor strain ``path_ratio`` × major, groove of
    relative initial thickness ``f0`` in (0, 1]. Stops at localisation (the step at which the
    groove's strain increment reaches ``localised_ratio`` × the bulk's) or at ``strain``."""
    rate, strain = _positive("rate", rate), _positive("strain", strain)
    f0 = float(f0)
    if not (math.isfinite(f0) and 0 < f0 <= 1):
        raise ValueError(f"f0 = {f0!r} is not valid: the groove's relative thickness must be in "
                         "(0, 1]")
    rho = float(path_ratio)
    if not (math.isfinite(rho) and -0.5 <= rho <= 1):
        raise ValueError(f"path_ratio = {rho!r} is not valid: it must be in [-0.5, 1]")
    if not (isinstance(steps, (int, np.integer)) and steps >= 1):
        raise ValueError(f"steps = {steps!r} is not valid: it must be an integer >= 1")
    localised_ratio = _positive("localised_ratio", localised_ratio)
    de = strain / steps
    dt = de / rate
    names = ("strain", "groove_strain", "thickness_ratio", "bulk_thickness_strain",
             "bulk_energy_density", "groove_energy_density", "bulk_plastic_strain",
             "groove_plastic_strain", "groove_temperature")
    record = {name: np.zeros(steps) for name in names}
    bulk = (np.eye(3)[None].copy(), model.initial_state(1), 0.0)   # F, state, ln λ3
    groove = (np.eye(3)[None].copy(), model.initial_state(1), 0.0)
    e1b, ratio, limit, recorded = 0.0, 1.0, math.nan, 0
    for k in range(steps):
        e = (k + 1) * de
        F_a, state_a, stress_a, w_a, log3a = plane_stress_step(
            model, bulk[1], bulk[0], e, rho * e, dt, bulk[2] - (1 + rho) * de, tol)
        force_a = math.exp(log3a) * stress_a[0, 0, 0]
        trial = {}

        def force_balance(x):
            F, state, stress, w, log3 = plane_stress_step(
                model, groove[1], groove[0], x, rho * e, dt,
                groove[2] - (x - e1b) - rho * de, tol)
            trial[x] = (F, state, stress, w, log3)
            return f0 * math.exp(log3) * stress[0, 0, 0] - force_a

        lo, r_lo = e1b, force_balance(e1b)
        if r_lo >= 0:
            raise RuntimeError(f"M-K: the bulk's force fell at e = {e!r} (the bulk necks "
                               "diffusely before the groove localises)")
        r, b = max(ratio, 1.0), math.nan
        while True:
            hi = e1b + min(r, localised_ratio) * de
            if force_balance(hi) >= 0:
                b = brentq(force_balance, lo, hi, xtol=1e-14, rtol=1e-12)
                if b not in trial:
                    force_balance(b)
                break
            if r >= localised_ratio:
                break
            lo, r = hi, 2 * r
        if math.isnan(b):          # no balance below localised_ratio × the bulk's increment
            limit = e
            break
        F_b, state_b, _, w_b, log3b = trial[b]
        ratio = (b - e1b) / de
        e1b = b
        bulk, groove = (F_a, state_a, log3a), (F_b, state_b, log3b)
        values = (e, e1b, f0 * math.exp(log3b - log3a), log3a, w_a[0], w_b[0],
                  state_a["plastic_strain"][0], state_b["plastic_strain"][0],
                  state_b["temperature"][0] if "temperature" in state_b else math.nan)
        for name, value in zip(names, values):
            record[name][k] = value
        recorded = k + 1
        if ratio >= localised_ratio:
            limit = e
            break
    return NeckingHistory(**{name: values[:recorded] for name, values in record.items()},
                          limit_strain=limit)
