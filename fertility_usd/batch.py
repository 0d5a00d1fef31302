"""Batch mode: groom many assets, each in its own subprocess, so one bad asset cannot take the batch down.

    fertility-usd batch assets/ --out-dir fur/ --timeout 600 --jobs 4 --density 2000
    fertility-usd batch list.txt --out-dir fur/

``LIST_OR_DIR`` is a folder (every ``.usd``/``.usda``/``.usdc``/``.usdz`` file in it, sorted;
``*.entry.usda`` layers written by fertility-usd are left out), a text file with one asset path
per line (relative to the list's folder; blank lines and ``#`` comments skipped), or one USD file.
Asset ``<stem>.<ext>`` is groomed to ``<out-dir>/<stem>.usdc`` (and its entry layer).

Every asset's groom is planned before its work and refused on its share of the memory budget
(``--max-memory``, else the machine's, split evenly over ``--jobs``): the asset's line says so
(``error``) and the next asset runs.

Every asset runs ``python -m fertility_usd groom`` in a child process with a timeout: a crash in
USD's text parser (a segfault on a hostile file), a hang or a run out of memory ends that child
only. A child over its time is killed; its partial temporary files are removed by the next run
to the same target (``usd.write.remove_stale_temps``), never a complete output replaced by a
broken one.

One summary line per asset on stdout, as it finishes::

    ok       hand.usda -> fur/hand.usdc (1.2 s)
    error    bad.usda: /Hand/Skin: face 12 uses point index 9001, but the mesh has 500 points
    crashed  evil.usda: killed by signal SIGSEGV
    timeout  huge.usda: still running after 600 s (killed)

then a total line. Exit 0 when every asset was groomed, 2 when any was not.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

from fertility_usd.errors import UsageError

USD_SUFFIXES = (".usd", ".usda", ".usdc", ".usdz")



@dataclass
class AssetResult:
    asset: str
    output: str
    status: str          # "ok" | "error" | "crashed" | "timeout"
    seconds: float
    message: str = ""
    returncode: int | None = None

    def line(self) -> str:
        name = os.path.basename(self.asset)
        if self.status == "ok":
            return f"ok       {name} -> {self.output} ({self.seconds:.1f} s)"
        return f"{self.status:<8} {name}: {self.message}"


def list_assets(list_or_dir) -> list[str]:
    """The asset paths named by ``list_or_dir`` (see the module doc), absolute."""
    path = os.fspath(list_or_dir)
    if os.path.isdir(path):
        names = sorted(n for n in os.listdir(path)
                       if n.lower().endswith(USD_SUFFIXES) and not n.endswith(".entry.usda")
                       and not n.startswith("."))
        assets = [os.path.join(path, n) for n in names if os.path.isfile(os.path.join(path, n))]
        if not assets:
            raise UsageError(f"{path}: the folder holds no .usd, .usda, .usdc or .usdz file")
        return [os.path.abspath(a) for a in assets]
    if not os.path.exists(path):
        raise UsageError(f"{path}: no such asset list or folder")
    if path.lower().endswith(USD_SUFFIXES):
        return [os.path.abspath(path)]
    base = os.path.dirname(os.path.abspath(path))
    try:
        with open(path, encoding="utf-8") as fh:
            lines = fh.read().splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise UsageError(f"{path}: cannot read the asset list ({exc})") from None
    assets = []
    for line in lines:
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        assets.append(os.path.abspath(os.path.join(base, os.path.expanduser(line))))
    if not assets:
        raise UsageError(f"{path}: the asset list names no asset")
    return assets


def output_for(asset: str, out_dir: str) -> str:
    return os.path.join(out_dir, os.path.splitext(os.path.basename(asset))[0] + ".usdc")


def _last_error_line(stderr: str) -> str:
    lines = [ln for ln in stderr.splitlines() if ln.startswith("fertility-usd: error:")]
    if lines:
        return lines[-1][len("fertility-usd: error:"):].strip()
    tail = [ln.strip() for ln in stderr.splitlines() if ln.strip()]
    return tail[-1][:300] if tail else "(no message)"


def _signal_name(num: int) -> str:
    try:
        return signal.Signals(num).name
    except ValueError:
        return f"signal {num}"


def groom_one(asset: str, output: str, groom_args: list[str], timeout: float | None,
              command: list[str] | None = None) -> AssetResult:
    """Groom one asset in a child process; never raises for what the child does."""
    cmd = list(command or [sys.executable, "-m", "fertility_usd", "groom"]) + [asset, "-o", output, "-q"] + groom_args
    t0 = time.perf_counter()
    try:
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                                errors="replace", start_new_session=True)
    except OSError as exc:
        return AssetResult(asset, output, "crashed", 0.0, f"could not start the groom process ({exc})")
    try:
        _, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        _kill_group(proc)
        proc.communicate()
        return AssetResult(asset, output, "timeout", time.perf_counter() - t0,
                           f"still running after {timeout:g} s (killed)")
    seconds = time.perf_counter() - t0
    rc = proc.returncode
    if rc == 0:
        return AssetResult(asset, output, "ok", seconds, returncode=rc)
    if rc < 0:
        return AssetResult(asset, output, "crashed", seconds, f"killed by signal {_signal_name(-rc)}", rc)
    if rc == 2:
        return AssetResult(asset, output, "error", seconds, _last_error_line(err), rc)
    return AssetResult(asset, output, "crashed", seconds, f"exit {rc}: {_last_error_line(err)}", rc)


def _kill_group(proc):
    try:
        os.killpg(proc.pid, signal.SIGKILL)  # the child and anything it started
    except (ProcessLookupError, PermissionError, OSError):
        try:
            proc.kill()
        except ProcessLookupError:
            pass


def run_batch(list_or_dir, out_dir, *, timeout=None, jobs=1, groom_args=(), stream=None,
              command=None) -> list[AssetResult]:
    """Groom every asset of ``list_or_dir`` into ``out_dir``; one line per asset on ``stream``.

    ``command`` replaces ``[python, -m, fertility_usd, groom]`` (tests use it to stand in a
    crashing child). Returns the results in input order.
    """
    stream = sys.stdout if stream is None else stream
    if timeout is not None and not (timeout > 0):
        raise UsageError(f"--timeout must be > 0 seconds; got {timeout}")
    if jobs is None or int(jobs) < 1:
        raise UsageError(f"--jobs must be >= 1; got {jobs}")
    out_dir = os.path.abspath(os.fspath(out_dir))
    if not os.path.isdir(out_dir):
        raise UsageError(f"--out-dir {out_dir} does not exist")
    if not os.access(out_dir, os.W_OK | os.X_OK):
        raise UsageError(f"--out-dir {out_dir} is read-only")
    assets = list_assets(list_or_dir)
    outputs = {}
    for a in assets:
        out = output_for(a, out_dir)
        if out in outputs:
            raise UsageError(f"{a} and {outputs[out]} would both write {out}; rename one or split the batch")
        outputs[out] = a
    lock = threading.Lock()

    def one(asset):
        r = groom_one(asset, output_for(asset, out_dir), list(groom_args), timeout, command)
        with lock:
            print(r.line(), file=stream, flush=True)
        return r

    with ThreadPoolExecutor(max_workers=int(jobs)) as pool:
        results = list(pool.map(one, assets))
    failed = [r for r in results if r.status != "ok"]
    counts = {s: sum(r.status == s for r in results) for s in ("ok", "error", "crashed", "timeout")}
    print(f"batch: {len(results)} asset(s): " + ", ".join(f"{n} {s}" for s, n in counts.items() if n or s == "ok")
          + (f"; failed: {', '.join(os.path.basename(r.asset) for r in failed)}" if failed else ""),
          file=stream, flush=True)
    return results


def groom_args_from(namespace) -> list[str]:
    """The pass-through groom flags of a parsed ``batch`` command line (those ``add_parser`` added
    with ``options.add_override_options``: the groom's own list, so none can be missed)."""
    out = []
    for action in namespace.pass_through:
        value = getattr(namespace, action.dest, None)
        if value is None:
            continue
        values = value if isinstance(value, list) else [value]
        out += [action.option_strings[0], *(str(v) for v in values)]
    return out


def add_parser(sub):
    """The ``batch`` subcommand (called by ``cli._parser``)."""
    b = sub.add_parser("batch", help="groom many assets, each in its own process with a timeout")
    b.add_argument("assets", metavar="LIST_OR_DIR", help="a folder of USD files, a text list of paths, or one file")
    b.add_argument("--out-dir", required=True, help="folder for the fur layers (<stem>.usdc + entry layers)")
    b.add_argument("--timeout", type=float, metavar="S", help="seconds per asset before its process is killed")
    b.add_argument("--jobs", type=int, default=1, metavar="N", help="assets groomed at once (default 1)")
    from fertility_usd.options import add_memory_option, add_output_option, add_override_options

    actions = add_override_options(b, suffix="; passed to every groom")  # the groom's types and choices
    add_memory_option(b, "the assets groomed at once (split evenly over --jobs; each asset is planned and "
                         "refused on its share)")
    add_output_option(b)
    b.set_defaults(pass_through=actions)
    return b


def memory_args(max_memory, jobs) -> list[str]:
    """``--max-memory`` for every asset's groom: its share of the budget when ``jobs`` run at once.

    With one job and no ``--max-memory`` each child finds its own budget (the same machine and
    container), so nothing is passed.
    """
    from fertility_usd import plan

    jobs = max(int(jobs or 1), 1)
    if max_memory is None and jobs == 1:
        return []
    budget = plan.memory_budget(max_memory)
    return ["--max-memory", str(max(budget.bytes // jobs, 1))]


def cmd_batch(a) -> int:
    from fertility_usd.pipeline import check_overrides

    check_overrides(density=a.density, cvs=a.cvs, hairs_per_part=a.hairs_per_part)  # once, before any asset is started
    results = run_batch(a.assets, a.out_dir, timeout=a.timeout, jobs=a.jobs,
                        groom_args=groom_args_from(a) + memory_args(a.max_memory, a.jobs)
                        + (["--max-output", str(a.max_output)] if a.max_output is not None else []))
    return 0 if all(r.status == "ok" for r in results) else 2
