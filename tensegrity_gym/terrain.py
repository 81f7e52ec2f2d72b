"""Ground models: flat plane, inclined plane, rough heightfield.

Each terrain writes its own MJCF and answers ``height_at(x, y)`` (m) so that tasks can measure
the centre-of-mass height above the ground directly below it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

TERRAINS = ("flat", "incline", "rough")


@dataclass(frozen=True)
class Terrain:
    """A ground surface.

    Args:
        kind: ``"flat"``, ``"incline"`` (plane rising along +x by ``incline_deg``) or ``"rough"``
            (seeded random heightfield, heights in [0, ``rough_height``] m).
        incline_deg: slope of the incline in degrees, in [0, 45).
        rough_height: peak-to-valley height of the rough terrain (m), in (0, 0.2].
        rough_seed: seed of the heightfield.
        size: half extent of the terrain (m).
    """

    kind: str = "flat"
    incline_deg: float = 5.0
    rough_height: float = 0.03
    rough_seed: int = 0
    size: float = 20.0
    resolution: float = 0.05  # m between heightfield samples

    def __post_init__(self) -> None:
        if self.kind not in TERRAINS:
            raise ValueError(f"terrain must be one of {TERRAINS}, got {self.kind!r}")
        if not 0 <= self.incline_deg < 45:
            raise ValueError(f"incline_deg must be in [0, 45), got {self.incline_deg}")
        if not 0 < self.rough_height <= 0.2:
            raise ValueError(f"rough_height must be in (0, 0.2] m, got {self.rough_height}")

    @property
    def _n(self) -> int:
        return int(round(2 * self._hfield_half / self.resolution)) + 1

    @property
    def _hfield_half(self) -> float:
        return min(self.size, 10.0)

    def heights(self) -> np.ndarray:
        """Heightfield samples (n, n) in [0, 1], rows along y, smooth at ~0.3 m wavelength."""
        rng = np.random.default_rng(self.rough_seed)
        noise = rng.standard_normal((self._n, self._n))
        f = np.fft.fftfreq(self._n, d=self.resolution)
        kx, ky = np.meshgrid(f, f)
        smooth = np.fft.ifft2(np.fft.fft2(noise) * np.exp(-((kx**2 + ky**2) * (0.15**2)) * 2 * math.pi**2)).real
        smooth -= smooth.min()
        return smooth / smooth.max()

    def height_at(self, x: float, y: float) -> float:
        """Ground height (m) at world position (x, y)."""
        if self.kind == "flat":
            return 0.0
        if self.kind == "incline":
            return x * math.tan(math.radians(self.incline_deg))
        h = self._cached_heights
        half, n = self._hfield_half, self._n
        u = np.clip((x + half) / (2 * half) * (n - 1), 0, n - 1 - 1e-9)
        v = np.clip((y + half) / (2 * half) * (n - 1), 0, n - 1 - 1e-9)
        i, j = int(v), int(u)
        fu, fv = u - j, v - i
        z = (h[i, j] * (1 - fu) + h[i, j + 1] * fu) * (1 - fv) + (h[i + 1, j] * (1 - fu) + h[i + 1, j + 1] * fu) * fv
        return float(z) * self.rough_height

    @property
    def _cached_heights(self) -> np.ndarray:
        cache = self.__dict__.get("_heights_cache")
        if cache is None:
            cache = self.heights()
            object.__setattr__(self, "_heights_cache", cache)
        return cache

    def asset_xml(self) -> str:
        if self.kind != "rough":
            return ""
        half = self._hfield_half
        # MJCF lists elevation rows from +y down to -y (image order); our rows run from -y.
        data = " ".join(f"{v:.4f}" for v in self._cached_heights[::-1].ravel())
        return (
            f'<hfield name="terrain" nrow="{self._n}" ncol="{self._n}" '
            f'size="{half} {half} {self.rough_height} 0.1" elevation="{data}"/>'
        )

    def geom_xml(self, friction: float, solref: str, rolling_friction: float = 0.0) -> str:
        condim = 6 if rolling_friction > 0 else 3
        common = (
            f'name="floor" material="grid" friction="{friction} 0.005 {rolling_friction or 0.0001}" '
            f'solref="{solref}" condim="{condim}"'
        )
        if self.kind == "flat":
            return f'<geom {common} type="plane" size="{self.size} {self.size} 0.1"/>'
        if self.kind == "incline":
            return (
                f'<geom {common} type="plane" size="{self.size} {self.size} 0.1" '
                f'euler="0 {-self.incline_deg} 0"/>'
            )
        return f'<geom {common} type="hfield" hfield="terrain"/>'
