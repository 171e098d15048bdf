"""The documentation: the API reference covers pvtol.__all__, and the README's links and figure exist.

`make docs` builds docs/ with Sphinx (warnings as errors); these checks need no Sphinx.
"""

import re
from pathlib import Path

import pvtol

ROOT = Path(__file__).resolve().parents[1]
DIRECTIVE = re.compile(r"^\.\. auto(?:function|class|exception):: pvtol\.(\w+)\s*$", re.M)


def test_api_reference_documents_every_public_name_once():
    """docs/api.md has one autodoc directive per name of pvtol.__all__, as pvtol.<name>, and no other."""
    names = DIRECTIVE.findall((ROOT / "docs" / "api.md").read_text(encoding="utf-8"))
    missing = sorted(set(pvtol.__all__) - set(names))
    extra = sorted(set(names) - set(pvtol.__all__))
    twice = sorted({n for n in names if names.count(n) > 1})
    assert not (missing or extra or twice), f"docs/api.md: missing {missing}, not in __all__ {extra}, twice {twice}"


def _local_links(path):
    """The relative targets of a Markdown file's links and images (no URLs, no in-page anchors)."""
    text = path.read_text(encoding="utf-8")
    for target in re.findall(r"\]\(([^)\s]+)\)", text):
        if not re.match(r"[a-z]+:", target) and not target.startswith("#"):
            yield target.split("#", 1)[0]


def test_readme_links_and_figures_exist():
    """Every file the README links to or shows is in the repository."""
    targets = list(_local_links(ROOT / "README.md"))
    assert any(t.endswith(".png") for t in targets), "the README shows no figure"
    missing = [t for t in targets if not (ROOT / t).is_file()]
    assert not missing, f"README.md links to missing files: {missing}"


def test_docs_pages_link_to_existing_files():
    """Every relative link and image of the docs/ pages names an existing file."""
    missing = [
        (page.name, t)
        for page in sorted((ROOT / "docs").glob("*.md"))
        for t in _local_links(page)
        if not (page.parent / t).is_file()
    ]
    assert not missing, f"docs/ links to missing files: {missing}"


def test_readme_carries_no_commit_hashes():
    """The README is for users: no commit hashes (bench history lives in git and docs/performance.md)."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    hashes = [w for w in re.findall(r"\b[0-9a-f]{7,40}\b", text) if re.search(r"\d", w) and re.search(r"[a-f]", w)]
    assert not hashes, f"README.md names commits: {hashes}"
