"""``results.npz`` read by rows: a long run's arrays in chunks, or only chosen rows, never whole.

:func:`load_recording` reads every array whole (float64 copies, validated), which for a
long run is gigabytes.  :class:`RecordingRows` reads a run directory's ``results.npz``
(an uncompressed archive, as :func:`write_npz` and :func:`write_npz_spooled` write it)
with ordinary file reads at the members' offsets: :meth:`RecordingRows.chunks` hands out
consecutive rows a bounded chunk at a time, and :meth:`RecordingRows.take` gathers given
rows into a small :class:`Recording` (what the viewers draw of a long run).  Nothing is
mapped, so what was read is freed once used and the memory stays bounded whatever the
run's length.
"""

from __future__ import annotations

import zipfile
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ._recording import (
    Recording,
    RecordingError,
    _failure_times,
    _load_groups,
    _load_quaternions,
    _str_array,
    _title,
)
from ._spool import ROW_FIELDS, member_layout

__all__ = ["RecordingRows", "CHUNK_BYTES", "open_rows"]

CHUNK_BYTES = 16 << 20  # bytes of the widest array read at once


@dataclass(frozen=True, slots=True)
class _Member:
    """One row array of the archive: where its data start, its shape and dtype."""

    offset: int
    shape: tuple[int, ...]
    dtype: np.dtype


def _row_shapes(m: int, tau: int) -> dict[str, tuple[int, ...]]:
    """The shape of one row of each array of the results contract."""
    agent = {k: (m, 3) for k in ("y", "e", "xi", "u", "h", "c")}
    return {"t": (), **agent, "r": (tau, 3), "q": (m, 4), "thrust": (m, 4)}


