"""The README is a front page and the docs say each thing once: the Python examples of the
README and of the guides run as written, the headline table is the one ``results/`` gives,
no prose is shared between the README and the pages it links, and every relative link
points to a file."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
RUN_EXAMPLES = ("README.md", "docs/environment.md", "docs/simulator.md", "docs/planner.md")
"""The files whose every ``python`` block runs in a fresh process (docs/sysid.md's runs in
tests/test_sysid.py)."""
LINK = re.compile(r"\]\(([^)\s]+)\)")


def _text(name: str) -> str:
    return (ROOT / name).read_text(encoding="utf-8")


def _blocks(name: str) -> list[str]:
    return re.findall(r"```python\n(.*?)```", _text(name), flags=re.S)


def _without_code(text: str) -> str:
    return re.sub(r"```.*?```", "", text, flags=re.S)


def _links(name: str) -> list[str]:
    return LINK.findall(_without_code(_text(name)))


def _readme_docs() -> list[str]:
    """The docs/*.md pages the README links."""
    return sorted({link.split("#")[0] for link in _links("README.md")
                   if re.fullmatch(r"docs/[^/]+\.md(#.*)?", link)})


EXAMPLES = [(name, i, code) for name in RUN_EXAMPLES for i, code in enumerate(_blocks(name))]


def test_the_docs_have_examples():
    counts = {name: len(_blocks(name)) for name in RUN_EXAMPLES}
    assert counts["README.md"] >= 1 and counts["docs/environment.md"] >= 5, counts
    assert counts["docs/simulator.md"] >= 2 and counts["docs/planner.md"] >= 1, counts


@pytest.mark.parametrize("name,index,code", EXAMPLES, ids=[f"{n}[{i}]" for n, i, _ in EXAMPLES])
def test_example_runs_as_written(name, index, code, tmp_path):
    env = {**os.environ, "SB3_LOGDIR": str(tmp_path / "sb3"), "MPLBACKEND": "Agg",
           "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]


def test_the_readme_is_a_front_page():
    readme = _text("README.md")
    assert len(readme.splitlines()) <= 200, "the README is a front page: move sections into docs/"
    for marker in ("<!-- main-command -->", "<!-- test-command -->", "<!-- first-run -->",
                   "<!-- headline:start -->", "<!-- headline:end -->"):
        assert readme.count(marker) == 1, marker
    assert set(_readme_docs()) == {p.relative_to(ROOT).as_posix() for p in (ROOT / "docs").glob("*.md")}


def test_the_headline_table_is_current():
    out = subprocess.run([sys.executable, str(ROOT / "scripts" / "headline.py"), "--check"], cwd=ROOT,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr


@pytest.mark.parametrize("page", _readme_docs())
def test_one_copy_of_each_page(page):
    """A page the README links says its things there only: no line of prose in both."""

    def prose(text: str) -> set[str]:
        return {line.strip() for line in _without_code(text).splitlines() if len(line.strip()) > 40}

    assert prose(_text(page)) & prose(_text("README.md")) == set()


def _anchors(path: Path) -> set[str]:
    """GitHub's anchors of a markdown file's headings."""
    heads = re.findall(r"^#+ (.*)$", _without_code(path.read_text(encoding="utf-8")), flags=re.M)
    return {re.sub(r"[^\w\- ]", "", h.strip().lower()).replace(" ", "-") for h in heads}


DOC_FILES = ["README.md"] + sorted(p.relative_to(ROOT).as_posix() for p in (ROOT / "docs").glob("*.md"))


@pytest.mark.parametrize("name", DOC_FILES)
def test_relative_links_resolve(name):
    base = (ROOT / name).parent
    broken = []
    for link in _links(name):
        if re.match(r"(https?|mailto):", link) or link.startswith("#"):
            continue
        target, _, anchor = link.partition("#")
        path = (base / target).resolve()
        if not path.exists() or (anchor and path.suffix == ".md" and anchor not in _anchors(path)):
            broken.append(link)
    assert broken == [], f"{name}: links to nothing: {broken}"


def test_the_paper_corrections_page_is_current():
    sys.path.insert(0, str(ROOT / "scripts"))
    from paper import readings

    assert (ROOT / "docs" / "paper_corrections.md").read_text() == readings.corrections_markdown()
