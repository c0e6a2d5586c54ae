"""Regenerates hazard_stripes.png, the follow-the-line band texture: yellow/black chevron hazard
stripes, half yellow, like MASH's Decals/Hazard-Stripes. One tile spans the band's width (5.8 m)
and 5.8 m of its length (common.xml's texrepeat), with two chevrons whose apex points along the
image's rows; the chevrons are symmetric about the band's centre line, so a mirrored layout sees
them mirrored. Run: python assets/xml/textures/make_textures.py"""
from pathlib import Path

import imageio.v3 as iio
import numpy as np

SIZE = 64
CHEVRONS = 2
row, column = np.mgrid[0:SIZE, 0:SIZE] + 0.5
yellow = ((column + np.abs(row - SIZE / 2)) // (SIZE / (2 * CHEVRONS))) % 2 == 0
image = np.zeros((SIZE, SIZE, 3), np.uint8)
image[yellow] = (250, 215, 20)
image[~yellow] = (20, 20, 20)
iio.imwrite(Path(__file__).with_name("hazard_stripes.png"), image)