class RecordingRows:
    """The rows of ``directory/results.npz``, read from the file when asked for.

    The names, groups and failure times are read and validated at once; the row arrays'
    shapes and dtypes are checked from their headers, their values when read (finite,
    ``t`` strictly increasing in :meth:`times`, nonzero quaternions in :meth:`take`).

    Raises:
        FileNotFoundError: when ``results.npz`` is missing.
        RecordingError: (a ValueError) on a contract breach, or when an array is stored
            compressed (then :func:`load_recording` reads it).
    """

    def __init__(self, directory: Path | str) -> None:
        self.directory = Path(directory)
        self.path = self.directory / "results.npz"
        if not self.path.is_file():
            raise FileNotFoundError(f"no results.npz in {self.directory}")
        try:
            small, members = self._open()
        except (OSError, ValueError, zipfile.BadZipFile) as exc:
            if isinstance(exc, RecordingError):
                raise
            raise RecordingError(f"{self.path}: not a readable results.npz ({exc})") from exc
        self.agents = _str_array(small, "agents", self.path)
        self.group_names = _str_array(small, "group_names", self.path)
        self.targets = _str_array(small, "targets", self.path)
        if not self.agents:
            raise RecordingError(f"'agents' in {self.path} must name at least one agent")
        self.groups = _load_groups(small, len(self.agents), len(self.group_names), self.path)
        self.failed_at = _failure_times(small, len(self.agents), self.path) if "failed_at" in small else None
        self.title = _title(self.directory)
        self._members = members
        self._check_shapes()

    def _open(self) -> tuple[dict[str, NDArray], dict[str, _Member]]:
        small: dict[str, NDArray] = {}
        members: dict[str, _Member] = {}
        with zipfile.ZipFile(self.path) as archive, open(self.path, "rb") as handle:
            for info in archive.infolist():
                key = info.filename.removesuffix(".npy")
                if key in ROW_FIELDS:
                    if info.compress_type != zipfile.ZIP_STORED:
                        raise RecordingError(f"{self.path}: '{key}' is stored compressed (not readable by rows)")
                    offset, shape, dtype, fortran = member_layout(handle, info)
                    if fortran and len(shape) > 1:
                        raise RecordingError(f"{self.path}: '{key}' is in Fortran order (not readable by rows)")
                    members[key] = _Member(offset, shape, dtype)
                elif key in ("agents", "groups", "group_names", "targets", "failed_at"):
                    with archive.open(info) as member:
                        small[key] = np.lib.format.read_array(member, allow_pickle=False)
        missing = [k for k in ("agents", "groups", "group_names", "targets") if k not in small]
        missing += [k for k in ("t", "y", "e", "xi", "u", "h", "c", "r") if k not in members]
        if missing:
            raise RecordingError(f"{self.path} lacks required field(s) {missing}")
        return small, members

    def _check_shapes(self) -> None:
        t = self._members["t"]
        if len(t.shape) != 1:
            raise RecordingError(f"'t' in {self.path} must be 1-d (got shape {t.shape})")
        self.n = t.shape[0]
        if self.n < 2:
            raise RecordingError(f"'t' in {self.path} must hold at least 2 samples (got {self.n})")
        rows = _row_shapes(self.m, len(self.targets))
        for key, member in self._members.items():
            want = (self.n, *rows[key])
            if member.shape != want:
                raise RecordingError(f"'{key}' in {self.path} must have shape {want} (got {member.shape})")
            if member.dtype.kind not in "fiu":
                raise RecordingError(f"'{key}' in {self.path} must be numeric (got dtype {member.dtype})")

    @property
    def m(self) -> int:
        """Number of agents."""
        return len(self.agents)

    @property
    def fields(self) -> tuple[str, ...]:
        """The row arrays the archive holds, in :data:`ROW_FIELDS` order."""
        return tuple(k for k in ROW_FIELDS if k in self._members)

    def chunk_rows(self) -> int:
        """Rows per chunk: :data:`CHUNK_BYTES` of the widest array (at least 1)."""
        widest = max(int(np.prod(m.shape[1:], dtype=np.int64)) * m.dtype.itemsize for m in self._members.values())
        return max(1, CHUNK_BYTES // widest)

    def read(self, name: str, start: int, stop: int) -> NDArray[np.float64]:
        """Rows ``start:stop`` of one array as float64 (read from the file, not validated)."""
        member = self._members[name]
        start, stop = max(0, start), min(stop, self.n)
        size = int(np.prod(member.shape[1:], dtype=np.int64))
        data = np.fromfile(self.path, dtype=member.dtype, count=max(0, stop - start) * size,
                           offset=member.offset + start * size * member.dtype.itemsize)
        return data.astype(np.float64, copy=False).reshape((max(0, stop - start), *member.shape[1:]))

    def chunks(self, names: Sequence[str], *, rows: int | None = None) -> Iterator[tuple[int, dict[str, NDArray]]]:
        """(first row, {name: rows}) for consecutive chunks of ``rows`` rows (default
        :meth:`chunk_rows`) of the arrays ``names``."""
        size = rows or self.chunk_rows()
        for start in range(0, self.n, size):
            yield start, {name: self.read(name, start, start + size) for name in names}

    def times(self, *, rows: int | None = None) -> Iterator[tuple[int, NDArray[np.float64]]]:
        """(first row, t chunk) over the whole of ``t``, checked finite and strictly increasing."""
        last = -np.inf
        for start, chunk in self.chunks(("t",), rows=rows):
            t = chunk["t"]
            _check_finite(t, "t", start, self.path)
            steps = np.diff(np.concatenate([[last], t]))
            if np.any(steps <= 0.0):
                k = start + int(np.flatnonzero(steps <= 0.0)[0])
                raise RecordingError(f"'t' in {self.path} must be strictly increasing (at sample {k})")
            last = float(t[-1])
            yield start, t

    def span(self) -> tuple[float, float]:
        """(first, last) sample time [s]."""
        return float(self.read("t", 0, 1)[0]), float(self.read("t", self.n - 1, self.n)[0])

    def take(self, rows: NDArray[np.integer] | Sequence[int]) -> Recording:
        """The given rows (sorted, each once) of every array as a :class:`Recording`, values
        validated as :func:`load_recording` validates them (quaternions normalised)."""
        idx = np.unique(np.asarray(rows, dtype=np.int64))
        if idx.size < 2 or idx[0] < 0 or idx[-1] >= self.n:
            raise ValueError(f"'rows' must hold at least 2 distinct rows in [0, {self.n}) (got {idx.size})")
        parts: dict[str, list[NDArray]] = {k: [] for k in self.fields}
        size = self.chunk_rows()
        for start in range(int(idx[0]) - int(idx[0]) % size, int(idx[-1]) + 1, size):
            here = idx[(idx >= start) & (idx < start + size)]
            if here.size == 0:
                continue
            lo, hi = int(here[0]), int(here[-1]) + 1
            for key in self.fields:
                parts[key].append(self.read(key, lo, hi)[here - lo])
        arrays = {}
        for key, chunks in parts.items():
            arr = np.concatenate(chunks)
            _check_finite(arr, key, idx, self.path)
            arr.setflags(write=False)
            arrays[key] = arr
        if np.any(np.diff(arrays["t"]) <= 0.0):
            raise RecordingError(f"'t' in {self.path} must be strictly increasing")
        q = _load_quaternions(arrays["q"], self.path) if "q" in arrays else None
        return Recording(
            source=self.directory, title=self.title, t=arrays["t"], agents=self.agents, groups=self.groups,
            group_names=self.group_names, targets=self.targets,
            **{k: arrays[k] for k in ("y", "e", "xi", "u", "r", "h", "c")},
            q=q, thrust=arrays.get("thrust"), failed_at=self.failed_at)


def open_rows(directory: Path | str) -> RecordingRows | None:
    """:class:`RecordingRows` of ``directory``, or None when its ``results.npz`` cannot be
    read by rows (compressed, or breaking the contract: :func:`load_recording` then reads
    it whole, or names the breach).

    Raises:
        FileNotFoundError: when ``results.npz`` is missing.
    """
    try:
        return RecordingRows(directory)
    except RecordingError:
        return None


def _check_finite(arr: NDArray[np.float64], key: str, where_rows: int | NDArray[np.int64], path: Path) -> None:
    """RecordingError naming the first non-finite sample (its index in the file)."""
    if np.all(np.isfinite(arr)):
        return
    k = int(np.argwhere(~np.isfinite(arr))[0][0])
    bad = where_rows + k if isinstance(where_rows, int) else int(where_rows[k])
    raise RecordingError(f"'{key}' in {path} must be finite (first bad sample index {bad})")
