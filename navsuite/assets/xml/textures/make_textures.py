"""Regenerates hazard_stripes.png, the follow-the-line band texture (yellow/black diagonal stripes,
about half yellow, like MASH's Decals/Hazard-Stripes). The stripes run where x - y (in pixels) is
constant, which on the floor is across the room's diagonal: a layout reflected across that
diagonal (``mirror_layout``) then sees the same stripes, mirrored.
Run: python assets/xml/textures/make_textures.py"""
from pathlib import Path

import imageio.v3 as iio
import numpy as np

SIZE = 64
y, x = np.mgrid[0:SIZE, 0:SIZE]
yellow = ((x - y) // (SIZE // 2)) % 2 == 0
image = np.zeros((SIZE, SIZE, 3), np.uint8)
image[yellow] = (250, 215, 20)
image[~yellow] = (20, 20, 20)
iio.imwrite(Path(__file__).with_name("hazard_stripes.png"), image)
