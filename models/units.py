"""Quantities with units in scenario files.

A field's name says its unit (``power_w``, ``x_m``, ``yaw_deg``). Its value is either a
plain number in that unit, or a string ``"<number> <unit>"`` in any unit of the same
dimension (``"30 cm"``, ``"1.5 kW"``, ``"90 deg"``), which is converted. A unit of the
wrong dimension (``power_w: "5 Wh"``) is an error that names the dimension expected.
"""

from __future__ import annotations

import math
import re

from models.errors import ModelsError

# dimension -> {unit symbol: factor to the SI-ish base unit used in field names}
_UNITS: dict[str, dict[str, float]] = {
    "length": {"m": 1.0, "cm": 0.01, "mm": 0.001, "km": 1000.0},
    "angle": {"deg": 1.0, "rad": 180.0 / math.pi},  # base: degrees (fields are *_deg)
    "power": {"W": 1.0, "mW": 1e-3, "kW": 1e3},
    "energy_wh": {"Wh": 1.0, "mWh": 1e-3, "kWh": 1e3, "J": 1.0 / 3600.0, "kJ": 1.0 / 3.6},
    "time": {"s": 1.0, "ms": 1e-3, "min": 60.0, "h": 3600.0},
    "speed": {"m/s": 1.0, "cm/s": 0.01, "mm/s": 0.001},
    "fraction": {"%": 0.01},
    "price_per_kwh": {"/kWh": 1.0},
    "hour": {"h": 1.0},
}

# field-name suffix -> (dimension, unit name for messages)
SUFFIX_DIMENSION: dict[str, tuple[str, str]] = {
    "_m": ("length", "m"),
    "_deg": ("angle", "deg"),
    "_w": ("power", "W"),
    "_wh": ("energy_wh", "Wh"),
    "_s": ("time", "s"),
    "_mps": ("speed", "m/s"),
    "_frac": ("fraction", "fraction 0..1"),
    "_h": ("hour", "h"),
}

_QUANTITY = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*([^\s\d].*?)?\s*$")


class UnitError(ModelsError, ValueError):
    """A value could not be read as a quantity of the expected dimension."""


def _dimension_of(unit: str) -> str | None:
    for dimension, table in _UNITS.items():
        if unit in table:
            return dimension
    return None


def parse_quantity(value: object, dimension: str, unit_name: str) -> float:
    """Read ``value`` as a quantity of ``dimension``; return it in the field's unit.

    Raises ``UnitError`` with a message fit to show a user.
    """
    if isinstance(value, bool):
        raise UnitError(f"expected a number in {unit_name}, got a boolean")
    if isinstance(value, (int, float)):
        number = float(value)
    elif isinstance(value, str):
        match = _QUANTITY.match(value)
        if not match:
            raise UnitError(f"expected a number in {unit_name} or '<number> <unit>', got {value!r}")
        number = float(match.group(1))
        unit = match.group(2)
        if unit is not None:
            table = _UNITS[dimension]
            if unit not in table:
                other = _dimension_of(unit)
                if other is not None:
                    raise UnitError(
                        f"{value!r} has unit {unit!r} ({other.replace('_wh', '')}),"
                        f" expected {dimension.replace('_wh', '')} in {unit_name}"
                    )
                known = ", ".join(table)
                raise UnitError(f"unknown unit {unit!r} in {value!r}; use one of: {known}")
            number *= table[unit]
    else:
        raise UnitError(f"expected a number in {unit_name}, got {type(value).__name__} {value!r}")
    if not math.isfinite(number):
        raise UnitError(f"expected a finite number in {unit_name}, got {value!r}")
    return number
