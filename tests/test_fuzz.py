"""Issue 5, fuzz: mutated sample assets never crash ``fertility-usd groom``.

The sample ``.usda`` texts are mutated (numbers to NaN / inf / huge, arrays cut short or
lengthened, attributes deleted, types changed, tokens changed, prims removed or retyped, the
file truncated) and groomed in-process through ``fertility_usd.cli.main`` at a low density.
Every run must end with exit 0 or 2: no exception escapes ``main``, a failure is exactly one
``fertility-usd: error:`` line, and it leaves no output (nor temp file); a success leaves a fur
layer and an entry layer that load. The input is never modified.

``FERTILITY_FUZZ_EXAMPLES`` sets the number of cases (default 300, the CI figure).
A small subset also runs through the installed command in a subprocess.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import os
import re
import shutil
import subprocess
import tempfile

import pytest

pytest.importorskip("pxr")
hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from pxr import Sdf  # noqa: E402

from fertility_usd.cli import main  # noqa: E402

SAMPLES = ("hand.usda", "creature_head.usda")
EXAMPLES = int(os.environ.get("FERTILITY_FUZZ_EXAMPLES", "300"))
ARGS = ["--density", "50", "-q"]

_NUMBER = re.compile(r"(?<![\w.])-?\d+(?:\.\d+)?(?:e[-+]?\d+)?(?![\w.])")
_ATTR = re.compile(r"^\s*(?:uniform\s+)?([A-Za-z0-9_]+(?:\[\])?)\s+([A-Za-z_:][\w:]*)\s*(=|$|\()")
_PRIM = re.compile(r'^(\s*)(def|over|class)\s+(\w+\s+)?"(\w+)"')
_TYPES = ["float[]", "int[]", "double3[]", "point3f[]", "float3[]", "token", "string", "int", "float",
          "texCoord2f[]", "bool", "asset", "matrix4d", "half[]", "token[]"]
_SPECIAL = ["nan", "inf", "-inf", "1e30", "-1e30", "3e38", "1e308", "0", "-1", "2147483647", "-2147483648",
            "99999999999", "1e-300"]
_TOKENS = ['"bogus"', '"cubic"', '"linear"', '"periodic"', '"pinned"', '"catmullRom"', '"bezier"',
           '"leftHanded"', '"faceVarying"', '"uniform"', '"constant"', '"varying"', '""']


_TEXTS = {}


@pytest.fixture(scope="module")
def texts(samples_dir):
    """The sample texts, behind a wrapper so hypothesis does not print them on a failure."""
    if not _TEXTS:
        _TEXTS.update({name: (samples_dir / name).read_text() for name in SAMPLES})
    return _Texts()


class _Texts:
    def __getitem__(self, name):
        return _TEXTS[name]

    def __repr__(self):
        return "<sample texts>"


# --------------------------------------------------------------------------------------------
# mutations: each takes the lines and draws what it needs from ``pick`` (floats in [0, 1))


def _attr_lines(lines):
    return [i for i, line in enumerate(lines) if _ATTR.match(line)]


def _array_span(line):
    a, b = line.find("["), line.rfind("]")
    return (a, b) if 0 <= a < b else None


def _elements(body):
    """Split an array body into elements: tuples ``(a, b, c)`` or scalars."""
    if body.lstrip().startswith("("):
        return re.findall(r"\([^()]*\)", body)
    return [e for e in body.split(",") if e.strip()]


class _Nothing(Exception):
    """The mutation finds nothing to change (e.g. no array left): it is skipped."""


def _choose(seq, u):
    if not len(seq):
        raise _Nothing
    return seq[min(int(u * len(seq)), len(seq) - 1)]


def m_number(lines, p):
    """A number of some attribute becomes NaN, inf, huge, zero, negative..."""
    rows = _attr_lines(lines)
    i = _choose(rows, p[0])
    nums = list(_NUMBER.finditer(lines[i]))
    if not nums:
        return
    m = _choose(nums, p[1])
    lines[i] = lines[i][:m.start()] + _choose(_SPECIAL, p[2]) + lines[i][m.end():]


def m_numbers_many(lines, p):
    """Many numbers of one array attribute become one special value."""
    rows = [i for i in _attr_lines(lines) if _array_span(lines[i])]
    i = _choose(rows, p[0])
    value = _choose(_SPECIAL, p[2])
    every = 1 + int(p[1] * 20)
    k = iter(range(10 ** 9))
    lines[i] = _NUMBER.sub(lambda m: value if next(k) % every == 0 else m.group(0), lines[i])


def m_cut(lines, p):
    """An array loses elements at its end (or all of them)."""
    rows = [i for i in _attr_lines(lines) if _array_span(lines[i])]
    i = _choose(rows, p[0])
    a, b = _array_span(lines[i])
    el = _elements(lines[i][a + 1:b])
    keep = int(p[1] * len(el)) if p[2] > 0.1 else 0
    lines[i] = lines[i][:a + 1] + ", ".join(e.strip() for e in el[:keep]) + lines[i][b:]


def m_lengthen(lines, p):
    """An array gains copies of some of its elements."""
    rows = [i for i in _attr_lines(lines) if _array_span(lines[i])]
    i = _choose(rows, p[0])
    a, b = _array_span(lines[i])
    el = [e.strip() for e in _elements(lines[i][a + 1:b])]
    if not el:
        return
    extra = el[: 1 + int(p[1] * min(len(el), 50))]
    lines[i] = lines[i][:a + 1] + ", ".join(el + extra) + lines[i][b:]


def _block_end(lines, i, open_ch, close_ch):
    depth = 0
    for j in range(i, len(lines)):
        depth += lines[j].count(open_ch) - lines[j].count(close_ch)
        if depth <= 0 and j > i - 1 and (open_ch in "".join(lines[i:j + 1])):
            return j
    return len(lines) - 1


def m_delete_attr(lines, p):
    """An attribute is deleted (with its metadata block)."""
    rows = _attr_lines(lines)
    i = _choose(rows, p[0])
    end = i
    if lines[i].rstrip().endswith("("):
        end = _block_end(lines, i, "(", ")")
    del lines[i:end + 1]


#: m_retype leaves long array lines alone: USD's parser takes seconds and hundreds of MB to
#: report a type error on a large array (it quotes the rest of the file); one such case runs in
#: test_type_error_on_a_large_array below, not hundreds
RETYPE_MAX_LINE = 4000


def m_retype(lines, p):
    """An attribute's type name changes."""
    rows = [i for i in _attr_lines(lines) if len(lines[i]) < RETYPE_MAX_LINE]
    i = _choose(rows, p[0])
    m = _ATTR.match(lines[i])
    lines[i] = lines[i][:m.start(1)] + _choose(_TYPES, p[1]) + lines[i][m.end(1):]


