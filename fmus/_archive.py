"""FMU archives: reproducible writing and safe reading of untrusted zip files.

Writing: entries sorted by name, fixed timestamp (1980-01-01 00:00:00), fixed
permissions and compression, so the same contents give a byte-identical archive.

Reading: :func:`safe_extract` refuses absolute paths, ``..`` components, backslashes,
drive letters, symbolic links and other special files, duplicate names, compression other
than stored or deflate, a model description too large to parse safely, and zip bombs (too
many entries, too large in total or per entry, or an implausible compression ratio, per
entry and over the whole archive) — all from the central directory, before anything is
written; an entry that inflates beyond its declared size, or whose data is corrupt, is
cut off with :class:`UnsafeArchiveError`.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import shutil
import stat
import struct
import tempfile
import zipfile
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

__all__ = ["ArchiveLimits", "UnsafeArchiveError", "check_model_identifier", "write_archive",
           "safe_extract", "read_member", "extract_fmu"]

_FIXED_TIME = (1980, 1, 1, 0, 0, 0)
_CHUNK = 1 << 16


class UnsafeArchiveError(ValueError):
    """A zip file that must not be extracted (names the entry and the reason)."""


@dataclass(frozen=True, slots=True)
class ArchiveLimits:
    """Bounds on what an untrusted archive may expand to (docs/fmus.md, "Untrusted FMUs").

    The defaults admit every real FMU seen (niswarm's own; 30 third-party FMUs of up to 10 MB
    and 152 entries with per-entry ratios up to 17 and model descriptions up to 350 KB) with
    a wide margin, and bound what a hostile one costs.

    Attributes:
        max_entries: entries in the archive.
        max_total_bytes: uncompressed size of all entries [bytes].
        max_member_bytes: uncompressed size of one entry [bytes].
        max_ratio: uncompressed / compressed size, of every entry larger than
            ``ratio_min_bytes`` and of the whole archive when its total is larger.
        ratio_min_bytes: below this size [bytes] a high ratio costs nothing and is allowed.
        max_model_description_bytes: size of ``modelDescription.xml`` [bytes]; parsing
            costs about 25 times its size in memory (8 MiB: ~65,000 variables, ~200 MB).
    """

    max_entries: int = 10_000
    max_total_bytes: int = 1 << 30            # 1 GiB
    max_member_bytes: int = 512 << 20         # 512 MiB
    max_ratio: float = 200.0
    ratio_min_bytes: int = 64 << 10           # 64 KiB
    max_model_description_bytes: int = 8 << 20  # 8 MiB


def check_model_identifier(identifier: str) -> None:
    """Raise UnsafeArchiveError (a ValueError) unless ``identifier`` is a plain file name.

    The binary is ``binaries/<platform>/<identifier><suffix>``; a path separator (``/``,
    ``\\``), a drive colon, ``..`` or a NUL would load a library from elsewhere.
    """
    bad = (not isinstance(identifier, str) or identifier in ("", ".", "..")
           or any(ch in identifier for ch in "/\\:\x00"))
    if bad:
        raise UnsafeArchiveError(f"modelIdentifier {identifier!r} is not a plain file name")


def write_archive(path: Path, members: dict[str, bytes]) -> None:
    """Write ``members`` (archive name -> bytes) to ``path`` reproducibly."""
    # A private temporary name in the same directory, renamed into place: concurrent
    # builds of the same FMU never see (or produce) a half-written archive.
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}-", suffix=".part", dir=path.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    with zipfile.ZipFile(tmp, "w") as zf:
        for name in sorted(members):
            info = zipfile.ZipInfo(name, date_time=_FIXED_TIME)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.create_system = 3  # Unix, so external_attr carries the mode
            mode = 0o755 if name.startswith("binaries/") else 0o644
            info.external_attr = (stat.S_IFREG | mode) << 16
            zf.writestr(info, members[name], compress_type=zipfile.ZIP_DEFLATED,
                        compresslevel=9)
    tmp.chmod(0o644)
    tmp.replace(path)


def _check_name(name: str) -> PurePosixPath:
    if not name or "\\" in name or "\x00" in name:
        raise UnsafeArchiveError(f"entry {name!r}: empty name, backslash or NUL")
    pure = PurePosixPath(name)
    if pure.is_absolute() or (len(name) > 1 and name[1] == ":"):
        raise UnsafeArchiveError(f"entry {name!r}: absolute path")
    if any(part == ".." for part in pure.parts):
        raise UnsafeArchiveError(f"entry {name!r}: '..' component")
    return pure


def _check_info(info: zipfile.ZipInfo, limits: ArchiveLimits) -> None:
    mode = info.external_attr >> 16
    kind = stat.S_IFMT(mode)  # 0 when the zip stored permission bits only (pythonfmu does)
    if info.create_system == 3 and kind and kind not in (stat.S_IFREG, stat.S_IFDIR):
        raise UnsafeArchiveError(f"entry {info.filename!r}: symbolic link or special file "
                                 f"(mode {oct(mode)})")
    if info.flag_bits & 0x1:
        raise UnsafeArchiveError(f"entry {info.filename!r}: encrypted")
    if info.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED):
        raise UnsafeArchiveError(f"entry {info.filename!r}: compression method "
                                 f"{info.compress_type} (an FMU uses stored or deflate)")
    if info.file_size > limits.max_member_bytes:
        raise UnsafeArchiveError(f"entry {info.filename!r}: {info.file_size} bytes exceeds "
                                 f"{limits.max_member_bytes}")
    if info.filename == "modelDescription.xml" and \
            info.file_size > limits.max_model_description_bytes:
        raise UnsafeArchiveError(f"modelDescription.xml: {info.file_size} bytes exceeds "
                                 f"{limits.max_model_description_bytes}")
    _check_ratio(f"entry {info.filename!r}", info.file_size, info.compress_size, limits)


def _check_ratio(what: str, size: int, compressed: int, limits: ArchiveLimits) -> None:
    if size > limits.ratio_min_bytes and size > limits.max_ratio * max(compressed, 1):
        raise UnsafeArchiveError(f"{what}: compression ratio {size / max(compressed, 1):.0f} "
                                 f"exceeds {limits.max_ratio:.0f}")


def _checked_infos(zf: zipfile.ZipFile, limits: ArchiveLimits) -> list[zipfile.ZipInfo]:
    infos = zf.infolist()
    if len(infos) > limits.max_entries:
        raise UnsafeArchiveError(f"{len(infos)} entries exceeds {limits.max_entries}")
    seen: set[str] = set()
    total = compressed = 0
    for info in infos:
        key = str(_check_name(info.filename)).rstrip("/")
        if key in seen:
            raise UnsafeArchiveError(f"entry {info.filename!r}: duplicate name")
        seen.add(key)
        _check_info(info, limits)
        total += info.file_size
        compressed += info.compress_size
    if total > limits.max_total_bytes:
        raise UnsafeArchiveError(f"{total} bytes uncompressed exceeds {limits.max_total_bytes}")
    _check_ratio(f"{len(infos)} entries", total, compressed, limits)
    return infos


# What zipfile and zlib raise on a damaged archive or entry (CRC, deflate stream, headers).
_CORRUPT = (zipfile.BadZipFile, zlib.error, EOFError, struct.error, ValueError, OverflowError,
            NotImplementedError, RuntimeError)


def _copy_bounded(zf: zipfile.ZipFile, info: zipfile.ZipInfo, dest: Path) -> None:
    """Copy one entry, stopping if it inflates beyond its declared size (lying headers)."""
    written = 0
    with _reading(info.filename), zf.open(info) as src, open(dest, "wb") as out:
        while chunk := src.read(_CHUNK):
            written += len(chunk)
            if written > info.file_size:
                raise UnsafeArchiveError(f"entry {info.filename!r}: inflates beyond its "
                                         f"declared {info.file_size} bytes")
            out.write(chunk)


@contextlib.contextmanager
def _reading(name: str) -> Iterator[None]:
    """Turn zipfile's and zlib's errors while reading ``name`` into UnsafeArchiveError."""
    try:
        yield
    except UnsafeArchiveError:
        raise
    except _CORRUPT as exc:
        raise UnsafeArchiveError(f"entry {name!r}: corrupt data ({exc})") from exc


def _open_zip(archive: Path) -> zipfile.ZipFile:
    """Open ``archive``; a file that is not a zip is an UnsafeArchiveError (callers name it)."""
    try:
        return zipfile.ZipFile(archive)
    except _CORRUPT as exc:
        raise UnsafeArchiveError(f"not a zip archive (an FMU is a zip file): {exc}") from exc


def safe_extract(archive: Path, dest: Path, *, limits: ArchiveLimits = ArchiveLimits()) -> Path:
    """Extract ``archive`` into the existing directory ``dest`` after checking every entry.

    Raises UnsafeArchiveError before writing anything if an entry is unsafe.
    Returns ``dest``.
    """
    dest = dest.resolve()
    with _open_zip(archive) as zf:
        infos = _checked_infos(zf, limits)
        for info in infos:
            target = (dest / info.filename).resolve()
            if dest != target and dest not in target.parents:
                raise UnsafeArchiveError(f"entry {info.filename!r}: escapes {dest}")
            if info.is_dir():
                target.mkdir(parents=True, exist_ok=True)
                continue
            target.parent.mkdir(parents=True, exist_ok=True)
            _copy_bounded(zf, info, target)
    return dest


def read_member(archive: Path, name: str, *, limits: ArchiveLimits = ArchiveLimits()) -> bytes:
    """The bytes of one entry of ``archive``, after the same checks as :func:`safe_extract`."""
    with _open_zip(archive) as zf:
        infos = {i.filename: i for i in _checked_infos(zf, limits)}
        if name not in infos:
            raise KeyError(f"{archive}: no entry {name!r}")
        with _reading(name), zf.open(infos[name]) as src:
            data = src.read(infos[name].file_size + 1)
        if len(data) > infos[name].file_size:
            raise UnsafeArchiveError(f"entry {name!r}: inflates beyond its declared size")
        return data


_MARKER = ".niswarm-extracted"


def extract_fmu(path: Path, dest: Path, *, limits: ArchiveLimits = ArchiveLimits()) -> Path:
    """Safely extract the FMU at ``path`` into the directory ``dest`` and return ``dest``.

    Extraction goes to a sibling temporary directory that is renamed into place, so a
    ``dest`` that exists holds a complete extraction; one made from the same archive
    (same sha256, recorded in ``dest/.niswarm-extracted``) is reused as is.
    """
    path, dest = Path(path), Path(dest)
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    marker = dest / _MARKER
    if marker.is_file() and marker.read_text().strip() == digest:
        return dest
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{dest.name}-", dir=dest.parent))
    try:
        safe_extract(path, tmp, limits=limits)
        (tmp / _MARKER).write_text(digest + "\n")
        if dest.exists():
            shutil.rmtree(dest)
        tmp.rename(dest)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return dest
