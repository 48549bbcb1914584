"""The repository stands alone: no pointer to notes outside it, every docs link and reference resolves.

Three checks, each a function over a root folder so the tests below can also prove, on small made-up
trees, that every check fails on a real violation:

1. no text file mentions the design notes that lived outside the repository (``../shared`` and the
   note files by name);
2. every relative Markdown link in README.md and docs/*.md points at an existing file of the
   repository, and a ``#anchor`` into a Markdown file at one of its headings;
3. every ``docs/<name>.md`` (with or without ``#anchor``) named in a comment, docstring or string under
   src/ (Python and the packaged YAML configs) exists, and so does its anchor;
4. README.md and docs/*.md name the configs where they are, ``src/seqdeepipc/conf/``, not the old
   top-level ``conf/`` folder.
"""

from __future__ import annotations

import io
import re
import tokenize
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
THIS_FILE = Path(__file__).resolve()

# Where a reader of the repository looks; build outputs and caches are not the repository's text.
SCANNED = ("src", "docs", "notebooks", "tests", "README.md", "Makefile", "pyproject.toml")
TEXT_SUFFIXES = {".py", ".md", ".yaml", ".yml", ".ipynb", ".toml", ".txt", ".json", ".cfg", ".ini", ""}
SKIPPED_DIRS = {"__pycache__", ".ipynb_checkpoints", ".pytest_cache", ".ruff_cache"}

# The notes that used to sit beside the repository, by every name the code used for them, and the
# section sign: every one in the repository pointed at a section of those notes (cite a docs/ heading).
OUTSIDE_NOTES = re.compile(
    r"\.\./shared|shared/reference|DESIGN\.md|authors-code-|synthetic-world-facts|framework-notes|§"
)

MD_LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
MD_REF_DEFINITION = re.compile(r"^\s{0,3}\[[^\]]+\]:\s*<?(\S+?)>?(?:\s+.*)?$", re.MULTILINE)
FENCE = re.compile(r"^\s{0,3}(```|~~~)")
INLINE_CODE = re.compile(r"`+[^`]*`+")
HEADING = re.compile(r"^\s{0,3}(#{1,6})\s+(.*?)\s*#*\s*$")
# `conf/...` in inline code, or a top-level conf/ line in a layout block: the folder moved into the package.
OLD_CONF = re.compile(r"`conf/|^conf/", re.MULTILINE)
DOC_REFERENCE = re.compile(r"docs/([A-Za-z0-9_.\-]+\.md)(#[A-Za-z0-9_\-]+)?")


# ------------------------------------------------------------------------------------------- helpers
def text_files(root: Path, entries=SCANNED, skip: tuple[Path, ...] = ()):
    """The text files under ``entries`` of ``root`` (files or folders), minus caches and ``skip``."""
    for entry in entries:
        path = root / entry
        candidates = [path] if path.is_file() else sorted(path.rglob("*")) if path.is_dir() else []
        for f in candidates:
            if not f.is_file() or f.resolve() in skip:
                continue
            parts = set(f.relative_to(root).parts)
            if parts & SKIPPED_DIRS or any(p.endswith(".egg-info") for p in parts):
                continue
            if f.suffix in TEXT_SUFFIXES:
                yield f


def outside_mentions(root: Path, entries=SCANNED, skip: tuple[Path, ...] = ()) -> list[str]:
    """``file:line: text`` for every mention of the outside notes."""
    found = []
    for f in text_files(root, entries, skip):
        text = f.read_text(encoding="utf-8", errors="replace")
        for n, line in enumerate(text.splitlines(), 1):
            if OUTSIDE_NOTES.search(line):
                found.append(f"{f.relative_to(root)}:{n}: {line.strip()}")
    return found


def prose_lines(text: str, keep_code: bool = False):
    """(line number, line) outside fenced code blocks; inline code removed unless ``keep_code`` (a
    heading's anchor includes it)."""
    fenced = False
    for n, line in enumerate(text.splitlines(), 1):
        if FENCE.match(line):
            fenced = not fenced
            continue
        if not fenced:
            yield n, line if keep_code else INLINE_CODE.sub("", line)


def slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"`([^`]*)`", r"\1", heading)
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", text)  # a link in a heading keeps its text
    text = re.sub(r"[^\w\- ]", "", text.strip().lower())
    return text.replace(" ", "-")


def anchors(md_file: Path) -> set[str]:
    """Every heading anchor of a Markdown file (repeated headings get GitHub's -1, -2 suffixes)."""
    seen: dict[str, int] = {}
    out = set()
    for _, line in prose_lines(md_file.read_text(encoding="utf-8"), keep_code=True):
        m = HEADING.match(line)
        if not m:
            continue
        base = slug(m.group(2))
        count = seen.get(base, 0)
        out.add(base if count == 0 else f"{base}-{count}")
        seen[base] = count + 1
    return out


