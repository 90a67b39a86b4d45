"""Resample: splat the planned (particle, slice) pairs into the resident slab's texture.

resampler.py draws the pairs. Particles smaller than a pixel deposit their mass per pixel
(the pixel-mass footprint): pixel_tiles_plan.py / pixel_tiles.py give each one a tile of its
pixel masses, computed once; mass_blocks_plan.py / mass_blocks.py draw such a particle's
pairs a block of slices at a time. Each *_plan.py is the CPU half (NumPy, testable without a
GPU) of the module beside it."""
