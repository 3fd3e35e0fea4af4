"""A recording streamed to disk as a run goes: one raw float64 file per array, rows appended.

The recorder of a run with a run directory appends its rows here in chunks (into the
staging folder), so a run of any duration holds only a chunk in memory.  At the end the
files become ``results.npz`` (:func:`write_npz_spooled`, the same arrays as
:func:`~niswarm.orchestrator.results.write_npz` writes from memory), ``results.csv``
(:func:`write_csv_spooled`) and the metrics (``_chunked_metrics``), each read in chunks;
:func:`mapped_recording` gives the finished ``results.npz`` as a :class:`Recording` whose
arrays are mapped from the file (nothing is read until it is used).
"""

from __future__ import annotations

import io
import mmap
import shutil
import struct
import zipfile
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ._atomic import atomic_writer
from ._recording import Recording
from ._writer import write_csv_chunks

__all__ = ["ROW_FIELDS", "RecordingSpool", "SpooledRecording", "mapped_recording",
           "write_csv_spooled", "write_npz_spooled"]

# results.npz's float arrays after the names, in the order write_npz writes them
ROW_FIELDS = ("t", "y", "e", "xi", "u", "r", "h", "c", "q", "thrust")
_COPY = 8 << 20  # bytes copied at once into results.npz


class RecordingSpool:
    """Rows appended to ``folder/<name>.f8`` (C order), one file per array.

    Args:
        folder: created; its files are the spool.
        shapes: the shape of one row of each array (``()`` for ``t``).
    """

    def __init__(self, folder: Path, shapes: Mapping[str, tuple[int, ...]]) -> None:
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.shapes = dict(shapes)
        self.n = 0
        self._files = {name: open(self.path(name), "wb") for name in self.shapes}  # noqa: SIM115

    def path(self, name: str) -> Path:
        return self.folder / f"{name}.f8"

    def row_bytes(self, name: str) -> int:
        return 8 * int(np.prod(self.shapes[name], dtype=np.int64))

    def append(self, rows: Mapping[str, NDArray[np.float64]]) -> None:
        """Append the same number of rows to every array (``rows[name]``: (k, *shape)).

        ``n`` grows only once every file has them: an append cut short (Ctrl-C) is
        overwritten by the next one, and the files are cut back to ``n`` rows on close.
        """
        count = {len(rows[name]) for name in self.shapes}
        if len(count) != 1:
            raise ValueError(f"every array needs the same number of rows (got {sorted(count)})")
        for name, handle in self._files.items():
            handle.seek(self.n * self.row_bytes(name))
            handle.write(memoryview(np.ascontiguousarray(rows[name], dtype=np.float64)).cast("B"))
        self.n += count.pop()

    def close(self) -> None:
        for name, handle in self._files.items():
            if not handle.closed:
                handle.truncate(self.n * self.row_bytes(name))
                handle.close()

    def read(self, name: str, start: int, stop: int) -> NDArray[np.float64]:
        """Rows ``start:stop`` of one array, read from its file (not mapped)."""
        shape = self.shapes[name]
        size = int(np.prod(shape, dtype=np.int64))
        stop = min(stop, self.n)
        data = np.fromfile(self.path(name), dtype=np.float64, count=(stop - start) * size,
                           offset=8 * size * start)
        return data.reshape((stop - start, *shape))

    def mapped(self, name: str) -> NDArray[np.float64]:
        """The whole array, read-only, mapped from its file."""
        shape = (self.n, *self.shapes[name])
        if not self.n or not self.path(name).stat().st_size:
            return _frozen(np.zeros(shape))
        with open(self.path(name), "rb") as handle:
            mm = mmap.mmap(handle.fileno(), 0, access=mmap.ACCESS_READ)
        return np.frombuffer(mm, dtype=np.float64).reshape(shape)

    def discard(self) -> None:
        self.close()
        shutil.rmtree(self.folder, ignore_errors=True)


def _frozen(array: NDArray) -> NDArray:
    array.setflags(write=False)
    return array


@dataclass(frozen=True, slots=True, eq=False)
class SpooledRecording:
    """A finished spool and what a :class:`Recording` holds besides its rows."""

    spool: RecordingSpool
    title: str
    agents: tuple[str, ...]
    groups: NDArray[np.int64]
    group_names: tuple[str, ...]
    targets: tuple[str, ...]
    failed_at: NDArray[np.float64] | None = None
    fields: tuple[str, ...] = field(default=ROW_FIELDS)

    @property
    def n(self) -> int:
        return self.spool.n

    def chunk(self, start: int, stop: int, names: Sequence[str] | None = None) -> Recording:
        """Rows ``start:stop`` as a :class:`Recording` (arrays not in ``names`` are empty)."""
        wanted = set(self.fields if names is None else names) & set(self.fields)
        m, tau = len(self.agents), len(self.targets)
        empty = {"t": (0,), "r": (0, tau, 3)}

        def get(name: str) -> NDArray[np.float64]:
            if name in wanted:
                return self.spool.read(name, start, stop)
            return np.zeros(empty.get(name, (0, m, 3)))

        return Recording(
            source=None, title=self.title, t=get("t"), agents=self.agents, groups=self.groups,
            group_names=self.group_names, targets=self.targets,
            y=get("y"), e=get("e"), xi=get("xi"), u=get("u"), r=get("r"), h=get("h"), c=get("c"),
            q=get("q") if "q" in self.fields else None,
            thrust=get("thrust") if "thrust" in self.fields else None, failed_at=self.failed_at)

    def chunks(self, size: int, names: Sequence[str] | None = None) -> Iterator[tuple[int, Recording]]:
        for start in range(0, self.n, size):
            yield start, self.chunk(start, start + size, names)

    def mapped(self) -> Recording:
        """The whole recording with its arrays mapped from the spool files."""
        arrays = {name: self.spool.mapped(name) for name in self.fields}
        return Recording(
            source=None, title=self.title, agents=self.agents, groups=self.groups,
            group_names=self.group_names, targets=self.targets, failed_at=self.failed_at,
            **{k: arrays.get(k) for k in ("t", "y", "e", "xi", "u", "r", "h", "c")},
            q=arrays.get("q"), thrust=arrays.get("thrust"))


