"""Simulation: procedural indoor scenes, their 2.5D collision world, MuJoCo rendering and synthetic datasets.

Only this package imports mujoco (lazily, in :mod:`agninav.sim.render`).
"""
