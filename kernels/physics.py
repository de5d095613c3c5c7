"""The communication model as Taichi functions (docs/model.md §5); twins in `tirelay/reference_parts.py`."""

from tirelay.kernels.rng import draw_bits, exp1, normal
from tirelay.kernels.runtime import ti

LN10 = 2.302585092994046
DEG_PER_RAD = 57.29577951308232  # 180 / pi


@ti.func
def log10(x) -> ti.f64:
    return ti.log(x) / LN10


@ti.func
def fspl_rayleigh_db(d2_m2, fspl_const_db, key, stream, item) -> ti.f64:
    """Free-space path loss plus Rayleigh fading loss, in one logarithm.

    The reference's `fspl_db(d) + rayleigh_db(g)` = 20 log10(d/1000) + C - 10 log10(g)
    = 10 log10(d^2 / (1e6 g)) + C, with C = 20 log10(f_GHz) + 92.45 computed once on the
    host, and g ~ Exp(1) the fading power gain. d2_m2 is the squared distance in m^2.
    """
    g = exp1(draw_bits(key, stream, item))
    return 10.0 * log10(d2_m2 / (1.0e6 * g)) + fspl_const_db


@ti.func
def shadowing_db(key, stream, item, sigma_db) -> ti.f64:
    """Log-normal shadowing X ~ N(0, sigma^2) dB."""
    return sigma_db * normal(draw_bits(key, stream, item))


@ti.func
def link_prob(rssi_dbm, rssi_th_dbm, rssi_scale_db) -> ti.f64:
    return 1.0 / (1.0 + ti.exp(-(rssi_dbm - rssi_th_dbm) / rssi_scale_db))


@ti.func
def fspl_db(d2_m2, fspl_const_db) -> ti.f64:
    """Free-space path loss alone (a LoS air-ground link has no Rayleigh fading), from d^2 in m^2."""
    return 10.0 * log10(d2_m2 / 1.0e6) + fspl_const_db


@ti.func
def los_probability(theta_deg, a, b) -> ti.f64:
    """Al-Hourani's P_LoS = 1 / (1 + a exp(-b (theta - a))), theta the elevation in degrees (docs/model.md §13)."""
    return 1.0 / (1.0 + a * ti.exp(-b * (theta_deg - a)))


@ti.func
def received_mw(rssi_dbm) -> ti.f64:
    """Received power in mW of a link with RSSI rssi_dbm (docs/model.md §14)."""
    return 10.0 ** (rssi_dbm / 10.0)


@ti.func
def sinr_db(rssi_dbm, interference_mw, noise_mw) -> ti.f64:
    """10 log10(R / (N_0 + I)), written RSSI - 10 log10(N_0 + I)."""
    return rssi_dbm - 10.0 * log10(noise_mw + interference_mw)


@ti.func
def sinr_factor(sinr, sinr_th_db, sinr_scale_db) -> ti.f64:
    """Logistic SINR factor of a link probability, 0.5 at the threshold SINR."""
    return 1.0 / (1.0 + ti.exp(-(sinr - sinr_th_db) / sinr_scale_db))
