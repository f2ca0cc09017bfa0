"""Fuzzing the upload checks: zips of real scan files with mutated bytes and tricky member names, and type sniffing.

An uploaded zip either extracts to regular files inside its folder (and its model is found) or is
refused with a one-line UploadError; nothing is ever written outside the folder. Type sniffing
of any bytes returns a supported suffix or None and never raises.
"""

from __future__ import annotations

import io
import stat
import warnings
import zipfile

import pytest
from fuzzing import fuzz_settings, harness, mutate, mutations, run_property, seeds
from hypothesis import given
from hypothesis import strategies as st

from viewvote.app.uploads import MiB, UploadError, UploadLimits, safe_extract, sniff_model

H = harness("uploads")
SEEDS = seeds("uploads")
ZIP_WORDS = (
    b"PK\x03\x04",
    b"PK\x01\x02",
    b"PK\x05\x06",
    b"PK\x06\x06",
    b"\xff\xff\xff\xff",
    b"\x00\x00\x00\x00",
    b"\x08\x00",
    b"\x0e\x00",
    b"\x63\x00",
)
TRICKY = (
    "../evil.obj",
    "a/../../evil.obj",
    "/etc/cron.d/evil",
    "C:/Windows/evil.obj",
    "c:evil.obj",
    "\\\\server\\share\\evil.obj",
    "a\\..\\..\\evil.obj",
    "a/./b.obj",
    "a//b.obj",
    "",
    "/",
    ".",
    "..",
    "x" * 300 + ".obj",
    "d/" * 600 + "deep.obj",
    "nul\x00.obj",
    "model.obj\r\nx",
    "\u202eelgnaj.obj",
    "\U0001f600/model.obj",
    "model.OBJ",
    "same.obj",
    "__MACOSX/._same.obj",
    ".git/config",
    "con.obj",
)


def _zip(members: list[tuple[str | zipfile.ZipInfo, bytes]], method: int = zipfile.ZIP_DEFLATED) -> bytes:
    buf = io.BytesIO()
    with warnings.catch_warnings(), zipfile.ZipFile(buf, "w", method) as z:
        warnings.simplefilter("ignore", UserWarning)  # duplicate member names are one of the tricks
        for name, data in members:
            z.writestr(name, data)
    return buf.getvalue()


def _real_members() -> dict[str, bytes]:
    with zipfile.ZipFile(io.BytesIO(SEEDS["zip_obj"][1:])) as z:
        return {info.filename.split("/")[-1]: z.read(info) for info in z.infolist()}


@fuzz_settings(300)
@given(seed=st.sampled_from(sorted(SEEDS)), ops=mutations(ZIP_WORDS))
def test_mutated_real_uploads_extract_or_are_refused(seed, ops):
    data = SEEDS[seed]
    H.check(data[:1] + mutate(data[1:], ops))


@fuzz_settings(80)
@given(
    names=st.lists(st.one_of(st.sampled_from(TRICKY), st.text(max_size=30)), min_size=1, max_size=4),
    mode=st.sampled_from([0, 0o100644, 0o120777, 0o040755, 0o010644, 0o020644]),
    flags=st.sampled_from([0, 1, 0x800, 0x8]),
)
def test_tricky_member_names_and_types_never_escape(names, mode, flags):
    real = _real_members()
    members: list[tuple[str | zipfile.ZipInfo, bytes]] = [
        ("model.obj", real["model.obj"]),
        ("material.mtl", real["material.mtl"]),
    ]
    for i, name in enumerate(names):
        info = zipfile.ZipInfo(name.replace("\x00", "\\0") or f"blank{i}")
        info.filename = name  # ZipInfo strips NUL and converts separators: put the raw name back
        info.external_attr = mode << 16
        info.flag_bits |= flags
        members.append((info, real["texture.png"] if i % 2 else b"/etc/passwd"))
    try:
        data = _zip(members)
    except (ValueError, UnicodeEncodeError, zipfile.LargeZipFile):
        return  # zipfile itself refuses to write the name
    H.check(bytes([H.FORMATS.index(".zip")]) + data)


def test_a_zip_bomb_is_refused_on_inflated_bytes(tmp_path):
    path = tmp_path / "bomb.zip"
    info = zipfile.ZipInfo("model.obj")
    info.compress_type = zipfile.ZIP_DEFLATED
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        z.writestr(info, b"v 0 0 0\n" + b"\x00" * (64 * MiB))
    raw = bytearray(buf.getvalue())
    # lie in both headers: claim the member inflates to 100 bytes
    for signature, offset in ((b"PK\x03\x04", 22), (b"PK\x01\x02", 24)):
        at = raw.index(signature)
        raw[at + offset : at + offset + 4] = (100).to_bytes(4, "little")
    path.write_bytes(bytes(raw))
    limits = UploadLimits(max_unzipped_bytes=16 * MiB)
    extract = lambda: safe_extract(path, tmp_path / "out", limits)  # noqa: E731
    assert run_property("safe_extract", extract, name=None, n_bytes=path.stat().st_size) is None  # refused, one line, bounded
    with pytest.raises(UploadError, match=r"inflates beyond its declared or allowed size|cannot be extracted") as error:
        extract()
    assert "\n" not in str(error.value)
    assert not (tmp_path / "out").exists()


@fuzz_settings(150)
@given(data=st.one_of(st.binary(max_size=400), st.sampled_from(sorted(SEEDS)).map(lambda s: SEEDS[s][1:400])))
def test_sniffing_any_bytes_gives_a_suffix_or_none(tmp_path_factory, data):
    H.check(bytes([H.FORMATS.index(".bin")]) + data)


def test_real_uploads_still_extract(tmp_path):
    files = safe_extract(_write(tmp_path / "scan.zip", SEEDS["zip_obj"][1:]), tmp_path / "out", UploadLimits())
    assert sorted(f.name for f in files) == ["material.mtl", "model.obj", "texture.png"]
    assert all(stat.S_ISREG(f.lstat().st_mode) and (tmp_path / "out") in f.parents for f in files)
    assert sniff_model(_write(tmp_path / "single", SEEDS["single_ply_binary"][1:])) == ".ply"
    for seed in SEEDS.values():
        H.check(seed)


def _write(path, data: bytes):
    path.write_bytes(data)
    return path
