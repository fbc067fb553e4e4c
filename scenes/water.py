"""Named water presets: inherent optical properties at (or near) the laser line.

Each preset gives the absorption coefficient ``a`` and the scattering
coefficient ``b`` in 1/m and the Henyey--Greenstein asymmetry ``g``.

Sources
-------
pure
    Pure water at 450 nm: absorption 0.0092 /m (Pope and Fry 1997, Appl. Opt.
    36(33)), molecular scattering 0.0049 /m (Morel 1974); molecular scattering
    is nearly symmetric, so g = 0.
clear, coastal, turbid
    Petzold's (1972) "clear ocean", "coastal ocean" and "turbid harbor" waters
    as tabulated by Mobley (1994, *Light and Water*, Table 3.10): a = 0.114,
    0.179, 0.366 /m and b = 0.037, 0.219, 1.824 /m. They were measured at
    514-530 nm, not 450 nm; they are used here as the standard clear-to-turbid
    ladder. Petzold's phase functions are strongly forward peaked; an HG
    fit to them gives g ~ 0.92.
very_turbid
    Not a measurement: twice the turbid-harbour coefficients, the regime of the
    turbid-tank experiments of structured-light papers (attenuation length
    ~0.2 m), kept as the far end of the ladder.
"""
from __future__ import annotations

WATER_PRESETS: dict[str, dict[str, float]] = {
    "pure": {"absorption_per_m": 0.0092, "scattering_per_m": 0.0049, "hg_g": 0.0},
    "clear": {"absorption_per_m": 0.114, "scattering_per_m": 0.037, "hg_g": 0.924},
    "coastal": {"absorption_per_m": 0.179, "scattering_per_m": 0.219, "hg_g": 0.924},
    "turbid": {"absorption_per_m": 0.366, "scattering_per_m": 1.824, "hg_g": 0.924},
    "very_turbid": {"absorption_per_m": 0.732, "scattering_per_m": 3.648, "hg_g": 0.924},
}
"""Preset name -> coefficients, ordered from clear to turbid."""
