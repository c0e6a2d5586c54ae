"""A 5x7 bitmap font for the digits 0-9, drawn in code, and the renderer of the grid task's cell images.

The grid task of Hussein et al. 2017 (§5.1) shows the agent "an 84×84 image of the number" of its
cell. The glyphs are a hand-written table rather than a font file so the images are identical on
every machine (no PIL, no system fonts, nothing downloaded): an agent's pixels, and therefore a
trained policy, do not depend on where it was rendered.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np

GLYPH_HEIGHT = 7
GLYPH_WIDTH = 5
GLYPH_SPACING = 1
"""Blank font columns between two digits, so that "11" does not read as one wide bar."""

_GLYPH_ROWS: dict[str, tuple[str, ...]] = {
    "0": (".###.", "#...#", "#..##", "#.#.#", "##..#", "#...#", ".###."),
    "1": ("..#..", ".##..", "..#..", "..#..", "..#..", "..#..", ".###."),
    "2": (".###.", "#...#", "....#", "...#.", "..#..", ".#...", "#####"),
    "3": ("#####", "...#.", "..#..", "...#.", "....#", "#...#", ".###."),
    "4": ("...#.", "..##.", ".#.#.", "#..#.", "#####", "...#.", "...#."),
    "5": ("#####", "#....", "####.", "....#", "....#", "#...#", ".###."),
    "6": ("..##.", ".#...", "#....", "####.", "#...#", "#...#", ".###."),
    "7": ("#####", "....#", "...#.", "..#..", ".#...", ".#...", ".#..."),
    "8": (".###.", "#...#", "#...#", ".###.", "#...#", "#...#", ".###."),
    "9": (".###.", "#...#", "#...#", ".####", "....#", "...#.", ".##.."),
}
"""Each digit as 7 rows of 5 columns, ``#`` for ink, top row first."""

GLYPHS: dict[str, np.ndarray] = {
    digit: np.array([[c == "#" for c in row] for row in rows], dtype=bool)
    for digit, rows in _GLYPH_ROWS.items()
}
"""Each digit as a (7, 5) boolean mask, True where the digit is inked."""


def number_mask(number: int) -> np.ndarray:
    """The boolean mask of ``number`` at one pixel per font dot: (7, 6 * digits - 1)."""
    if number < 0:
        raise ValueError(f"only non-negative numbers can be drawn, got {number}")
    digits = str(number)
    width = len(digits) * (GLYPH_WIDTH + GLYPH_SPACING) - GLYPH_SPACING
    mask = np.zeros((GLYPH_HEIGHT, width), dtype=bool)
    for i, digit in enumerate(digits):
        left = i * (GLYPH_WIDTH + GLYPH_SPACING)
        mask[:, left : left + GLYPH_WIDTH] = GLYPHS[digit]
    return mask


def render_number(number: int, height: int = 84, width: int = 84, *, margin: int = 4) -> np.ndarray:
    """``number`` in white on black, centred and scaled by the largest whole factor that fits.

    A whole-number scale keeps every font dot a square block of equal size, so strokes stay crisp
    (no interpolation blur) and all cells of one digit count look alike. ``margin`` pixels stay
    black on every side so a digit never touches the frame, which a convolution would see as an
    edge feature. Returns a (height, width) uint8 image with values 0 and 255.
    """
    mask = number_mask(number)
    scale = min((height - 2 * margin) // mask.shape[0], (width - 2 * margin) // mask.shape[1])
    if scale < 1:
        raise ValueError(f"{number} does not fit in {height}x{width} pixels with margin {margin}")
    big = np.repeat(np.repeat(mask, scale, axis=0), scale, axis=1)
    top = (height - big.shape[0]) // 2
    left = (width - big.shape[1]) // 2
    image = np.zeros((height, width), dtype=np.uint8)
    image[top : top + big.shape[0], left : left + big.shape[1]] = np.where(big, 255, 0)
    return image


@lru_cache(maxsize=8)
def number_images(count: int, height: int = 84, width: int = 84) -> np.ndarray:
    """Images of the numbers 1..``count`` as one read-only (count, height, width, 1) uint8 array.

    Cached per size and read-only so every environment of one grid size shares a single copy (900
    images of 84x84 are 6.4 MB) and nothing can alter it through a view.
    """
    images = np.stack([render_number(n, height, width) for n in range(1, count + 1)])[..., None]
    images.flags.writeable = False
    return images
