"""The communication model as Taichi functions (MODEL §5); twins in `tirelay/reference.py`."""

from tirelay.kernels.rng import draw_bits, exp1, normal
from tirelay.kernels.runtime import ti

LN10 = 2.302585092994046


@ti.func
def log10(x) -> ti.f64:
    return ti.log(x) / LN10


@ti.func
def fspl_db(d_m, f_ghz) -> ti.f64:
    """Free-space path loss for distance d_m metres at f_ghz GHz."""
    return 20.0 * log10(d_m / 1000.0) + 20.0 * log10(f_ghz) + 92.45


@ti.func
def shadowing_db(key, stream_a, stream_b, item, sigma_db) -> ti.f64:
    """Log-normal shadowing X ~ N(0, sigma^2) dB."""
    return sigma_db * normal(draw_bits(key, stream_a, item), draw_bits(key, stream_b, item))


@ti.func
def rayleigh_db(key, stream, item) -> ti.f64:
    """Rayleigh fading loss -10 log10 g, g ~ Exp(1) (E[r^2] = 1)."""
    return -10.0 * log10(exp1(draw_bits(key, stream, item)))


@ti.func
def link_prob(rssi_dbm, rssi_th_dbm, rssi_scale_db) -> ti.f64:
    return 1.0 / (1.0 + ti.exp(-(rssi_dbm - rssi_th_dbm) / rssi_scale_db))
