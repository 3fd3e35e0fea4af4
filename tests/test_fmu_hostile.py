"""Hostile FMUs: `niswarm fmus info` answers every one with one line and a matching exit
code, and the FMU adapter refuses them before loading anything (issue 11, items 4, 5, 7)."""

from __future__ import annotations

import contextlib
import io
import os
import stat
import subprocess
import tempfile
from pathlib import Path

import pytest
from fmu_hostile import deflated, model_description, raw_zip, stored
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from niswarm.fmus import ArchiveLimits, inspect_fmu
from niswarm.orchestrator.cli import main
from niswarm.orchestrator.master import FmuUnit

MIB = 1 << 20
BINARY = "binaries/linux64/hostile.so"
ZEROS_1MIB = deflated("x", bytes(MIB))  # ~1 KiB of deflate data: reused by every bomb


def _fmu(tmp: Path, entries: list, name: str = "x.fmu") -> Path:
    path = tmp / name
    path.write_bytes(raw_zip(entries))
    return path


def _md(text: str | bytes, *, compress: bool = True):
    data = text.encode() if isinstance(text, str) else text
    return deflated("modelDescription.xml", data) if compress else stored("modelDescription.xml", data)


def _info(path: Path) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(["fmus", "info", str(path)])
    return rc, out.getvalue(), err.getvalue()


def _assert_consistent(path: Path, rc: int, out: str, err: str) -> None:
    """Exit 0 with the report on stdout, or exit 1 with exactly one line on stderr."""
    assert "Traceback" not in out + err
    if rc == 0:
        assert err == "" and out.startswith(f"{path}\n") and "direct feedthrough:" in out
    else:
        assert rc == 1 and out == ""
        assert err.startswith(f"niswarm fmus info: {path}: ") and err.count("\n") == 1, err


def test_info_prints_boolean_string_and_integer_start_values(tmp_path: Path) -> None:
    path = _fmu(tmp_path, [_md(model_description()), stored(BINARY, b"\x7fELF")])
    rc, out, err = _info(path)
    _assert_consistent(path, rc, out, err)
    assert rc == 0
    for line in ("2  flag = false", "3  label = 'hi there'", "4  count = 3", "0  u = 0.5",
                 "y <- u"):
        assert line in out, out
    info = inspect_fmu(path)
    assert [(p.name, p.type, p.start) for p in info.parameters] == \
        [("flag", "Boolean", False), ("label", "String", "hi there"), ("count", "Integer", 3)]


