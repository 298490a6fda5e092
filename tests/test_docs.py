"""The README's and docs/environment.md's Python examples run as written."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _blocks(name: str) -> list[str]:
    return re.findall(r"```python\n(.*?)```", (ROOT / name).read_text(encoding="utf-8"), flags=re.S)


EXAMPLES = [(name, i, code) for name in ("README.md", "docs/environment.md")
            for i, code in enumerate(_blocks(name))]


def test_the_docs_have_examples():
    assert len(_blocks("docs/environment.md")) >= 5 and len(_blocks("README.md")) >= 2


@pytest.mark.parametrize("name,index,code", EXAMPLES, ids=[f"{n}[{i}]" for n, i, _ in EXAMPLES])
def test_example_runs_as_written(name, index, code, tmp_path):
    env = {**os.environ, "SB3_LOGDIR": str(tmp_path / "sb3"), "MPLBACKEND": "Agg",
           "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]


def test_one_copy_of_the_environment_guide():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    section = readme[readme.index("## The environment"):readme.index("## The paper's planner")]
    assert "docs/environment.md" in section and "```" not in section
    guide = (ROOT / "docs/environment.md").read_text(encoding="utf-8")

    def prose(text: str) -> set[str]:
        text = re.sub(r"```.*?```", "", text, flags=re.S)
        return {line.strip() for line in text.splitlines() if len(line.strip()) > 40}

    assert prose(guide) & prose(readme) == set()
