"""Internals: the unit-string parser of the model description writer."""

from niswarm.fmus._units import base_unit_exponents


def test_unit_parser() -> None:
    assert base_unit_exponents("m/s2") == {"m": 1, "s": -2}
    assert base_unit_exponents("kg.m2") == {"kg": 1, "m": 2}
    assert base_unit_exponents("N.m") == {"kg": 1, "m": 2, "s": -2}
    assert base_unit_exponents("1/s") == {"s": -1}
    assert base_unit_exponents("1") == {}
    assert base_unit_exponents("furlong") is None
