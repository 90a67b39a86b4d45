"""Overlays drawn over an image or the viewport with the gpu module and blf: the colour bar
(colour_bar.py; its layout and pixels come from sph_volume/views/colour_bar.py)."""