def _names(spooled: SpooledRecording) -> dict[str, NDArray]:
    return {"agents": np.array(spooled.agents, dtype=str),
            "groups": np.asarray(spooled.groups, dtype=np.int64),
            "group_names": np.array(spooled.group_names, dtype=str),
            "targets": np.array(spooled.targets, dtype=str)}


def write_npz_spooled(path: Path, spooled: SpooledRecording) -> None:
    """``results.npz`` from a spool: the arrays (and order) :func:`write_npz` writes, each
    copied from its file into the archive in pieces (a ``np.savez`` archive: stored, zip64)."""
    spool = spooled.spool
    spool.close()
    small = _names(spooled)
    order = ["t", *small, *(f for f in ROW_FIELDS[1:] if f in spooled.fields)]
    with atomic_writer(path) as handle, zipfile.ZipFile(handle, mode="w", compression=zipfile.ZIP_STORED,
                                                        allowZip64=True) as archive:
        for name in order:
            with archive.open(f"{name}.npy", "w", force_zip64=True) as member:
                if name in small:
                    np.lib.format.write_array(member, small[name], allow_pickle=False)
                    continue
                header = {"descr": np.lib.format.dtype_to_descr(np.dtype(np.float64)),
                          "fortran_order": False, "shape": (spool.n, *spool.shapes[name])}
                np.lib.format.write_array_header_1_0(member, header)
                with open(spool.path(name), "rb") as src:
                    left = spool.n * spool.row_bytes(name)
                    while left:
                        piece = src.read(min(_COPY, left))
                        if not piece:
                            raise OSError(f"{spool.path(name)} ends before its {spool.n} rows")
                        member.write(piece)
                        left -= len(piece)
        if spooled.failed_at is not None:
            with archive.open("failed_at.npy", "w", force_zip64=True) as member:
                np.lib.format.write_array(member, np.asarray(spooled.failed_at), allow_pickle=False)


def write_csv_spooled(path: Path, spooled: SpooledRecording, *, rows: int = 4096) -> None:
    """``results.csv`` from a spool, ``rows`` at a time (the bytes :func:`write_csv` writes)."""
    names = ("t", "y", "e", "xi", "u", "h", "r", "q")
    write_csv_chunks(path, (chunk for _, chunk in spooled.chunks(rows, names)))


def member_layout(stream: Any, info: zipfile.ZipInfo) -> tuple[int, tuple[int, ...], np.dtype, bool]:
    """Where an uncompressed ``.npy`` member of a zip keeps its data: (offset of the first
    byte, shape, dtype, Fortran order), read through ``stream`` (a file or an mmap with
    ``seek``/``read``; the data start after the member's local header: 30 bytes, its name
    and its extra field, then the ``.npy`` header)."""
    stream.seek(info.header_offset + 26)
    name_len, extra_len = struct.unpack("<HH", stream.read(4))
    start = info.header_offset + 30 + name_len + extra_len
    stream.seek(start)
    head = io.BytesIO(stream.read(65536 + 12))
    version = np.lib.format.read_magic(head)
    shape, fortran, dtype = (np.lib.format.read_array_header_1_0(head) if version == (1, 0)
                             else np.lib.format.read_array_header_2_0(head))
    return start + head.tell(), tuple(shape), dtype, bool(fortran)


def _member_array(mm: mmap.mmap, info: zipfile.ZipInfo) -> NDArray:
    """An uncompressed ``.npy`` member of a zip, as an array over the mapping."""
    offset, shape, dtype, fortran = member_layout(mm, info)
    count = int(np.prod(shape, dtype=np.int64))
    array = np.frombuffer(mm, dtype=dtype, count=count, offset=offset)
    return array.reshape(shape, order="F" if fortran else "C")


def mapped_recording(npz: Path, *, source: Path | None, title: str) -> Recording:
    """``results.npz`` as written by :func:`write_npz_spooled` (or ``np.savez``), its float
    arrays mapped from the file, read-only (the values of :func:`write_npz`'s input, not
    validated or normalised as :func:`load_recording` does)."""
    with open(npz, "rb") as handle:
        mm = mmap.mmap(handle.fileno(), 0, access=mmap.ACCESS_READ)
    arrays: dict[str, NDArray] = {}
    with zipfile.ZipFile(npz) as archive:
        for info in archive.infolist():
            if info.compress_type != zipfile.ZIP_STORED or not info.filename.endswith(".npy"):
                raise ValueError(f"{npz}: {info.filename} is not a stored .npy member")
            key = info.filename[:-4]
            if key in ROW_FIELDS:
                arrays[key] = _member_array(mm, info)
            else:
                with archive.open(info) as member:
                    arrays[key] = _frozen(np.lib.format.read_array(member, allow_pickle=False))
    return Recording(
        source=source, title=title, t=arrays["t"],
        agents=tuple(str(a) for a in arrays["agents"]), groups=arrays["groups"],
        group_names=tuple(str(g) for g in arrays["group_names"]),
        targets=tuple(str(t) for t in arrays["targets"]),
        y=arrays["y"], e=arrays["e"], xi=arrays["xi"], u=arrays["u"], r=arrays["r"],
        h=arrays["h"], c=arrays["c"], q=arrays.get("q"), thrust=arrays.get("thrust"),
        failed_at=arrays.get("failed_at"))
