"""Pixel samplers: which Mitsuba sampler a render call uses at a given sample count.

``render.sampler`` (:class:`scenes.schema.RenderSpec`) names a Mitsuba sampler
or ``auto``. Mitsuba's stratified samplers silently round ``sample_count``
(Mitsuba 3.9, checked by ``tests/scenes/test_samplers.py`` against the
plugins themselves):

* ``stratified``: up to a square, k^2 (1, 4, 9, 16, 25, ...);
* ``multijitter``: up to a x b with b = floor(sqrt(n)) (1, 2, 3, 4, 6, 8, 9,
  12, 15, 16, 20, ...: every n that floor(sqrt(n)) divides is kept);
* ``ldsampler``: up to a power of 4, at least 4 (4, 16, 64, ...);
* ``orthogonal``: up to the square of a prime (4, 9, 25, 49, ...).

A rounded count would render other samples than the caller weights it by, so
the renderer asks :func:`sampler_for` on *every* render call (a full frame,
each pass of a pass-split render, the stripe region's pixel list) and falls
back to ``independent`` where the count is not one the sampler keeps. Every
sampler gives an unbiased estimate of the pixel's mean radiance, so a mix of
calls stays unbiased; each call is seeded, so the bytes depend only on the
scene and the seed.
"""
from __future__ import annotations

import math

SAMPLERS = ("auto", "independent", "multijitter", "stratified", "ldsampler", "orthogonal")
"""Values of ``render.sampler``."""

AUTO_SAMPLER = "multijitter"
"""What ``auto`` resolves to wherever the count allows (see :class:`scenes.schema.RenderSpec`)."""

COUNT_RULE = {
    "independent": "any spp >= 1",
    "stratified": "spp a square (1, 4, 9, 16, 25, ...)",
    "multijitter": "spp = a x b with b = floor(sqrt(spp)) (1, 2, 3, 4, 6, 8, 9, 12, 15, 16, 20, ...)",
    "ldsampler": "spp a power of 4 (4, 16, 64, 256, ...)",
    "orthogonal": "spp the square of a prime (4, 9, 25, 49, 121, ...)",
}


def _is_prime(p: int) -> bool:
    return p >= 2 and all(p % q for q in range(2, math.isqrt(p) + 1))


def sampler_keeps(kind: str, n: int) -> bool:
    """True when Mitsuba's sampler ``kind`` renders exactly ``n`` samples per pixel (no rounding)."""
    n = int(n)
    if n < 1:
        return False
    if kind == "independent":
        return True
    r = math.isqrt(n)
    if kind == "stratified":
        return r * r == n
    if kind == "multijitter":
        return n % r == 0
    if kind == "ldsampler":
        return n >= 4 and r * r == n and (r & (r - 1)) == 0
    if kind == "orthogonal":
        return r * r == n and _is_prime(r)
    raise ValueError(f"unknown sampler {kind!r}; expected one of {', '.join(SAMPLERS)}")


def sampler_for(requested: str, n: int) -> str:
    """The Mitsuba sampler a render call of ``n`` spp uses when ``render.sampler`` is ``requested``:
    the named sampler (``auto``: :data:`AUTO_SAMPLER`) if it keeps ``n``, else ``independent``."""
    kind = AUTO_SAMPLER if requested == "auto" else requested
    return kind if sampler_keeps(kind, n) else "independent"


def split_passes(requested: str, spp: int, max_per_pass: int) -> list[tuple[int, str]]:
    """Split a render of ``spp`` samples per pixel into passes of at most ``max_per_pass`` spp.

    Returns ``[(spp of the pass, Mitsuba sampler), ...]`` summing to ``spp``. One
    pass when it fits. Otherwise, where the requested sampler (``auto``:
    :data:`AUTO_SAMPLER`) keeps ``spp`` itself, the fewest equal passes it also
    keeps (a power-of-4 spp splits into powers of 4); else independent passes,
    as equal as possible.
    """
    spp, max_per_pass = int(spp), max(1, int(max_per_pass))
    if spp < 1:
        raise ValueError(f"split_passes: spp must be >= 1, got {spp}")
    if spp <= max_per_pass:
        return [(spp, sampler_for(requested, spp))]
    n_min = -(-spp // max_per_pass)
    kind = sampler_for(requested, spp)
    if kind != "independent":
        for n in range(n_min, spp + 1):
            if spp % n == 0 and sampler_keeps(kind, spp // n):
                return [(spp // n, kind)] * n
    base, extra = divmod(spp, n_min)
    return [(base + 1, "independent")] * extra + [(base, "independent")] * (n_min - extra)
