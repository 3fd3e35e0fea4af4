"""Shared look: one colour per group (Okabe–Ito, colour-blind safe), target and centre colours."""

from __future__ import annotations

__all__ = ["group_rgb", "group_hex", "TARGET_RGB", "BACKGROUND_RGB"]

_PALETTE: tuple[tuple[int, int, int], ...] = (
    (0, 114, 178),  # blue
    (213, 94, 0),  # vermillion
    (0, 158, 115),  # bluish green
    (204, 121, 167),  # reddish purple
    (86, 180, 233),  # sky blue
    (230, 159, 0),  # orange
    (120, 94, 240),  # violet
    (100, 100, 100),  # grey
)

TARGET_RGB: tuple[int, int, int] = (240, 200, 20)  # gold stars
BACKGROUND_RGB: tuple[int, int, int] = (245, 246, 248)


def group_rgb(g: int) -> tuple[int, int, int]:
    """RGB 0..255 of group ``g`` (cycles after 8 groups)."""
    return _PALETTE[g % len(_PALETTE)]


def group_hex(g: int) -> str:
    """'#rrggbb' of group ``g``."""
    r, gg, b = group_rgb(g)
    return f"#{r:02x}{gg:02x}{b:02x}"