def m_token(lines, p):
    """A token value (type, basis, wrap, orientation, interpolation...) changes."""
    rows = [i for i, line in enumerate(lines) if re.search(r'=\s*"[^"]*"\s*$', line)]
    if not rows:
        return
    i = _choose(rows, p[0])
    lines[i] = re.sub(r'"[^"]*"\s*$', _choose(_TOKENS, p[1]), lines[i])


def _prims(lines):
    return [i for i, line in enumerate(lines) if _PRIM.match(line)]


def m_remove_prim(lines, p):
    """A prim (the skin, the guides, or the root) is removed."""
    rows = _prims(lines)
    i = _choose(rows, p[0])
    j = i
    while j < len(lines) and "{" not in lines[j]:
        j += 1
    end = _block_end(lines, j, "{", "}")
    del lines[i:end + 1]


def m_retype_prim(lines, p):
    """A prim changes type (Mesh <-> BasisCurves, Xform, Scope, a typo, or an over)."""
    rows = _prims(lines)
    i = _choose(rows, p[0])
    m = _PRIM.match(lines[i])
    new = _choose(["def Xform ", "def Mesh ", "def BasisCurves ", "def Scope ", "def Points ", "over ",
                   "class ", "def Bogus ", "def "], p[1])
    lines[i] = m.group(1) + new + f'"{m.group(4)}"' + lines[i][m.end():]


def m_truncate(lines, p):
    """The file ends early (a cut at any byte)."""
    text = "\n".join(lines)
    cut = int(p[0] * len(text))
    lines[:] = text[:cut].split("\n")


def m_garbage(lines, p):
    """A stray character lands somewhere."""
    i = _choose(range(len(lines)), p[0])
    pos = int(p[1] * len(lines[i]))
    lines[i] = lines[i][:pos] + _choose(["{", "}", "(", ")", "[", "]", '"', "@", "\\", ",", "=", "\x00", "é"],
                                        p[2]) + lines[i][pos:]


def m_index(lines, p):
    """An integer index (faces, counts) becomes out of range or negative."""
    rows = [i for i in _attr_lines(lines) if _ATTR.match(lines[i]).group(1) == "int[]"]
    i = _choose(rows, p[0])
    nums = list(re.finditer(r"(?<![\w.])\d+(?![\w.])", lines[i]))
    if not nums:
        return
    m = _choose(nums, p[1])
    value = _choose(["-1", "-7", "100000", "2147483647", "0", "1", "2", "3"], p[2])
    lines[i] = lines[i][:m.start()] + value + lines[i][m.end():]


MUTATIONS = [m_number, m_numbers_many, m_cut, m_lengthen, m_delete_attr, m_retype, m_token, m_remove_prim,
             m_retype_prim, m_truncate, m_garbage, m_index]

unit = st.floats(min_value=0.0, max_value=1.0, exclude_max=True, allow_nan=False)
mutation = st.tuples(st.sampled_from(MUTATIONS), st.tuples(unit, unit, unit))
case = st.tuples(st.sampled_from(SAMPLES), st.lists(mutation, min_size=1, max_size=3))


