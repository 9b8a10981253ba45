"""Does the 304L law neck before its uniform membrane reaches W_crit? The Marciniak–Kuczynski
analysis of the expanding shell (``pyotm.material.necking``) against the uniform failure strain
of eigenerosion at each of the cap's resolutions.

    python examples/necking_limit.py [--out docs/images/necking_limit.png]

For each stretching rate and groove depth 1 - f0 it prints the bulk's in-plane log strain at
which the groove localises, the bulk thickness then (from 3 mm) and the bulk's W; for each
resolution (its ball radius ε = √(s L), docs/eigenerosion.md) the in-plane strain at which the
uniform membrane reaches W_crit = G_c / (C ε), and the bulk strain at which a groove of 1 %
reaches it first. Necks can carry the fracture only where the limit strain is the smaller.
"""

import argparse

import numpy as np

from pyotm.erosion import C_UNIFORM_STRAIN
from pyotm.material import Steel304L
from pyotm.material.membrane import equibiaxial_membrane, strain_at_energy
from pyotm.material.necking import marciniak_kuczynski

#: the cap's presets: ball radius ε = √(s L) [m] (docs/eigenerosion.md, "C and ε")
EPSILON_M = {"tiny": 2.372e-3, "default": 1.579e-3, "fine": 1.158e-3, "paper": 0.946e-3}
THICKNESS_M = 3e-3
RATES = (1e4, 1e5)
GROOVES = (0.95, 0.97, 0.98, 0.99, 0.995, 0.998, 0.999)
STRAIN, STEPS = 1.5, 1500         # bulk in-plane log strain range and M-K steps (de = 0.001)
#: the uniform membrane's steps: W's viscous term is O(dt); 6000 is within 0.001 of dt -> 0
MEMBRANE_STEPS = 6000


def main(out: str | None) -> None:
    steel = Steel304L()
    curves = {}
    print("M-K equibiaxial limit strain (bulk in-plane log strain at localisation)")
    print(f"{'rate [1/s]':>10} {'f0':>6} {'limit':>7} {'bulk t [mm]':>11} {'bulk W [MJ/m3]':>14}")
    for rate in RATES:
        for f0 in GROOVES:
            h = marciniak_kuczynski(steel, rate, STRAIN, f0, steps=STEPS)
            curves[rate, f0] = h
            t = THICKNESS_M * np.exp(h.bulk_thickness_strain[-1]) * 1e3
            w = h.bulk_energy_density[-1] / 1e6
            print(f"{rate:10.0e} {f0:6.3f} {h.limit_strain:7.3f} {t:11.2f} {w:14.1f}")
    print("\nuniform failure against necking, C = %.3f" % C_UNIFORM_STRAIN)
    print(f"{'preset':>8} {'eps [mm]':>8} {'W_crit [MJ/m3]':>14} {'rate':>6} "
          f"{'uniform membrane':>16} {'1 % groove':>10} {'M-K limit, 1 %':>14}")
    for rate in RATES:
        membrane = equibiaxial_membrane(steel, rate, STRAIN, MEMBRANE_STEPS)
        groove = curves[rate, 0.99]
        for name, eps in EPSILON_M.items():
            w_crit = steel.G_c / (C_UNIFORM_STRAIN * eps)
            uniform = strain_at_energy(membrane, w_crit)
            k = np.flatnonzero(groove.groove_energy_density >= w_crit)
            first = groove.strain[k[0]] if len(k) else np.nan
            print(f"{name:>8} {eps * 1e3:8.3f} {w_crit / 1e6:14.1f} {rate:6.0e} "
                  f"{uniform:16.3f} {first:10.3f} {groove.limit_strain:14.3f}")
    if out:
        plot(curves, steel, out)


def plot(curves, steel, out: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for f0 in GROOVES:
        h = curves[1e4, f0]
        ax.plot(h.strain, h.groove_strain, label=f"f0 = {f0}")
    membrane = equibiaxial_membrane(steel, 1e4, STRAIN, MEMBRANE_STEPS)
    for name, eps in EPSILON_M.items():
        e = strain_at_energy(membrane, steel.G_c / (C_UNIFORM_STRAIN * eps))
        ax.axvline(e, color="grey", ls=":")
        ax.text(e, 0.02, f" {name}", rotation=90, va="bottom", color="grey", fontsize=8)
    ax.set_xlabel("bulk in-plane log strain e")
    ax.set_ylabel("groove major log strain")
    ax.set_title("304L, equibiaxial at 1e4 1/s: M-K groove strain; dotted: uniform failure (W_crit)",
                 fontsize=9)
    ax.set_ylim(0, 2.0)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    print(f"wrote {out}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", help="write the figure here (PNG)")
    main(parser.parse_args().out)
