"""A small Pillow canvas in world coordinates, for the 2-D environments' ``rgb_array`` frames."""

from __future__ import annotations

from typing import Iterable, Sequence

import numpy as np
from PIL import Image, ImageDraw

Color = tuple[int, int, int]


class Canvas:
    """A square image showing the world box ``[-extent, extent]^2`` (or ``xlim`` x ``ylim``)."""

    def __init__(
        self,
        extent: float = 1.0,
        size: int = 320,
        xlim: Sequence[float] | None = None,
        ylim: Sequence[float] | None = None,
        background: Color = (250, 250, 250),
    ) -> None:
        self.xlim = tuple(xlim) if xlim is not None else (-extent, extent)
        self.ylim = tuple(ylim) if ylim is not None else (-extent, extent)
        width = self.xlim[1] - self.xlim[0]
        height = self.ylim[1] - self.ylim[0]
        self.scale = size / max(width, height)
        self.image = Image.new("RGB", (round(width * self.scale), round(height * self.scale)), background)
        self.draw = ImageDraw.Draw(self.image)

    def px(self, point: Sequence[float]) -> tuple[float, float]:
        """World (x, y) to pixel (column, row); y grows upwards in the world."""
        return ((point[0] - self.xlim[0]) * self.scale, (self.ylim[1] - point[1]) * self.scale)

    def circle(self, center: Sequence[float], radius: float, outline: Color, width: int = 2) -> None:
        cx, cy = self.px(center)
        r = radius * self.scale
        self.draw.ellipse((cx - r, cy - r, cx + r, cy + r), outline=outline, width=width)

    def dot(self, center: Sequence[float], radius: float, fill: Color) -> None:
        cx, cy = self.px(center)
        r = radius * self.scale
        self.draw.ellipse((cx - r, cy - r, cx + r, cy + r), fill=fill)

    def rect(self, lo: Sequence[float], hi: Sequence[float], fill: Color, outline: Color | None = None) -> None:
        (x0, y1), (x1, y0) = self.px(lo), self.px(hi)
        self.draw.rectangle((x0, y0, x1, y1), fill=fill, outline=outline)

    def line(self, a: Sequence[float], b: Sequence[float], color: Color, width: int = 2) -> None:
        self.draw.line((*self.px(a), *self.px(b)), fill=color, width=width)

    def path(self, points: Iterable[Sequence[float]], start: Sequence[float], color: Color, width: int = 2) -> None:
        pts = [self.px(start)] + [self.px(p) for p in points]
        if len(pts) > 1:
            self.draw.line(pts, fill=color, width=width)

    def text(self, message: str, color: Color = (30, 30, 30)) -> None:
        self.draw.text((6, 4), message, fill=color)

    def array(self) -> np.ndarray:
        return np.asarray(self.image, dtype=np.uint8).copy()
