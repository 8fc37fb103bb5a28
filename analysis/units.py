"""Display units for people: the SI prefix that shows a quantity with sensible digits.

A blowfly's powers read well in mW and a fruit fly's do not (0.014 mW: two significant digits
left after the fixed decimals). `prefixed(values, "W")` picks one prefix for a row or column of
values (so that they stay comparable), `quantity(value, "W")` formats one value with it.
Inside, everything stays SI; these are for text only.
"""

from __future__ import annotations

import math

# the prefixes a reader of this tool meets; nothing above the base unit (no kW, kN at insect size)
PREFIXES = ((1e-9, "n"), (1e-6, "u"), (1e-3, "m"), (1.0, ""))


def prefixed(values, unit: str) -> tuple[str, float]:
    """(unit with its prefix, factor to multiply SI values by) for the largest |value|, so
    that it reads between 1 and 1000 (below 1 n..., the nano prefix; above 1000, no prefix).
    Zero or non-finite values alone: the base unit."""
    vals = [abs(float(v)) for v in (values if hasattr(values, "__iter__") else [values])]
    big = max((v for v in vals if math.isfinite(v)), default=0.0)
    if big == 0.0:
        return unit, 1.0
    for scale, p in PREFIXES:
        if big < 1000 * scale:
            return p + unit, 1.0 / scale
    return unit, 1.0


def quantity(value: float, unit: str, digits: int = 4) -> str:
    """'28.13 uW' for quantity(2.813e-5, 'W'): `digits` significant digits, prefixed."""
    u, k = prefixed([value], unit)
    return f"{value * k:.{digits}g} {u}"
