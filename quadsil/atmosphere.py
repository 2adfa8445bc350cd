"""ISA troposphere: the one barometric formula the plant (to make pressure) and the
autopilot (to read altitude back) share."""

from __future__ import annotations

P0_HPA = 1013.25  # sea-level standard pressure
T0_K = 288.15  # sea-level standard temperature
LAPSE_K_PER_M = 0.0065
_EXP = 5.255876  # g M / (R L)


def pressure_hpa_from_alt_m(alt_m: float) -> float:
    """Static pressure (hPa) at an altitude AMSL (m), ISA troposphere."""
    return P0_HPA * (1.0 - LAPSE_K_PER_M * alt_m / T0_K) ** _EXP


def alt_m_from_pressure_hpa(p_hpa: float) -> float:
    """Altitude AMSL (m) from static pressure (hPa), inverse of the above."""
    return T0_K / LAPSE_K_PER_M * (1.0 - (p_hpa / P0_HPA) ** (1.0 / _EXP))


def temperature_c_from_alt_m(alt_m: float) -> float:
    """ISA air temperature (deg C) at an altitude AMSL (m)."""
    return T0_K - LAPSE_K_PER_M * alt_m - 273.15
