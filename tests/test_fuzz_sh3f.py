"""Fuzzing the Sweet Home 3D catalog reader: mutated real catalogs, random properties text, and a round trip.

Every input reads as a catalog whose first models extract into the cache and load valid, or fails
with a one-line ViewvoteError, within time and memory bounds. Independently of the reader, any
keys and values written with the escaping of ``java.util.Properties.store`` read back unchanged.
"""

from __future__ import annotations

from fuzzing import fuzz_settings, harness, mutate, mutations, seeds
from hypothesis import given
from hypothesis import strategies as st

from viewvote.model.sh3f import parse_properties

H = harness("sh3f")
SEEDS = seeds("sh3f")
WORDS = (b"PK\x03\x04", b"PK\x01\x02", b"PK\x05\x06", b"model#", b"modelRotation#", b"\\u", b"\\", b"=", b"#", b"\n")
PIECES = [*"ab#1=:!\\ \t\f\r\nu0F/é€", "model#1=", "modelRotation#1=", "\\u00"]
TEXT = st.lists(st.sampled_from(PIECES), max_size=80).map("".join)


@fuzz_settings(120)
@given(seed=st.sampled_from(sorted(SEEDS)), ops=mutations(WORDS))
def test_mutated_real_catalogs_read_or_fail_cleanly(seed, ops):
    data = SEEDS[seed]
    H.check(data[:1] + mutate(data[1:], ops))


@fuzz_settings(150)
@given(text=TEXT)
def test_any_properties_text_reads_or_fails_cleanly(text):
    H.check(bytes([H.FORMATS.index(".properties")]) + text.encode("utf-8"))


def _store_escape(text: str, key: bool) -> str:
    """``java.util.Properties.store``'s escaping (saveConvert): blanks, separators, comment marks, controls, non-ASCII."""
    out = []
    for i, ch in enumerate(text):
        if ch == " " and (key or i == 0):
            out.append("\\ ")
        elif ch in "\\=:#!":
            out.append("\\" + ch)
        elif ch in "\t\n\r\f":
            out.append({"\t": "\\t", "\n": "\\n", "\r": "\\r", "\f": "\\f"}[ch])
        elif ord(ch) < 0x20 or ord(ch) > 0x7E:
            out.append("".join(f"\\u{unit:04X}" for unit in _utf16(ch)))
        else:
            out.append(ch)
    return "".join(out)


def _utf16(ch: str) -> list[int]:
    data = ch.encode("utf-16-be")
    return [int.from_bytes(data[i : i + 2], "big") for i in range(0, len(data), 2)]


@fuzz_settings(200)
@given(st.dictionaries(st.text(max_size=12), st.text(max_size=20), max_size=6), st.sampled_from(["\n", "\r\n", "\r"]))
def test_what_java_would_store_reads_back_unchanged(entries, newline):
    text = newline.join(f"{_store_escape(k, True)}={_store_escape(v, False)}" for k, v in entries.items())
    assert parse_properties("# written as Properties.store writes\n" + text) == entries