def link_problem(root: Path, md_file: Path, target: str) -> str | None:
    """Why a link target does not resolve (None when it does, or when it is not a repository link)."""
    if re.match(r"^[a-zA-Z][a-zA-Z0-9+.\-]*:", target) or target.startswith("//"):
        return None  # http:, https:, mailto: ... are not files of the repository
    path_part, _, anchor = target.partition("#")
    dest = md_file if not path_part else (md_file.parent / path_part).resolve()
    if not dest.is_relative_to(root.resolve()):
        return f"points outside the repository ({dest})"
    if not dest.exists():
        return "no such file"
    if anchor and dest.suffix == ".md":
        if dest.is_dir() or anchor not in anchors(dest):
            return f"no heading with anchor #{anchor} in {dest.relative_to(root.resolve())}"
    return None


def broken_links(root: Path, md_files) -> list[str]:
    """``file:line: target (why)`` for every relative link that does not resolve."""
    found = []
    for md in md_files:
        for n, line in prose_lines(md.read_text(encoding="utf-8")):
            targets = MD_LINK.findall(line) + MD_REF_DEFINITION.findall(line)
            for target in targets:
                why = link_problem(root, md, target)
                if why:
                    found.append(f"{md.relative_to(root)}:{n}: {target} ({why})")
    return found


def comment_and_string_text(py_file: Path) -> list[tuple[int, str]]:
    """(line, text) of every comment and string literal (docstrings included) of a Python file."""
    out = []
    tokens = tokenize.generate_tokens(io.StringIO(py_file.read_text(encoding="utf-8")).readline)
    for tok in tokens:
        if tok.type in (tokenize.COMMENT, tokenize.STRING):
            out.append((tok.start[0], tok.string))
        elif getattr(tokenize, "FSTRING_MIDDLE", None) == tok.type:
            out.append((tok.start[0], tok.string))
    return out


def missing_doc_references(root: Path, source_dir: Path) -> list[str]:
    """``file:line: docs/x.md#a (why)`` for every docs reference under ``source_dir`` that does not resolve."""
    found = []
    for f in sorted(source_dir.rglob("*")):
        if not f.is_file() or set(f.parts) & SKIPPED_DIRS:
            continue
        if f.suffix == ".py":
            if "docs/" not in f.read_text(encoding="utf-8"):
                continue  # tokenizing is the slow part: only files that name docs/ at all
            chunks = comment_and_string_text(f)
        elif f.suffix in (".yaml", ".yml"):
            chunks = list(enumerate(f.read_text(encoding="utf-8").splitlines(), 1))
        else:
            continue
        for n, text in chunks:
            for name, anchor in DOC_REFERENCE.findall(text):
                doc = root / "docs" / name
                if not doc.is_file():
                    why = "no such file"
                elif anchor and anchor[1:] not in anchors(doc):
                    why = f"no heading with anchor {anchor} in docs/{name}"
                else:
                    continue
                found.append(f"{f.relative_to(root)}:{n}: docs/{name}{anchor} ({why})")
    return found


def old_conf_mentions(md_files) -> list[str]:
    """``file:line: text`` for every mention of the top-level conf/ folder."""
    found = []
    for md in md_files:
        for n, line in enumerate(md.read_text(encoding="utf-8").splitlines(), 1):
            if OLD_CONF.search(line):
                found.append(f"{md.name}:{n}: {line.strip()}")
    return found


def repo_markdown(root: Path) -> list[Path]:
    return [root / "README.md", *sorted((root / "docs").glob("*.md"))]


# ---------------------------------------------------------------------------------- the repository
def test_no_file_mentions_the_notes_outside_the_repository():
    found = outside_mentions(REPO, skip=(THIS_FILE,))
    assert not found, "references to files outside the repository:\n" + "\n".join(found)


def test_every_relative_markdown_link_resolves():
    found = broken_links(REPO, repo_markdown(REPO))
    assert not found, "broken links in README.md / docs:\n" + "\n".join(found)


def test_every_docs_reference_under_src_exists():
    found = missing_doc_references(REPO, REPO / "src")
    assert not found, "docs references under src/ that do not resolve:\n" + "\n".join(found)


def test_docs_name_the_packaged_config_folder():
    found = old_conf_mentions(repo_markdown(REPO))
    assert not found, "the configs live in src/seqdeepipc/conf/, not conf/:\n" + "\n".join(found)


def test_the_design_notes_exist_and_are_linked_from_the_readme():
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    for name in ("design.md", "batch.md", "frames.md", "authors_code.md"):
        assert (REPO / "docs" / name).is_file(), f"docs/{name} is missing"
        assert f"(docs/{name})" in readme, f"README.md does not link docs/{name}"


