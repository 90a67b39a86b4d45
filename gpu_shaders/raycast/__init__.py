"""Cast: ray cast the slabs front to back into RGBA, depth and transmittance (raycaster.py),
and find where the rays can skip work (skipping.py)."""
