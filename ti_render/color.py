"""sRGB encoding: the display images are sRGB, lighting is computed in linear RGB.

The renderers encode and decode through SrgbCodec's tables rather than evaluating x^(1/2.4)
and x^2.4 per channel: on the CPU backend each pow is a library call, and the per-pixel
encode was most of the image resolve's time.
"""
import numpy as np
import taichi as ti

from ti_sim.fields import write_fields

SRGB_TABLE_SIZE = 4096
"""Intervals of each table: linear interpolation in them stays within 3e-7 of the formulas
(the encode table is indexed by sqrt(x), which spreads its entries where the curve bends)."""


def linear_to_srgb_host(c) -> np.ndarray:
    """The sRGB transfer function of linear values in [0, 1] (clamped), float64."""
    x = np.clip(np.asarray(c, dtype=np.float64), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1.0 / 2.4) - 0.055)


def srgb_to_linear_host(c) -> np.ndarray:
    """Its inverse on sRGB values in [0, 1] (colours given in display space), float32."""
    c = np.clip(np.asarray(c, dtype=np.float64), 0.0, 1.0)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4).astype(np.float32)


@ti.data_oriented
class SrgbCodec:
    """`encode(c)`: linear RGB (clamped to [0, 1]) to sRGB; `decode(c)`: back; by table."""

    def __init__(self):
        n = SRGB_TABLE_SIZE
        self.encode_table = ti.field(ti.f32, n + 2)   # at sqrt(x) = k / n
        self.decode_table = ti.field(ti.f32, n + 2)   # at c = k / n
        grid = np.minimum(np.arange(n + 2) / n, 1.0)
        write_fields(self, {"encode_table": linear_to_srgb_host(grid * grid).astype(np.float32),
                            "decode_table": srgb_to_linear_host(grid)})

    @ti.func
    def _lookup(self, table: ti.template(), u):
        """table at u * SRGB_TABLE_SIZE, u in [0, 1], interpolated linearly."""
        s = u * ti.static(float(SRGB_TABLE_SIZE))
        k = ti.min(ti.cast(s, ti.i32), ti.static(SRGB_TABLE_SIZE - 1))
        return table[k] + (table[k + 1] - table[k]) * (s - k)

    @ti.func
    def encode(self, c):
        out = ti.Vector([0.0, 0.0, 0.0])
        for k in ti.static(range(3)):
            out[k] = self._lookup(self.encode_table, ti.sqrt(ti.min(ti.max(c[k], 0.0), 1.0)))
        return out

    @ti.func
    def decode(self, c):
        out = ti.Vector([0.0, 0.0, 0.0])
        for k in ti.static(range(3)):
            out[k] = self._lookup(self.decode_table, ti.min(ti.max(c[k], 0.0), 1.0))
        return out
