"""sRGB encoding: the display images are sRGB, lighting is computed in linear RGB."""
import numpy as np
import taichi as ti


@ti.func
def linear_to_srgb(c):
    """Linear RGB (clamped to [0, 1]) to sRGB."""
    out = ti.Vector([0.0, 0.0, 0.0])
    for k in ti.static(range(3)):
        x = ti.min(ti.max(c[k], 0.0), 1.0)
        out[k] = ti.select(x <= 0.0031308, 12.92 * x, 1.055 * ti.pow(x, 1.0 / 2.4) - 0.055)
    return out


@ti.func
def srgb_to_linear(c):
    """sRGB (clamped to [0, 1]) to linear RGB."""
    out = ti.Vector([0.0, 0.0, 0.0])
    for k in ti.static(range(3)):
        x = ti.min(ti.max(c[k], 0.0), 1.0)
        out[k] = ti.select(x <= 0.04045, x / 12.92, ti.pow((x + 0.055) / 1.055, 2.4))
    return out


def srgb_to_linear_host(c) -> np.ndarray:
    """srgb_to_linear on the host (colours given in display space), float32."""
    c = np.clip(np.asarray(c, dtype=np.float64), 0.0, 1.0)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4).astype(np.float32)