def mutate(text, mutations):
    lines = text.split("\n")
    for fn, p in mutations:
        try:
            fn(lines, p)
        except _Nothing:
            pass
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------
# the check


def written(folder):
    return sorted(n for n in os.listdir(folder) if n != "in.usda")


def check_run(folder, rc, err, args):
    assert rc in (0, 2), f"exit {rc}\n{err}"
    errors = [line for line in err.splitlines() if line.startswith("fertility-usd: error")]
    if rc == 2:
        assert len(errors) == 1, err
        assert written(folder) == [], (errors, written(folder))
    else:
        assert errors == [], err
        assert written(folder) == ["fur.entry.usda", "fur.parts", "fur.usdc"], written(folder)
        assert Sdf.Layer.FindOrOpen(os.path.join(folder, "fur.usdc")) is not None
        assert Sdf.Layer.FindOrOpen(os.path.join(folder, "fur.entry.usda")) is not None
        parts = sorted(os.listdir(os.path.join(folder, "fur.parts")))  # whole part layers, no temporary file
        assert parts and all(not n.startswith(".") for n in parts), parts
        assert all(Sdf.Layer.FindOrOpen(os.path.join(folder, "fur.parts", n)) is not None for n in parts)


def groom_in_process(folder):
    err = io.StringIO()
    args = ["groom", os.path.join(folder, "in.usda"), "-o", os.path.join(folder, "fur.usdc")] + ARGS
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            rc = main(args)
        except SystemExit as exc:  # argparse: only ever 0 or 2
            rc = exc.code
    return rc, err.getvalue(), args


OUTCOMES = {0: 0, 2: 0}


@settings(max_examples=EXAMPLES, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture,
                                 HealthCheck.data_too_large])
@given(case)
def test_mutated_assets_exit_0_or_2(texts, tmp_path_factory, c):
    name, mutations = c
    text = mutate(texts[name], mutations)
    folder = tempfile.mkdtemp(dir=tmp_path_factory.getbasetemp())
    try:
        path = os.path.join(folder, "in.usda")
        with open(path, "w") as fh:
            fh.write(text)
        digest = hashlib.sha256(text.encode()).hexdigest()
        rc, err, args = groom_in_process(folder)
        check_run(folder, rc, err, args)
        OUTCOMES[rc] = OUTCOMES.get(rc, 0) + 1
        with open(path, "rb") as fh:
            assert hashlib.sha256(fh.read()).hexdigest() == digest, "the input was modified"
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def test_fuzz_reached_both_outcomes():
    """The mutations are neither all harmless nor all fatal (runs after the fuzz test)."""
    if sum(OUTCOMES.values()) < 50:
        pytest.skip("the fuzz test did not run in this session")
    assert OUTCOMES[0] > 0 and OUTCOMES[2] > 0, OUTCOMES


@pytest.mark.parametrize("seed", range(6))
def test_mutated_assets_through_the_installed_command(texts, tmp_path, seed):
    """A few cases through a subprocess: what a farm sees (a parser crash could only show here)."""
    import random

    exe = shutil.which("fertility-usd")
    if exe is None:
        pytest.fail("the fertility-usd command is not installed")
    rnd = random.Random(seed)
    muts = [(MUTATIONS[(seed * 5 + k) % len(MUTATIONS)], (rnd.random(), rnd.random(), rnd.random()))
            for k in range(2)]
    text = mutate(texts[SAMPLES[seed % 2]], muts)
    (tmp_path / "in.usda").write_text(text)
    proc = subprocess.run([exe, "groom", str(tmp_path / "in.usda"), "-o", str(tmp_path / "fur.usdc")] + ARGS,
                          capture_output=True, text=True, timeout=300)
    assert "Traceback" not in proc.stderr, proc.stderr
    check_run(str(tmp_path), proc.returncode, proc.stderr, proc.args)


def test_type_error_on_a_large_array(texts, tmp_path):
    """``int[] points = [(x, y, z), ...]``: exit 2, one short line naming the property."""
    exe = shutil.which("fertility-usd")
    if exe is None:
        pytest.fail("the fertility-usd command is not installed")
    (tmp_path / "in.usda").write_text(texts["hand.usda"].replace("point3f[] points", "int[] points", 1))
    proc = subprocess.run([exe, "groom", str(tmp_path / "in.usda"), "-o", str(tmp_path / "fur.usdc")] + ARGS,
                          capture_output=True, text=True, timeout=300)
    check_run(str(tmp_path), proc.returncode, proc.stderr, proc.args)
    line = [x for x in proc.stderr.splitlines() if x.startswith("fertility-usd: error")][0]
    assert proc.returncode == 2 and "</Hand/Skin.points>" in line and len(line) < 600, line[:1000]