def _corrupt_deflate(text: str) -> object:
    entry = _md(text)
    data = bytearray(entry.data)
    data[len(data) // 3:len(data) // 3 + 8] = b"\xff" * 8  # an invalid block in the stream
    return type(entry)(entry.name, bytes(data), entry.method, entry.crc, entry.size)


BAD = {
    "malformed XML": ([_md("<fmiModelDescription fmiVersion='2.0'><oops></fmiModelDescription>")],
                      "not a valid FMI 2.0 model description: Opening and ending tag mismatch"),
    "non-UTF-8 XML": ([_md(model_description().replace("a hostile", "caf\xe9").encode("latin-1"))],
                      "is not UTF-8 (FMI 2.0 requires it): byte"),
    "FMI 1.0": ([_md(model_description(version="1.0"))], "FMI version '1.0'; niswarm reads FMI 2.0"),
    # read since FMI 3.0 support (issue 23), but an FMI 2.0 body under fmiVersion="3.0" is invalid
    "FMI 3.0": ([_md(model_description(version="3.0"))], "not a valid FMI 3.0 model description"),
    "no fmiVersion": ([_md(model_description().replace('fmiVersion="2.0"', ""))],
                      "no fmiVersion attribute"),
    "corrupt deflate stream": ([_corrupt_deflate(model_description())],
                               "entry 'modelDescription.xml': corrupt data"),
    "no model description": ([stored(BINARY, b"\x7fELF")], "no modelDescription.xml"),
    "modelIdentifier ../": ([_md(model_description(identifier="../../../evil"))],
                            "modelIdentifier '../../../evil' is not a plain file name"),
    "modelIdentifier absolute": ([_md(model_description(identifier="/tmp/evil"))],
                                 "is not a plain file name"),
    "path traversal entry": ([_md(model_description()), stored("../evil.txt", b"x")],
                             "'..' component"),
    "absolute entry": ([_md(model_description()), stored("/etc/evil", b"x")], "absolute path"),
    "symbolic link": ([_md(model_description()),
                       stored("resources/link", b"/etc/passwd", mode=stat.S_IFLNK | 0o777)],
                      "symbolic link or special file"),
    "bzip2 entry": ([_md(model_description()),
                     type(ZEROS_1MIB)(b"resources/b", b"BZh", 12, 0, 3)], "compression method 12"),
    # the bomb: a 1.1 MB FMU of 1024 entries of 1 MiB (at most 1 MiB each used to
    # skip the ratio check) that extracts 1 GiB
    "1 GiB of 1 MiB entries": ([_md(model_description())] + [
        type(ZEROS_1MIB)(f"resources/{i:04d}".encode(), ZEROS_1MIB.data, 8, ZEROS_1MIB.crc, MIB)
        for i in range(1024)], "compression ratio 10"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_info_refuses_with_one_line(tmp_path: Path, case: str) -> None:
    entries, fragment = BAD[case]
    path = _fmu(tmp_path, entries)
    rc, out, err = _info(path)
    _assert_consistent(path, rc, out, err)
    assert rc == 1 and fragment in err, err


def test_info_refuses_what_is_not_an_fmu_file(tmp_path: Path) -> None:
    for name, content in (("empty.fmu", b""), ("text.fmu", b"not a zip at all\n"),
                          ("truncated.fmu", raw_zip([_md(model_description())])[:-30])):
        path = tmp_path / name
        path.write_bytes(content)
        rc, out, err = _info(path)
        _assert_consistent(path, rc, out, err)
        assert rc == 1 and "not a zip archive" in err, err
    rc, out, err = _info(tmp_path)  # a directory
    _assert_consistent(tmp_path, rc, out, err)
    assert rc == 1 and "is not a file" in err


def test_many_small_entries_are_a_bomb_by_the_archive_wide_ratio(tmp_path: Path) -> None:
    """Entries below the per-entry threshold (64 KiB) still count in the archive's ratio."""
    small = deflated("x", bytes(60 << 10))
    entries = [_md(model_description())] + [
        type(small)(f"resources/{i:04d}".encode(), small.data, 8, small.crc, small.size)
        for i in range(200)]
    rc, _, err = _info(_fmu(tmp_path, entries))
    assert rc == 1 and "201 entries: compression ratio" in err, err
    many = [_md(model_description())] + [stored(f"r/{i}", b"") for i in range(10_000)]
    rc, _, err = _info(_fmu(tmp_path, many, "many.fmu"))
    assert rc == 1 and "10001 entries exceeds 10000" in err, err


def test_a_huge_model_description_is_refused_before_parsing(tmp_path: Path) -> None:
    """~75,000 variables (9 MiB) exceed the 8 MiB cap; the same with the cap raised parses."""
    variables = [
        f'\n    <ScalarVariable name="p{i}" valueReference="{i + 5}" causality="parameter" '
        f'variability="fixed"><Real start="{i}"/></ScalarVariable>' for i in range(75_000)]
    text = model_description(extra_variables="".join(variables))
    assert len(text) > 8 * MIB
    path = _fmu(tmp_path, [_md(text)])
    rc, _, err = _info(path)
    assert rc == 1 and f"modelDescription.xml: {len(text)} bytes exceeds {8 * MIB}" in err
    small = model_description(extra_variables="".join(variables[:1500]))
    limits = ArchiveLimits(max_model_description_bytes=len(small) - 1)
    with pytest.raises(ValueError, match="modelDescription.xml: .* bytes exceeds"):
        inspect_fmu(_fmu(tmp_path, [_md(small)], "small.fmu"), limits=limits)
    assert len(inspect_fmu(tmp_path / "small.fmu").parameters) == 3 + 1500


# ------------------------------------------------------------------- the FMU adapter

def test_the_adapter_refuses_a_model_identifier_outside_the_fmu(tmp_path: Path) -> None:
    """binaries/linux64/../../../evil.so would be workdir/evil.so: a library whose constructor
    writes a marker.  FmuUnit.open refuses the FMU and the library is never loaded."""
    work = tmp_path / "work"
    work.mkdir()
    marker = tmp_path / "loaded"
    src = tmp_path / "evil.c"
    src.write_text('#include <stdio.h>\n__attribute__((constructor)) static void hit(void) '
                   f'{{ FILE *f = fopen("{marker}", "w"); if (f) fclose(f); }}\n')
    subprocess.run(["gcc", "-shared", "-fPIC", str(src), "-o", str(work / "evil.so")],
                   check=True)
    fmu = _fmu(tmp_path, [_md(model_description(identifier="../../../evil")),
                          stored(BINARY, b"\x7fELF")], "evil.fmu")
    with pytest.raises(ValueError, match=r"modelIdentifier '\.\./\.\./\.\./evil' is not a plain"):
        FmuUnit.open(fmu, workdir=work)
    assert not marker.exists()
    fine = _fmu(tmp_path, [_md(model_description(identifier="absent"))], "absent.fmu")
    with pytest.raises(ValueError, match=r"no binary for platform linux64: "
                                         r"binaries/linux64/absent\.so is missing"):
        FmuUnit.open(fine, workdir=work)


# ------------------------------------------------------------------- fuzzing

_IDENTIFIERS = ["hostile", "../hostile", "..", "a/b", "a\\b", "/abs", "C:evil", "", "h\x01"]
_MD_BYTES = st.one_of(
    st.just(model_description().encode()),                         # valid
    st.builds(model_description, identifier=st.sampled_from(_IDENTIFIERS),
              version=st.sampled_from(["2.0", "1.0", "3.0", "2.0.1", "", "2.0 "])).map(str.encode),
    st.builds(lambda text, cut: text[:cut], st.just(model_description().encode()),
              st.integers(0, 1200)),                              # truncated XML
    st.binary(max_size=300),                                       # noise
    st.just(model_description().encode("utf-16")),                # not UTF-8
    st.just(model_description().replace("false", "maybe").encode()),  # bad Boolean start
    st.just(model_description().replace('"3"', '"3.5"').encode()),   # bad Integer start
    st.just(model_description().replace('index="2"', 'index="99"').encode()),
)
_BENIGN = [stored(BINARY, b"\x7fELF"), stored("resources/", b"", mode=stat.S_IFDIR | 0o755),
           deflated("resources/table.txt", b"1 2 3\n" * 1000), stored("documentation/", b"")]
_EXTRAS = st.lists(st.sampled_from([
    *_BENIGN, *_BENIGN, *_BENIGN,
    stored("../up.txt", b"x"), stored("/abs.txt", b"x"), stored("a\\b.txt", b"x"),
    stored("resources/ln", b"/etc", mode=stat.S_IFLNK | 0o777),
    stored("resources/fifo", b"", mode=stat.S_IFIFO | 0o644), stored("C:/x", b"x"),
    type(ZEROS_1MIB)(b"resources/bomb", ZEROS_1MIB.data, 8, ZEROS_1MIB.crc, MIB),
    type(ZEROS_1MIB)(b"resources/liar", ZEROS_1MIB.data, 8, ZEROS_1MIB.crc, 1000),  # lies
    stored("modelDescription.xml", model_description().encode()),  # a second one
]), max_size=4, unique_by=lambda e: e.name)


@st.composite
def hostile_fmus(draw: st.DrawFn) -> bytes:
    md = draw(st.one_of(st.just(model_description().encode()), _MD_BYTES))  # valid: ~1/2
    entries = [_md(md, compress=draw(st.booleans()))] if draw(st.integers(0, 9)) else []
    entries += draw(_EXTRAS)
    data = bytearray(raw_zip(entries))
    damage = draw(st.sampled_from(["none", "none", "none", "flip", "truncate", "prefix"]))
    if damage == "flip" and data:
        for at in draw(st.lists(st.integers(0, len(data) - 1), min_size=1, max_size=6)):
            data[at] ^= 0xFF
    elif damage == "truncate":
        del data[draw(st.integers(0, len(data))):]
    elif damage == "prefix":
        data[:0] = draw(st.binary(min_size=1, max_size=64))
    return bytes(data)


@settings(max_examples=int(os.environ.get("NISWARM_FUZZ_EXAMPLES", "40")), deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(hostile_fmus())
def test_fuzz_info_and_the_adapter_on_hostile_fmus(data: bytes) -> None:
    """No traceback, exit code and message agree; the adapter raises ValueError or OSError
    or opens a unit whose library path stays inside its extraction folder."""
    with tempfile.TemporaryDirectory(prefix="niswarm_fuzz_") as tmp:
        path = Path(tmp, "fuzz.fmu")
        path.write_bytes(data)
        rc, out, err = _info(path)
        _assert_consistent(path, rc, out, err)
        work = Path(tmp, "work")
        try:
            unit = FmuUnit.open(path, workdir=work)
        except (ValueError, OSError):
            pass
        else:
            assert unit.library.path.is_relative_to(unit.unzip_dir.resolve())
            assert not unit.library.loaded
        outside = {p for p in Path(tmp).rglob("*")} - {path}
        assert all(p.is_relative_to(work) for p in outside)  # nothing written elsewhere
