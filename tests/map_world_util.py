"""A small hand-made map with a bending route through it, for the map-based commands' tests."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image


def hand_made_world(root: Path) -> tuple[Path, Path]:
    """A 100 m square map with walls and blocks, and a bending route through it."""
    img = np.zeros((400, 400), np.uint8)  # 0.25 m per pixel
    img[::40, :] = 255
    img[:, 100:103] = 255
    img[:, 300:303] = 255
    for r, c in ((60, 220), (180, 250), (250, 140), (320, 260)):
        img[r : r + 12, c : c + 16] = 255
    Image.fromarray(img).save(root / "map.png")
    (root / "map.yaml").write_text(
        "image: map.png\nresolution: 0.25\n"
        "pixel_from_world:\n  - [0.0, -4.0, 200.0]\n  - [-4.0, 0.0, 200.0]\noccupied_value: 255\n"
    )
    # a bending route with no symmetry (a circle or a pure S would fit rotated), a pose every
    # ~2 m
    x = np.linspace(-40, 40, 45)
    y = 15 * np.sin(x / 12) + 0.01 * x**2 - 8
    poses = np.column_stack([x, y, np.arctan2(np.gradient(y), np.gradient(x))])
    np.savetxt(root / "route.txt", poses, fmt="%.6f")
    shifted = poses + [0.0, 1.0, 0.0]  # a second drive of the route, 1 m aside, for training
    np.savetxt(root / "route_b.txt", shifted, fmt="%.6f")
    return root / "map.yaml", root / "route.txt"
