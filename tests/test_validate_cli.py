"""Issue 5: ``fertility-usd validate`` on the command line: exit 1 and the rule for each broken layer,
exit 0 on every layer the tool writes, exit 2 (one line) for a file it cannot read.

The broken layers are those of ``tests/test_validators.py`` (one defect each), saved to disk.
"""

from __future__ import annotations

import os
import shutil
import subprocess

import pytest

from installed import exe  # tests/ is on sys.path under pytest

pytest.importorskip("pxr")

from test_validators import DEFECTS, good_stage  # noqa: E402  (tests/ is on sys.path under pytest)




def run_all(arg_lists, timeout=300):
    """Run several ``fertility-usd`` commands at once; returns CompletedProcess-like tuples."""
    procs = [subprocess.Popen([exe()] + [str(a) for a in args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True) for args in arg_lists]
    out = []
    for p in procs:
        so, se = p.communicate(timeout=timeout)
        out.append((p.returncode, so, se))
    return out


def test_each_broken_layer_fails_with_its_rule(tmp_path):
    paths = []
    for breaker, *_ in DEFECTS:
        stage = good_stage()
        breaker(stage)
        path = tmp_path / f"{breaker.__name__[1:]}.usda"
        stage.GetRootLayer().Export(str(path))
        paths.append(path)
    good = tmp_path / "good.usda"
    stage = good_stage()  # keep the stage alive while its layer is exported
    stage.GetRootLayer().Export(str(good))
    results = run_all([["validate", p, "--no-builtin"] for p in paths] + [["validate", good]])
    for (breaker, rule, prim, needle), path, (rc, so, se) in zip(DEFECTS, paths, results):
        assert rc == 1, (breaker.__name__, rc, so, se)
        lines = [ln for ln in so.splitlines() if ln.startswith("error:")]
        flagged = [ln for ln in lines if f": {rule}: " in ln and prim in ln]
        assert flagged, (breaker.__name__, so)
        assert any(needle in ln for ln in flagged), (breaker.__name__, so)
        assert so.splitlines()[-1].startswith(f"{path}: ") and "error(s)" in so.splitlines()[-1]
        assert "Traceback" not in se
    rc, so, se = results[-1]
    assert rc == 0, so + se
    assert so.splitlines()[-1].endswith(": 0 error(s), 0 other issue(s)") or " 0 error(s)" in so


@pytest.fixture(scope="module")
def written_layers(tmp_path_factory, samples_dir):
    """Layers the tool writes: both samples, .usdc and .usda, cubic and linear, and an --islands run."""
    work = tmp_path_factory.mktemp("written")
    jobs = []
    for name in ("hand.usda", "creature_head.usda"):
        asset = work / name
        shutil.copy(samples_dir / name, asset)
        stem = name.split(".")[0]
        jobs += [["groom", asset, "-o", work / f"{stem}.usdc", "--density", "200", "-q"],
                 ["groom", asset, "-o", work / f"{stem}_linear.usda", "--density", "100", "--curve-type", "linear",
                  "--cvs", "3", "--islands", "nearest", "-q"]]
    for rc, so, se in run_all(jobs):
        assert rc == 0, se
    return sorted(p for p in work.iterdir() if p.suffix in (".usdc", ".usda") and p.name not in
                  ("hand.usda", "creature_head.usda"))


def test_every_layer_the_tool_writes_passes(written_layers):
    assert len(written_layers) == 8  # 4 fur layers + 4 entry layers
    results = run_all([["validate", p] for p in written_layers])
    for path, (rc, so, se) in zip(written_layers, results):
        assert rc == 0, (path, so, se)
        assert " 0 error(s)" in so.splitlines()[-1], (path, so)


@pytest.mark.parametrize("content, fragment", [(None, "no such layer file"), ("not usd {{", "bad.usda")])
def test_unreadable_layer_is_a_one_line_error(tmp_path, content, fragment):
    path = tmp_path / ("missing.usda" if content is None else "bad.usda")
    if content is not None:
        path.write_text(content)
    (rc, so, se), = run_all([["validate", path]])
    assert rc == 2, so + se
    lines = [ln for ln in se.splitlines() if ln.startswith("fertility-usd: error")]
    assert len(lines) == 1 and fragment in lines[0], se
    assert "Traceback" not in se
    assert os.path.basename(str(path)) in lines[0]
