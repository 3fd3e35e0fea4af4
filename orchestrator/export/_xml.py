"""Shared XML helpers of the writers: number formatting and serialisation."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from importlib import metadata

__all__ = ["GENERATION_TOOL", "number", "xml_bytes"]


def _version() -> str:
    try:
        return metadata.version("niswarm")
    except metadata.PackageNotFoundError:
        return "unknown"


GENERATION_TOOL = f"niswarm {_version()} (niswarm export)"


def number(value: float) -> str:
    """Shortest text that reads back as the same double."""
    return repr(float(value))


def xml_bytes(root: ET.Element) -> bytes:
    """UTF-8 XML with a declaration, indented."""
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"
