"""pyotm: Optimal Transportation Meshfree simulation of dynamic fracture with eigenerosion."""

__version__ = "0.1.0"
