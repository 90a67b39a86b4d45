"""Occlusion culling: skip particles drawn only behind pixels that are already opaque.

occlusion.py is the CPU half (the opacity mipmap and the test of a particle against it);
opacity.py reduces the ray caster's transmittance to the mipmap's first level on the GPU."""
