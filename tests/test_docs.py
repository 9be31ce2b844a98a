"""The docs as a reader meets them: every page small, every link inside the repository and
resolving, and the API reference (mkdocs + mkdocstrings, ``mkdocs.yml``) building with
warnings as errors."""

import re
import shutil
import subprocess
import sys
from pathlib import Path
from urllib.parse import unquote

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
PAGES = [ROOT / "README.md", *sorted(DOCS.rglob("*.md"))]
MAX_PAGE = 10 * 1024
#: inline links and images ``[text](target)`` (not inside code spans) and reference definitions
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)|^\s*\[[^\]]+\]:\s*(\S+)", re.M)
FORBIDDEN = ("../shared", "DESIGN.md", "REFERENCES.md")


def strip_code(text: str) -> str:
    """``text`` without fenced blocks and inline code (links there are not links)."""
    text = re.sub(r"^```.*?^```", "", text, flags=re.S | re.M)
    return re.sub(r"`[^`\n]*`", "", text)


def links(page: Path) -> list[str]:
    return [a or b for a, b in LINK.findall(strip_code(page.read_text()))]


def anchors(page: Path) -> set[str]:
    """The heading anchors of a Markdown page, as mkdocs (and GitHub) write them."""
    out = set()
    text = re.sub(r"^```.*?^```", "", page.read_text(), flags=re.S | re.M)
    for line in text.splitlines():
        if line.startswith("#"):
            title = line.lstrip("#").strip().lower()
            slug = re.sub(r"[^\w\- ]", "", title).strip().replace(" ", "-")
            out.add(slug)
    return out


@pytest.mark.parametrize("page", PAGES, ids=[str(p.relative_to(ROOT)) for p in PAGES])
def test_every_doc_page_is_at_most_10_kb(page):
    assert page.stat().st_size <= MAX_PAGE, (
        f"{page.relative_to(ROOT)} is {page.stat().st_size} bytes: split it (<= {MAX_PAGE})")


@pytest.mark.parametrize("page", PAGES, ids=[str(p.relative_to(ROOT)) for p in PAGES])
def test_every_link_resolves_inside_the_repository(page):
    text = page.read_text()
    for name in FORBIDDEN:
        assert name not in text, f"{page.relative_to(ROOT)} names {name}, which is not shipped"
    for target in links(page):
        assert "://" not in target and not target.startswith(("mailto:", "//", "/")), (
            f"{page.relative_to(ROOT)} links outside the repository: {target}")
        path, _, anchor = unquote(target).partition("#")
        resolved = (page.parent / path).resolve() if path else page
        assert resolved.is_relative_to(ROOT), f"{page.relative_to(ROOT)}: {target} leaves the repo"
        assert resolved.exists(), f"{page.relative_to(ROOT)}: broken link {target}"
        if anchor and resolved.suffix == ".md":
            assert anchor in anchors(resolved), (
                f"{page.relative_to(ROOT)}: {target}: no heading #{anchor} in {resolved.name}")


def test_the_link_checker_sees_links_and_ignores_code():
    page = DOCS / "index.md"
    found = links(page)
    assert "car.md" in found and "api/lopal.md" in found
    assert links_of("see `[x](http://a.b)` and\n```\n[y](../shared/z)\n```\n[ok](car.md)") == ["car.md"]


def links_of(text: str) -> list[str]:
    return [a or b for a, b in LINK.findall(strip_code(text))]


def test_every_docs_page_is_in_the_mkdocs_nav():
    config = (ROOT / "mkdocs.yml").read_text()
    for page in sorted(DOCS.rglob("*.md")):
        assert str(page.relative_to(DOCS)) in config, f"{page.relative_to(ROOT)} is not in mkdocs.yml"


def test_api_reference_builds_with_warnings_as_errors(tmp_path):
    pytest.importorskip("mkdocstrings_handlers.python")
    mkdocs = shutil.which("mkdocs")
    command = [mkdocs] if mkdocs else [sys.executable, "-m", "mkdocs"]
    out = subprocess.run([*command, "build", "--strict", "--site-dir", str(tmp_path / "site")],
                         cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-4000:]
    site = tmp_path / "site"
    for api in ("lopal", "lopal_envs", "lopal_baselines"):
        html = (site / "api" / api / "index.html").read_text()
        assert f"{api}." in html  # the modules' documentation is there
    assert "fit_trajectory_model" in (site / "api" / "lopal" / "index.html").read_text()
