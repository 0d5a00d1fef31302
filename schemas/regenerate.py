"""Regenerate the codeless schema files from ``schema.usda``.

Usage (from the repository root)::

    python schemas/regenerate.py            # rewrites schemas/generatedSchema.usda + plugInfo.json
    python schemas/regenerate.py OUT_DIR    # writes the two files into OUT_DIR instead

Runs ``usdGenSchema`` (shipped inside usd-core as ``pxr/Usd/usdGenSchema.py``; it needs
``jinja2``) into a fresh temporary folder, so the result never depends on files already in the
output folder (usdGenSchema otherwise merges with an existing plugInfo.json). It then fills the
``@PLUG_INFO_...@`` placeholders that a CMake build would normally replace, so the folder is a
loadable resource plugin as is, and copies the two files to the output folder.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
OUTPUTS = ("generatedSchema.usda", "plugInfo.json")

# Placeholder -> value. The plugin is a pure resource plugin that lives in the same folder as
# its plugInfo.json: no library, resources in ".", root ".".
PLACEHOLDERS = {
    "@PLUG_INFO_LIBRARY_PATH@": "",
    "@PLUG_INFO_RESOURCE_PATH@": ".",
    "@PLUG_INFO_ROOT@": ".",
    "@PLUG_INFO_TYPE@": "resource",
}


def usd_gen_schema_script() -> Path:
    """Path of usdGenSchema.py inside the installed usd-core."""
    import pxr

    path = Path(pxr.__file__).resolve().parent / "Usd" / "usdGenSchema.py"
    if not path.is_file():
        raise FileNotFoundError(f"usdGenSchema.py not found at {path}: is usd-core installed?")
    return path


def fill_placeholders(text: str) -> str:
    """The deterministic post-processing step applied to the generated plugInfo.json."""
    for key, value in PLACEHOLDERS.items():
        text = text.replace(key, value)
    return text


def regenerate(out_dir: str | os.PathLike, schema: str | os.PathLike = HERE / "schema.usda") -> list[Path]:
    """Generate ``generatedSchema.usda`` and ``plugInfo.json`` from ``schema`` into ``out_dir``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    script = usd_gen_schema_script()
    with tempfile.TemporaryDirectory(prefix="fertility_schema_") as tmp:
        # usdGenSchema resolves the schema's sublayers (usd/schema.usda) through the plugins of
        # the running usd-core, and prints a banner and build-setup warnings: keep them quiet.
        proc = subprocess.run(
            [sys.executable, str(script), "--quiet", str(Path(schema).resolve()), tmp],
            capture_output=True, text=True, cwd=tmp,
        )
        if proc.returncode != 0 or not all((Path(tmp) / name).is_file() for name in OUTPUTS):
            raise RuntimeError(
                f"usdGenSchema failed (exit {proc.returncode}):\n{proc.stdout}\n{proc.stderr}")
        written = []
        for name in OUTPUTS:
            text = (Path(tmp) / name).read_text(encoding="utf-8")
            if name == "plugInfo.json":
                text = fill_placeholders(text)
                if "@PLUG_INFO_" in text:
                    raise RuntimeError(f"unfilled placeholder left in plugInfo.json:\n{text}")
            target = out_dir / name
            with open(target, "w", encoding="utf-8", newline="\n") as fh:
                fh.write(text)
            written.append(target)
    return written


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    out = Path(argv[0]) if argv else HERE
    for path in regenerate(out):
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
