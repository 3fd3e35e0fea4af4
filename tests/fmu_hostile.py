"""Hostile FMUs for the tests, written byte by byte.

``raw_zip`` writes a zip archive by hand (local headers, central directory, end record),
so a test can give an entry any name, mode, declared size or pre-compressed data: zip
bombs of many entries cost one deflate call, symbolic links and lying headers are one
argument away.  ``model_description`` is a small valid FMI 2.0 Co-Simulation description
with one variable of each type niswarm prints.
"""

from __future__ import annotations

import stat
import struct
import zlib
from dataclasses import dataclass

__all__ = ["Entry", "deflated", "model_description", "raw_zip", "stored"]

_DOS_TIME, _DOS_DATE = 0, (1 << 5) | 1  # 1980-01-01 00:00
_STORED, _DEFLATED = 0, 8


@dataclass(frozen=True)
class Entry:
    """One archive entry: ``data`` as stored in the archive (already compressed if
    ``method`` is deflate), with the CRC and uncompressed size it claims."""

    name: bytes
    data: bytes
    method: int
    crc: int
    size: int
    mode: int = stat.S_IFREG | 0o644


def stored(name: str | bytes, content: bytes, *, mode: int = stat.S_IFREG | 0o644) -> Entry:
    raw = name.encode() if isinstance(name, str) else name
    return Entry(raw, content, _STORED, zlib.crc32(content), len(content), mode)


def deflated(name: str | bytes, content: bytes, *, level: int = 9) -> Entry:
    raw = name.encode() if isinstance(name, str) else name
    comp = zlib.compressobj(level, zlib.DEFLATED, -15)
    data = comp.compress(content) + comp.flush()
    return Entry(raw, data, _DEFLATED, zlib.crc32(content), len(content))


def raw_zip(entries: list[Entry]) -> bytes:
    """The bytes of a zip archive holding ``entries`` in order (no zip64: < 4 GiB)."""
    out, central = bytearray(), bytearray()
    for e in entries:
        offset = len(out)
        out += struct.pack("<IHHHHHIIIHH", 0x04034B50, 20, 0, e.method, _DOS_TIME, _DOS_DATE,
                           e.crc, len(e.data), e.size, len(e.name), 0) + e.name + e.data
        central += struct.pack("<IHHHHHHIIIHHHHHII", 0x02014B50, (3 << 8) | 20, 20, 0,
                               e.method, _DOS_TIME, _DOS_DATE, e.crc, len(e.data), e.size,
                               len(e.name), 0, 0, 0, 0, e.mode << 16, offset) + e.name
    end = struct.pack("<IHHHHIIH", 0x06054B50, 0, 0, len(entries), len(entries), len(central),
                      len(out), 0)
    return bytes(out + central + end)


def model_description(*, identifier: str = "hostile", version: str = "2.0",
                      extra_variables: str = "", padding: str = "") -> str:
    """A valid FMI 2.0 CS model description (Real input and output, Boolean, String and
    Integer parameters); ``padding`` goes into a comment (to make it large)."""
    comment = f"<!-- {padding} -->" if padding else ""
    return (f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="{version}" modelName="hostile"
    guid="{{00000000-0000-0000-0000-000000000001}}" description="a hostile FMU">{comment}
  <CoSimulation modelIdentifier="{identifier}"/>
  <ModelVariables>
    <ScalarVariable name="u" valueReference="0" causality="input" variability="continuous"><Real """
f"""start="0.5"/></ScalarVariable>
    <ScalarVariable name="y" valueReference="1" causality="output" variability="continuous"><Real/></ScalarVariable>
    <ScalarVariable name="flag" valueReference="2" causality="parameter" variability="fixed"><Boolean """
f"""start="false"/></ScalarVariable>
    <ScalarVariable name="label" valueReference="3" causality="parameter" variability="fixed"><String start="hi """
f"""there"/></ScalarVariable>
    <ScalarVariable name="count" valueReference="4" causality="parameter" variability="fixed"><Integer """
f"""start="3"/></ScalarVariable>{extra_variables}
  </ModelVariables>
  <ModelStructure><Outputs><Unknown index="2" dependencies="1"/></Outputs></ModelStructure>
</fmiModelDescription>
""")
