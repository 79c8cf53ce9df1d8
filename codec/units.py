"""Length units. A clip stores numbers as its source wrote them and knows what one unit is."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import InvalidParameterError

__all__ = ["Unit", "UNITS", "parse_unit", "guess_unit", "HUMAN_HEIGHT_M"]


@dataclass(frozen=True)
class Unit:
    """A length unit: its name and its size in metres."""

    name: str
    metres: float

    @property
    def mm(self) -> float:
        """Millimetres per unit: errors are reported in mm everywhere."""
        return self.metres * 1000.0


# Acclaim ASF lengths (CMU, HDM05) are inches divided by the file's `length` value, 0.45 in
# practice; the CMU BVH conversions (cgspeed) kept those numbers, so it is a unit of its own.
UNITS = {
    "m": Unit("m", 1.0),
    "cm": Unit("cm", 0.01),
    "mm": Unit("mm", 0.001),
    "inch": Unit("inch", 0.0254),
    "acclaim": Unit("acclaim", 0.0254 / 0.45),
}

# A person stands 1.2 to 2.2 m tall; unit guessing puts the skeleton in this range.
HUMAN_HEIGHT_M = (1.2, 2.2)


def parse_unit(name: str) -> Unit:
    """The unit called ``name`` (one of ``UNITS``)."""
    try:
        return UNITS[str(name).strip().lower()]
    except KeyError:
        raise InvalidParameterError(f"Unknown length unit {name!r}; use one of: {', '.join(UNITS)}") from None


def guess_unit(height: float) -> Unit:
    """The unit that makes a skeleton of ``height`` (in file units) a person-sized one.

    Among the known units, those that put the height in 1.2-2.2 m; of those (or of all, when
    none does) the one nearest 1.7 m on a log scale.
    """
    if not np.isfinite(height) or height <= 0:
        return UNITS["m"]
    lo, hi = HUMAN_HEIGHT_M
    candidates = [u for u in UNITS.values() if lo <= height * u.metres <= hi] or list(UNITS.values())
    return min(candidates, key=lambda u: abs(np.log(height * u.metres / 1.7)))
