"""SI unit strings ("m/s2", "kg.m2", "N.m") to FMI 2.0 BaseUnit exponents."""

from __future__ import annotations

import re

__all__ = ["base_unit_exponents", "BASE_UNITS"]

BASE_UNITS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")

# Derived SI units as exponents of BASE_UNITS.
_DERIVED: dict[str, dict[str, int]] = {
    "N": {"kg": 1, "m": 1, "s": -2},
    "J": {"kg": 1, "m": 2, "s": -2},
    "W": {"kg": 1, "m": 2, "s": -3},
    "Pa": {"kg": 1, "m": -1, "s": -2},
    "Hz": {"s": -1},
    "V": {"kg": 1, "m": 2, "s": -3, "A": -1},
}
_FACTOR = re.compile(r"([A-Za-z]+)(-?[0-9]+)?\Z")


def _factor(token: str) -> dict[str, int] | None:
    if token == "1":
        return {}
    match = _FACTOR.match(token)
    if match is None:
        return None
    name, power = match.group(1), int(match.group(2) or 1)
    if name in BASE_UNITS:
        return {name: power}
    if name in _DERIVED:
        return {k: v * power for k, v in _DERIVED[name].items()}
    return None


def base_unit_exponents(unit: str) -> dict[str, int] | None:
    """Exponents of the SI base units in ``unit``, or None when it is not understood.

    Grammar: ``num [ "/" den ]`` where ``num`` and ``den`` are factors joined by ``.``
    and a factor is a unit name with an optional integer power (``m2``, ``s-1``) or ``1``.
    ``base_unit_exponents("m/s2") == {"m": 1, "s": -2}``.
    """
    num, _, den = unit.partition("/")
    if "/" in den or not num:
        return None
    total: dict[str, int] = {}
    for part, sign in ((num, 1), (den, -1)):
        if not part:
            continue
        for token in part.split("."):
            exps = _factor(token)
            if exps is None:
                return None
            for k, v in exps.items():
                total[k] = total.get(k, 0) + sign * v
    return {k: total[k] for k in BASE_UNITS if total.get(k, 0) != 0}