# ------------------------------------------------------------------- each check catches a violation
@pytest.fixture
def tree(tmp_path: Path) -> Path:
    """A tiny repository: README linking docs/a.md, which has two headings (one repeated)."""
    (tmp_path / "docs").mkdir()
    (tmp_path / "src" / "pkg").mkdir(parents=True)
    (tmp_path / "docs" / "a.md").write_text(
        "# Title\n\n## The `batch` schema (B x K)\n\ntext\n\n## Title\n\n```\n# not a heading\n```\n"
    )
    (tmp_path / "README.md").write_text("See [a](docs/a.md) and [b](docs/a.md#title-1).\n")
    (tmp_path / "src" / "pkg" / "m.py").write_text('"""Batch: docs/a.md#the-batch-schema-b-x-k."""\n')
    return tmp_path


def test_a_clean_tree_passes_every_check(tree: Path):
    assert outside_mentions(tree) == []
    assert broken_links(tree, repo_markdown(tree)) == []
    assert missing_doc_references(tree, tree / "src") == []


@pytest.mark.parametrize(
    "text",
    [
        "# see ../shared/DESIGN.md\n",
        "x = 1  # the batch schema of DESIGN.md\n",
        '"""authors-code-deepipc.md section 9.6"""\n',
        "# (synthetic-world-facts.md)\n",
        "# framework-notes.md, MLflow\n",
        "# layouts from shared/reference/state_dicts\n",
        "# the loader's rule (§9.6)\n",
    ],
)
def test_a_mention_of_the_outside_notes_is_found(tree: Path, text: str):
    (tree / "src" / "pkg" / "bad.py").write_text(text)
    assert outside_mentions(tree) == [f"src/pkg/bad.py:1: {text.strip()}"]


def test_the_outside_notes_check_reads_docs_notebooks_and_readme(tree: Path):
    (tree / "docs" / "b.md").write_text("Details in DESIGN.md.\n")
    (tree / "notebooks").mkdir()
    (tree / "notebooks" / "n.ipynb").write_text('{"cells": [{"source": ["see ../shared"]}]}\n')
    found = outside_mentions(tree)
    assert [f.split(":")[0] for f in found] == ["docs/b.md", "notebooks/n.ipynb"]


@pytest.mark.parametrize(
    ("link", "why"),
    [
        ("docs/missing.md", "no such file"),
        ("docs/a.md#no-such-heading", "no heading with anchor #no-such-heading in docs/a.md"),
        ("docs/a.md#not-a-heading", "no heading with anchor #not-a-heading in docs/a.md"),
        ("../outside.md", "points outside the repository"),
    ],
)
def test_a_broken_link_is_found(tree: Path, link: str, why: str):
    (tree / "README.md").write_text(f"line one\n[x]({link})\n")
    (found,) = broken_links(tree, repo_markdown(tree))
    assert found.startswith(f"README.md:2: {link} (") and why in found


def test_links_in_code_and_to_the_web_are_not_checked(tree: Path):
    (tree / "docs" / "c.md").write_text(
        "[web](https://example.org/x.md) `[code](nowhere.md)`\n```\n[fenced](nowhere.md)\n```\n"
        "[self](#local)\n\n## Local\n"
    )
    assert broken_links(tree, repo_markdown(tree)) == []
    (tree / "docs" / "c.md").write_text("[self](#elsewhere)\n\n## Local\n")
    assert broken_links(tree, repo_markdown(tree)) == [
        "docs/c.md:1: #elsewhere (no heading with anchor #elsewhere in docs/c.md)"
    ]


def test_a_missing_docs_reference_under_src_is_found(tree: Path):
    (tree / "src" / "pkg" / "m.py").write_text(
        '"""Module."""\n\n# frames: docs/frames.md\nx = "see docs/a.md#nowhere"\n'
    )
    (tree / "src" / "pkg" / "c.yaml").write_text("key: 1  # docs/gone.md\n")
    assert missing_doc_references(tree, tree / "src") == [
        "src/pkg/c.yaml:1: docs/gone.md (no such file)",
        "src/pkg/m.py:3: docs/frames.md (no such file)",
        "src/pkg/m.py:4: docs/a.md#nowhere (no heading with anchor #nowhere in docs/a.md)",
    ]


def test_an_old_conf_path_is_found(tree: Path):
    (tree / "docs" / "d.md").write_text(
        "Groups in `src/seqdeepipc/conf/`, a user's `my_conf/x.yaml`.\n"
        "See `conf/variant/paper.yaml`.\n```\nconf/    Hydra configs\n  conf/  (inside the package)\n```\n"
    )
    assert old_conf_mentions(repo_markdown(tree)) == [
        "d.md:2: See `conf/variant/paper.yaml`.",
        "d.md:4: conf/    Hydra configs",
    ]


def test_slugs_follow_github():
    assert slug("The batch and output schema") == "the-batch-and-output-schema"
    assert slug("`variant=paper` and `variant=authors`") == "variantpaper-and-variantauthors"
    assert slug("1. Reproducing the paper's study") == "1-reproducing-the-papers-study"
    assert slug("Fixes off by default (both variants keep the authors' model)") == (
        "fixes-off-by-default-both-variants-keep-the-authors-model"
    )
