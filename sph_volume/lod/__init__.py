"""Hierarchy: the octree of merged particles and the per-view level-of-detail selection.

build (hierarchy.py) -> cache it on disk (cache.py) or refit it to the next time step
(refit.py); snapshots larger than memory get a forest of them (out_of_core.py); select.py
walks one for a view and returns the particles the frame draws."""
