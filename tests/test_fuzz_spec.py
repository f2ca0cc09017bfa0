"""Fuzzing the study file parser: mutations of the shipped suite and of a small study, and hostile values.

Every study file either gives a checked Study (names resolved, files found, at most 100,000
views per sphere, finite camera settings) or a StudyFileError whose every line names the file;
never another exception, a hang or a blow-up.
"""

from __future__ import annotations

from fuzzing import fuzz_settings, harness, mutate, mutations, seeds
from hypothesis import given
from hypothesis import strategies as st

H = harness("spec")
SEEDS = seeds("spec")
TOML_WORDS = (
    b"[[objects]]",
    b"[negatives]",
    b"[[views]]",
    b"[render]",
    b"= [",
    b"= {",
    b'"""',
    b"'''",
    b"nan",
    b"inf",
    b"-0",
    b"1e308",
    b"true",
    b"\\u0000",
    b"pkg:",
    b"@y",
    b"all:",
    b"1979-05-27T07:32:00Z",
)
VALUES = (
    "nan",
    "inf",
    "-inf",
    "1e-300",
    "1e308",
    "0",
    "-1",
    "0.0036",
    "true",
    "[]",
    "{}",
    '""',
    '"\\u0000"',
    '"' + "x" * 300 + '"',
    '"../../../../etc/passwd"',
    '"/dev/zero"',
    '"pkg:../x"',
    '"pkg:viewvote/../../etc/passwd"',
    "[nan, inf, 0]",
    "[1, 2]",
    "1979-05-27",
    '"\\n"',
    '"\U0001f600"',
    "[" * 200 + "]" * 200,
)
KEYS = (
    "azimuth_step",
    "polar_step",
    "max_polar",
    "min_polar",
    "radius",
    "center",
    "layout",
    "n_views",
    "point_size",
    "files",
    "labels",
    "up",
    "name",
    "photos",
    "models",
    "other_objects",
    "weights",
    "runtime",
    "combinations",
    "networks",
)


@fuzz_settings(60)
@given(seed=st.sampled_from(["small", "unknown_names"]), ops=mutations(TOML_WORDS))
def test_mutated_study_files_load_or_list_their_problems(seed, ops):
    data = SEEDS[seed]
    H.check(data[:1] + mutate(data[1:], ops))


@fuzz_settings(100)
@given(
    table=st.sampled_from(["views", "render", "objects", "negatives", "top"]),
    key=st.sampled_from(KEYS),
    value=st.sampled_from(VALUES),
)
def test_hostile_values_in_every_table(table, key, value):
    """One key of one table set to a hostile value (replacing the key where the table has it: no duplicate-key errors)."""
    anchors = {
        "views": "[[views]]\n",
        "render": "[render]\n",
        "objects": "[[objects]]\n",
        "negatives": "[negatives]\n",
        "top": "",
    }
    text = H.EXAMPLE
    start = text.index(anchors[table]) + len(anchors[table]) if anchors[table] else 0
    end = text.find("\n[", start) % (len(text) + 1)
    body = "".join(row for row in text[start:end].splitlines(keepends=True) if not row.startswith(f"{key} ="))
    text = text[:start] + f"{key} = {value}\n" + body + text[end:]
    H.check(b"\x00" + text.encode("utf-8", "surrogatepass"))


@fuzz_settings(60)
@given(text=st.text(max_size=200))
def test_arbitrary_text_is_a_study_or_a_study_file_error(text):
    H.check(b"\x00" + text.encode("utf-8", "surrogatepass"))
