"""README.md's examples run as written: every ``bash`` and ``python`` block after the set-up,
in one folder, in order, except those whose first line says they need the user's files."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NEEDS_FILES = "# needs your files"


def readme_blocks(text: str) -> list[tuple[str, str]]:
    """``(language, code)`` of the README's fenced ``bash`` / ``python`` blocks after "## Set-up"'s."""
    blocks = re.findall(r"```(bash|python)\n(.*?)```", text, re.S)
    setup = [i for i, (_, code) in enumerate(blocks) if "crossdomain demo" in code and "pytest" in code]
    assert setup, "README.md has no block with the two set-up commands"
    return blocks[setup[0] + 1:]


def runnable(blocks: list[tuple[str, str]]) -> list[tuple[str, str]]:
    return [(lang, code) for lang, code in blocks if not code.lstrip().startswith(NEEDS_FILES)]


def test_the_readme_blocks_are_found():
    blocks = readme_blocks((ROOT / "README.md").read_text())
    run = runnable(blocks)
    assert len(run) >= 3 and len(blocks) > len(run)
    assert any("crossdomain lanes" in code for _, code in run)


@pytest.mark.parametrize("only", ["all"])
def test_readme_examples_run_as_written(tmp_path, only):
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}"}
    for lang, code in runnable(readme_blocks((ROOT / "README.md").read_text())):
        cmd = ["bash", "-euo", "pipefail", "-c", code] if lang == "bash" else [sys.executable, "-c", code]
        done = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True)
        assert done.returncode == 0, f"README block failed:\n{code}\n--- stderr ---\n{done.stderr[-3000:]}"
    assert (tmp_path / "demo" / "labelled.las").is_file()
    assert (tmp_path / "lanes" / "lanes.geojson").is_file()
