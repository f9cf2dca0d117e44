"""2-D occupancy maps: the scenes of the ``2d`` and ``4d`` scenarios.

A map is a ``(height, width)`` bool array, ``True`` = obstacle; cell ``(row, col)`` covers
``x ∈ [col, col+1)``, ``y ∈ [row, row+1)`` (1 px = 1 unit, y grows downward as in the image).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from pfdata.errors import PFError


@dataclass
class OccupancyMap:
    """An occupancy map scene (``True`` = obstacle)."""

    occupancy: np.ndarray
    seed: int | None = None
    params: dict[str, Any] = field(default_factory=dict)

    kind: ClassVar[str] = "map"

    def __post_init__(self) -> None:
        occ = np.asarray(self.occupancy)
        if occ.ndim != 2 or occ.shape[0] < 2 or occ.shape[1] < 2:
            raise PFError(f"an occupancy map must be a 2-D array, got shape {occ.shape}")
        self.occupancy = np.ascontiguousarray(occ.astype(np.uint8) != 0).view(np.uint8)

    @property
    def height(self) -> int:
        return int(self.occupancy.shape[0])

    @property
    def width(self) -> int:
        return int(self.occupancy.shape[1])

    @property
    def obstacle_ratio(self) -> float:
        return float(self.occupancy.mean())

    def to_record(self) -> dict[str, Any]:
        """Packed bits plus the shape: one Parquet row of the scenes table."""
        return {
            "kind": self.kind,
            "width": self.width,
            "height": self.height,
            "occupancy": np.packbits(self.occupancy.astype(bool)).tobytes(),
            "obstacle_ratio": self.obstacle_ratio,
            "seed": -1 if self.seed is None else int(self.seed),
        }

    @classmethod
    def from_record(cls, rec: dict[str, Any]) -> OccupancyMap:
        h, w = int(rec["height"]), int(rec["width"])
        bits = np.frombuffer(rec["occupancy"], dtype=np.uint8)
        occ = np.unpackbits(bits, count=h * w).reshape(h, w)
        seed = rec.get("seed")
        return cls(occ, seed=None if seed is None or seed < 0 else int(seed))

    def obstacle_points(self, n: int, seed: int = 0) -> np.ndarray:
        """``(n, 2)`` centres of obstacle cells (x, y), drawn without replacement when possible."""
        rows, cols = np.nonzero(self.occupancy)
        if rows.size == 0:
            return np.zeros((n, 2), dtype=np.float32)
        rng = np.random.default_rng(seed)
        idx = rng.choice(rows.size, size=n, replace=rows.size < n)
        idx.sort()
        return np.stack([cols[idx] + 0.5, rows[idx] + 0.5], axis=1).astype(np.float32)

    def free_components(self) -> np.ndarray:
        """Labels of 4-connected free regions (0 = obstacle)."""
        from scipy import ndimage

        labels, _ = ndimage.label(self.occupancy == 0)
        return labels


def generate_blob_map(
    seed: int,
    size: int = 256,
    ratio_range: tuple[float, float] = (0.2, 0.55),
    radius_frac: float = 0.05,
) -> OccupancyMap:
    """The paper's blob maps: circular blobs (radius ≈ 5 % of the width) until a random ratio.

    The target obstacle ratio ``r_obs`` is drawn uniformly in ``ratio_range`` per map.
    """
    rng = np.random.default_rng(seed)
    target = float(rng.uniform(*ratio_range))
    yy, xx = np.mgrid[0:size, 0:size]
    cx, cy = xx + 0.5, yy + 0.5
    occ = np.zeros((size, size), dtype=bool)
    mean_r = radius_frac * size
    while occ.mean() < target:
        c = rng.uniform(0, size, 2)
        r = max(2.0, rng.normal(mean_r, 0.3 * mean_r))
        x0, x1 = int(max(0, c[0] - r - 1)), int(min(size, c[0] + r + 2))
        y0, y1 = int(max(0, c[1] - r - 1)), int(min(size, c[1] + r + 2))
        sub = (cx[y0:y1, x0:x1] - c[0]) ** 2 + (cy[y0:y1, x0:x1] - c[1]) ** 2 <= r * r
        occ[y0:y1, x0:x1] |= sub
    params = {"size": size, "target_ratio": target, "radius_frac": radius_frac}
    return OccupancyMap(occ, seed=seed, params=params)


def load_map_image(path: str | Path, flip_y: bool = False) -> OccupancyMap:
    """Read a grayscale image (any PIL-readable file): pixel ≥ 128 free, < 128 obstacle.

    Row 0 is the top of the image (y grows downward) unless ``flip_y``.
    """
    from PIL import Image, UnidentifiedImageError

    path = Path(path)
    if not path.is_file():
        raise PFError(f"scene image not found: {path}")
    try:
        with Image.open(path) as im:
            gray = np.asarray(im.convert("L"))
    except (UnidentifiedImageError, OSError, ValueError) as exc:
        raise PFError(f"cannot read scene image {path}: {exc}") from exc
    occ = gray < 128
    if flip_y:
        occ = occ[::-1]
    return OccupancyMap(occ, params={"source": path.name})


def save_map_image(scene: OccupancyMap, path: str | Path) -> None:
    """Write the map as a PNG (free = white, obstacle = black), atomically."""
    from PIL import Image

    from pfdata.cliutil import atomic_path

    img = Image.fromarray(np.where(scene.occupancy.astype(bool), 0, 255).astype(np.uint8))
    with atomic_path(path) as tmp:
        img.save(tmp, format="PNG")
