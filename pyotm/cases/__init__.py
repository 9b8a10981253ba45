"""Validation cases: each supplies geometry, a drive and the quantities to record; the solver knows
nothing about them (shared/design/ARCHITECTURE.md).

- :mod:`pyotm.cases.spherical_cap` — the Campbell et al. (2007) explosively driven 304L spherical
  cap of the paper, §3 (geometry, resolution presets, back-surface facets, witness nodes).
"""
