"""No Markdown, Python, YAML, TOML or text file of the repository refers to a path outside it.

A clone has nothing but the repository: a fact it relies on must be stated in its own docs
(docs/model.md, docs/errata.md, docs/environment.md, the package docs) and cited by relative link
or repository path. Checked: references to the notes folder beside the project, absolute paths
into someone's machine (/work/..., /home/..., /root/...), names of note files that do not exist in
the repository, and Markdown links whose target leaves the repository or does not exist.
"""
from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
_NOTES = "shared"
FORBIDDEN = [
    (re.compile(r"\.\./" + _NOTES + r"\b"), "a path into the notes folder beside the repository"),
    (re.compile(r"(?<![\w.])/(?:work|home|root|Users|mnt)/[\w.+-]+"),
     "an absolute path on someone's machine"),
    (re.compile(r"\bERRATA\b"), "the old notes' errata: cite docs/errata.md#eN instead"),
]
_MD_NAME = re.compile(r"(?<![\w/.-])([A-Z][A-Z0-9_]+\.md)\b")  # PARAMETERS.md-style note names
_MD_LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
_ANCHOR = re.compile(r'<a id="([\w-]+)"></a>')


def _files(*suffixes: str) -> list[Path]:
    try:
        out = subprocess.run(["git", "ls-files", "-z"], cwd=REPO, capture_output=True, text=True,
                             check=True).stdout
        paths = [REPO / p for p in out.split("\0") if p]
    except (OSError, subprocess.CalledProcessError):  # not a git checkout
        ignored = {".git", ".venv", "build", "install", "log", "runs", "results"}
        paths = [p for p in REPO.rglob("*") if not ignored & set(p.relative_to(REPO).parts)]
    return sorted(p for p in paths if p.suffix in suffixes and p.is_file())


# Every text file we write, except this checker (its patterns would match themselves).
SOURCES = [p for p in _files(".md", ".py", ".yaml", ".toml", ".txt")
           if p != Path(__file__).resolve()]
MARKDOWN = [p for p in SOURCES if p.suffix == ".md"]


def _findings(path: Path) -> list[str]:
    found = []
    names = {p.name for p in MARKDOWN}
    for number, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
        for pattern, why in FORBIDDEN:
            for m in pattern.finditer(line):
                found.append(f"{number}: {m.group(0)!r} — {why}")
        for m in _MD_NAME.finditer(line):
            if m.group(1) not in names:
                found.append(f"{number}: {m.group(1)!r} — a note file not in the repository")
    return found


def test_the_sources_are_found():
    assert len(MARKDOWN) >= 8 and len(SOURCES) > 50


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(REPO)))
def test_no_reference_outside_the_repository(path):
    found = _findings(path)
    assert not found, f"{path.relative_to(REPO)}:\n  " + "\n  ".join(found)


def _anchors(md: Path) -> set[str]:
    """Explicit ``<a id>`` anchors and GitHub-style heading slugs of a Markdown file."""
    text = md.read_text()
    slugs = set(_ANCHOR.findall(text))
    for heading in re.findall(r"^#+\s+(.*)$", text, re.MULTILINE):
        slug = re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")
        slugs.add(slug)
    return slugs


def _links(path: Path):
    """(target, resolved path or None for a URL, anchor) of every Markdown link in ``path``."""
    for target in _MD_LINK.findall(path.read_text()):
        if re.match(r"^[a-z]+:", target):       # http:, https:, mailto:
            continue
        file_part, _, anchor = target.partition("#")
        yield target, ((path.parent / file_part).resolve() if file_part else path), anchor


@pytest.mark.parametrize("path", MARKDOWN, ids=lambda p: str(p.relative_to(REPO)))
def test_markdown_links_stay_inside_the_repository(path):
    bad = [target for target, resolved, _ in _links(path)
           if REPO != resolved and REPO not in resolved.parents]
    assert not bad, f"{path.relative_to(REPO)} links outside the repository: {bad}"


@pytest.mark.parametrize("path", MARKDOWN, ids=lambda p: str(p.relative_to(REPO)))
def test_markdown_link_targets_and_anchors_exist(path):
    bad = []
    for target, resolved, anchor in _links(path):
        if REPO != resolved and REPO not in resolved.parents:
            continue  # reported by the test above
        if not resolved.exists():
            bad.append(f"{target} does not exist")
        elif anchor and resolved.suffix == ".md" and anchor not in _anchors(resolved):
            bad.append(f"{target}: no anchor '{anchor}' in {resolved.relative_to(REPO)}")
    assert not bad, f"{path.relative_to(REPO)}: " + "; ".join(bad)


def test_the_check_catches_what_it_should(tmp_path):
    sample = tmp_path / "x.md"
    sample.write_text(f"see ../{_NOTES}/notes.md and /work/main/README.md and NOTES_FILE.md\n")
    assert len(_findings(sample)) == 3
