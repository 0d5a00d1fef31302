"""Progress and log lines for long jobs: a bar on a terminal, timestamped lines on a farm.

    log = Logger(sys.stderr)                  # text; a bar when stderr is a terminal
    log = Logger(sys.stderr, fmt="json")      # one JSON object per line, for log collectors
    log("groom 'Fur': skin /Creature/Skin")   # an info line
    log.debug("..."), log.warning("...")
    log.begin(6, "groom")                     # a job of 6 steps
    log.step_done("weights", 0.12)            # one step finished (bar moves / a line is logged)
    log.end()

A :class:`Logger` is callable like a ``print`` to stderr, so code that takes a ``log(msg)``
callback takes it as is. Levels: ``quiet`` shows warnings and errors only, the default shows
info, ``verbose`` adds debug lines (every finished step with its time).

Output formats
--------------
text, terminal (``stream.isatty()``): ``fertility-usd: <message>`` lines; during a job a bar
    ``[#######.........] 3/6 weights 0.12s`` redrawn in place on the last line.
text, not a terminal: ``2024-05-01T12:00:00.123Z fertility-usd: <level>: <message>``; steps are
    logged as ``step 3/6 weights done in 0.120s`` at info level (a farm log shows progress).
json: one object a line, keys ``time`` (ISO 8601 UTC), ``level``, ``message``, and for steps
    ``event = "step"``, ``step``, ``index``, ``total``, ``seconds``.
"""

from __future__ import annotations

import json
import sys
import time as _time

__all__ = ["Logger", "step_timings", "null_logger"]

LEVELS = {"debug": 10, "info": 20, "warning": 30, "error": 40}


def _now_iso() -> str:
    t = _time.time()
    return _time.strftime("%Y-%m-%dT%H:%M:%S", _time.gmtime(t)) + f".{int(t % 1 * 1000):03d}Z"


class Logger:
    """Log lines and step progress on ``stream`` (see the module docstring)."""

    def __init__(self, stream=sys.stderr, *, quiet=False, verbose=False, fmt="text", bar=None, width=28):
        if fmt not in ("text", "json"):
            raise ValueError(f"log format must be 'text' or 'json'; got {fmt!r}")
        self.stream = stream
        self.fmt = fmt
        self.level = LEVELS["warning"] if quiet else LEVELS["debug"] if verbose else LEVELS["info"]
        if bar is None:
            bar = fmt == "text" and stream is not None and _isatty(stream)
        self.bar = bool(bar) and not quiet
        self.width = width
        self.total = 0
        self.index = 0
        self.job = ""
        self._bar_shown = False
        self._t0 = _time.perf_counter()

    # ---- lines
    def __call__(self, msg):
        self.log("info", msg)

    def debug(self, msg):
        self.log("debug", msg)

    def info(self, msg):
        self.log("info", msg)

    def warning(self, msg):
        self.log("warning", msg)

    def error(self, msg):
        self.log("error", msg)

    def enabled(self, level) -> bool:
        return self.stream is not None and LEVELS[level] >= self.level

    def log(self, level, msg, **fields):
        if not self.enabled(level):
            return
        if self.fmt == "json":
            rec = {"time": _now_iso(), "level": level, "message": str(msg), **fields}
            self._write(json.dumps(rec, sort_keys=True, default=str) + "\n")
            return
        if self.bar:
            self._clear_bar()
            self._write(f"fertility-usd: {'' if level == 'info' else level + ': '}{msg}\n")
            self._draw_bar()
        else:
            self._write(f"{_now_iso()} fertility-usd: {level}: {msg}\n")

    # ---- steps
    def begin(self, total: int, job: str = ""):
        """Start a job of ``total`` steps (more steps than announced just extend the bar)."""
        self.total, self.index, self.job = int(total), 0, job
        self._t0 = _time.perf_counter()
        if self.bar:
            self._draw_bar("")

    def step_done(self, name: str, seconds: float | None = None):
        self.index += 1
        self.total = max(self.total, self.index)
        secs = float(seconds) if seconds is not None else None
        if self.fmt == "json":
            if self.enabled("info"):
                self.log("info", f"step {name} done", event="step", step=name, index=self.index,
                         total=self.total, seconds=None if secs is None else round(secs, 4))
            return
        if self.bar:
            self._draw_bar(name + ("" if secs is None else f" {secs:.2f}s"))
            if self.enabled("debug"):
                self.log("debug", f"step {self.index}/{self.total} {name} done"
                         + ("" if secs is None else f" in {secs:.3f}s"))
            return
        self.log("info", f"step {self.index}/{self.total} {name} done" + ("" if secs is None else f" in {secs:.3f}s"))

    def end(self):
        if self.bar and self._bar_shown:
            self._clear_bar()
        self.total = self.index = 0

    # ---- terminal bar
    def _bar_text(self, label):
        n = max(self.total, 1)
        fill = int(round(self.width * min(self.index, n) / n))
        return f"[{'#' * fill}{'.' * (self.width - fill)}] {self.index}/{n} {self.job + ': ' if self.job else ''}{label}"

    def _draw_bar(self, label=None):
        if not self.bar or self.total <= 0:
            return
        if label is None:
            label = getattr(self, "_label", "")
        self._label = label
        self._write("\r\x1b[2K" + self._bar_text(label))
        self._bar_shown = True

    def _clear_bar(self):
        if self._bar_shown:
            self._write("\r\x1b[2K")
            self._bar_shown = False

    def _write(self, text):
        try:
            self.stream.write(text)
            self.stream.flush()
        except (OSError, ValueError):  # a closed pipe must not fail the job
            pass


def _isatty(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


def null_logger() -> Logger:
    return Logger(None, quiet=True, bar=False)


class _StepTimings(dict):
    """A timings dict that tells the logger each time a step's seconds are stored."""

    def __init__(self, log):
        super().__init__()
        self._log = log

    def __setitem__(self, key, value):
        super().__setitem__(key, value)
        self._log.step_done(str(key), value)


def step_timings(log):
    """``{}`` for the step timings of a job; with a :class:`Logger`, each stored step is reported."""
    return _StepTimings(log) if isinstance(log, Logger) else {}
