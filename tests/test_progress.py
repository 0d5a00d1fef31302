"""progress.Logger: levels, timestamped lines, JSON lines, the terminal bar; groom's log options."""

from __future__ import annotations

import io
import json
import re
import subprocess
import sys

from fertility_usd.progress import Logger, step_timings


class TTY(io.StringIO):
    def isatty(self):
        return True


def test_plain_lines_are_timestamped():
    s = io.StringIO()
    log = Logger(s)
    assert not log.bar
    log("hello")
    log.debug("hidden")
    log.begin(2, "job")
    log.step_done("read", 0.5)
    log.end()
    lines = s.getvalue().splitlines()
    assert len(lines) == 2
    stamp = r"^\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\.\d{3}Z fertility-usd: info: "
    assert re.match(stamp + "hello$", lines[0])
    assert re.match(stamp + r"step 1/2 read done in 0\.500s$", lines[1])


def test_levels():
    s = io.StringIO()
    log = Logger(s, quiet=True)
    log("info")
    log.step_done("x", 1)
    log.warning("careful")
    assert s.getvalue().count("\n") == 1 and "warning: careful" in s.getvalue()
    s = io.StringIO()
    Logger(s, verbose=True).debug("dbg")
    assert "debug: dbg" in s.getvalue()


def test_json_lines():
    s = io.StringIO()
    log = Logger(s, fmt="json")
    log("a message")
    log.begin(3)
    log.step_done("weights", 0.25)
    recs = [json.loads(line) for line in s.getvalue().splitlines()]
    assert recs[0]["message"] == "a message" and recs[0]["level"] == "info" and recs[0]["time"].endswith("Z")
    assert recs[1]["event"] == "step" and recs[1]["step"] == "weights" and recs[1]["index"] == 1
    assert recs[1]["total"] == 3 and recs[1]["seconds"] == 0.25


def test_bar_on_a_terminal():
    s = TTY()
    log = Logger(s)
    assert log.bar
    log.begin(4, "groom")
    log.step_done("read", 0.1)
    log("a line between")
    log.step_done("style_mesh", 0.2)
    log.end()
    out = s.getvalue()
    assert "\r" in out and "[" in out and "2/4 groom: style_mesh" in out
    assert "fertility-usd: a line between\n" in out
    assert out.endswith("\r\x1b[2K")  # the bar is cleared at the end


def test_step_timings_reports_each_step():
    s = io.StringIO()
    log = Logger(s)
    log.begin(2)
    t = step_timings(log)
    t["read"] = 0.1
    t["weights"] = 0.2
    assert dict(t) == {"read": 0.1, "weights": 0.2}
    assert s.getvalue().count("done in") == 2
    assert type(step_timings(print)) is dict


def test_groom_log_format_json(samples_dir, tmp_path):
    p = subprocess.run([sys.executable, "-m", "fertility_usd", "groom", str(samples_dir / "hand.usda"), "-o",
                        str(tmp_path / "f.usdc"), "--log-format", "json"], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    recs = [json.loads(line) for line in p.stderr.splitlines()]
    steps = [r["step"] for r in recs if r.get("event") == "step"]
    assert steps == ["read", "style_mesh", "roots", "weights", "gops", "write"]
    assert any("hairs x" in r["message"] for r in recs)
    q = subprocess.run([sys.executable, "-m", "fertility_usd", "groom", str(samples_dir / "hand.usda"), "-o",
                        str(tmp_path / "g.usdc"), "--quiet"], capture_output=True, text=True)
    assert q.returncode == 0 and q.stderr == ""
