"""The repository's documentation is self-contained and its citations resolve.

Checks, each parametrized so that a failure names the file and the line:

- no file of the scanned trees points outside the repository at the input folder the
  project was specified from (the ``shared`` + ``/`` paths);
- every section citation ``NAME.md §N`` / ``NAME.md §N.M`` / ``NAME.md section N``
  (also ranges ``§2–3``) names a page of ``docs/`` that has a heading with that
  section number;
- every quoted heading citation ``NAME.md "Heading"`` names a page of ``docs/``
  with a heading that contains the quoted words;
- every ``NAME.md`` mentioned is a file of the repository (so no citation of a page
  the repository does not carry);
- every relative markdown link in ``docs/*.md``, ``README.md`` and
  ``validation/README.md`` points at an existing file (and, with ``#anchor``, at an
  existing heading of a markdown file).

The scanners are plain functions of (path, text), tested on made-up text below, so
each check is shown to fail on a bad citation.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
THIS = Path(__file__).resolve()

#: Trees and files scanned for citations (relative to the repository root).
SCANNED = ("jaxsph", "reference_c", "docs", "validation", "benchmarks", "tests", "README.md")
#: Markdown files whose relative links must resolve.
LINKED = tuple(sorted(str(p.relative_to(ROOT)) for p in DOCS.glob("*.md"))) + (
    "README.md", "validation/README.md")
#: Folders never scanned (build outputs, caches, binary figures).
SKIP_DIRS = {".git", "__pycache__", "build", ".venv", "figures", "plots", "lib", "bin",
             ".pytest_cache", ".ruff_cache"}
#: Spelled in two parts so that this file does not match its own needle.
NEEDLE = "shared" + "/"
#: ``NAME.md`` tokens that are placeholders, not files (command-line metavars).
PLACEHOLDERS = {"FILE.md"}

_NAME = r"(?P<name>[A-Za-z][\w.-]*?)\.md"
#: What may sit between a page name and its section: closing backticks, a markdown
#: link target, a closing parenthesis.
_GLUE = r"`{0,2}(?:\]\([^)\s]*\))?\)?"
_SEC = r"\d+(?:\.\d+)?"
SECTION_RE = re.compile(_NAME + _GLUE + r"\s*(?:§|section\s+)(?P<sec>" + _SEC + r")"
                        r"(?:\s*[–-]\s*§?(?P<end>" + _SEC + r"))?")
QUOTED_RE = re.compile(_NAME + _GLUE + r",?\s+\"(?P<title>[^\"]+)\"")
MENTION_RE = re.compile(r"(?<![\w/.-])(?:[\w.-]+/)*(?P<file>[A-Za-z][\w-]*\.md)\b")
LINK_RE = re.compile(r"!?\[[^\]]*\]\((?P<target>[^)\s]+)(?:\s+\"[^\"]*\")?\)")
HEADING_RE = re.compile(r"^#{1,6}\s+(?P<text>.+?)\s*#*\s*$")


# ----------------------------------------------------------------------------- scanning


def scanned_files() -> list[Path]:
    """Every text file of the scanned trees, this file excluded."""
    out = []
    for entry in SCANNED:
        top = ROOT / entry
        if top.is_file():
            out.append(top)
            continue
        for dirpath, dirnames, filenames in os.walk(top):
            dirnames[:] = sorted(d for d in dirnames
                                 if d not in SKIP_DIRS and not d.endswith(".egg-info"))
            for fn in sorted(filenames):
                p = Path(dirpath) / fn
                if p.resolve() != THIS:
                    out.append(p)
    return out


def read_text(path: Path) -> str | None:
    """The file's text, or None for a binary file."""
    data = path.read_bytes()
    if b"\0" in data:
        return None
    return data.decode("utf-8", errors="replace")


def headings(text: str) -> list[str]:
    """Markdown headings of ``text`` (outside fenced code blocks)."""
    out, fenced = [], False
    for line in text.splitlines():
        if line.lstrip().startswith("```"):
            fenced = not fenced
            continue
        m = None if fenced else HEADING_RE.match(line)
        if m:
            out.append(m.group("text"))
    return out


def slug(heading: str) -> str:
    """GitHub's anchor for a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = heading.strip().lower()
    text = "".join(ch for ch in text if ch.isalnum() or ch in " -_")
    return text.replace(" ", "-")


def anchors(text: str) -> set[str]:
    """Every anchor GitHub gives the headings of ``text`` (duplicates get -1, -2, ...)."""
    seen: dict[str, int] = {}
    out = set()
    for h in headings(text):
        s = slug(h)
        k = seen.get(s, 0)
        out.add(s if k == 0 else f"{s}-{k}")
        seen[s] = k + 1
    return out


def doc_headings() -> dict[str, list[str]]:
    """Headings of every page of ``docs/``, by page name without ``.md``."""
    return {p.stem: headings(p.read_text(encoding="utf-8")) for p in sorted(DOCS.glob("*.md"))}


def labels(text: str) -> list[str]:
    """Headings plus the bold lead-ins of paragraphs (``**Rematerialisation.**``)."""
    bold = re.findall(r"^\*\*(.+?)\*\*", text, flags=re.M)
    return headings(text) + bold


def doc_labels() -> dict[str, list[str]]:
    """Headings and bold lead-ins of every page of ``docs/``, by page name."""
    return {p.stem: labels(p.read_text(encoding="utf-8")) for p in sorted(DOCS.glob("*.md"))}


def has_section(heads: list[str], sec: str) -> bool:
    """Whether one of ``heads`` carries the section number ``sec`` (``§5`` is not ``§5.6``)."""
    pat = re.compile("§" + re.escape(sec) + r"(?!\d|\.\d)")
    return any(pat.search(h) for h in heads)


def _norm(text: str) -> str:
    text = text.replace("`", "").replace("\"", "").replace("*", "").lower()
    return " ".join(text.split())


def bad_shared(rel: str, text: str) -> list[str]:
    """``file:line: text`` for every line that contains the needle."""
    return [f"{rel}:{i}: {line.strip()}" for i, line in enumerate(text.splitlines(), 1)
            if NEEDLE in line]


def bad_sections(rel: str, text: str, pages: dict[str, list[str]]) -> list[str]:
    """Section citations that name no page of docs/ or no heading of it."""
    out = []
    for i, line in enumerate(text.splitlines(), 1):
        for m in SECTION_RE.finditer(line):
            name = m.group("name").rsplit("/", 1)[-1]
            secs = [m.group("sec")] + ([m.group("end")] if m.group("end") else [])
            if name not in pages:
                out.append(f"{rel}:{i}: {m.group(0)!r}: docs/{name}.md does not exist")
                continue
            for sec in secs:
                if not has_section(pages[name], sec):
                    out.append(f"{rel}:{i}: {m.group(0)!r}: docs/{name}.md has no heading §{sec}")
    return out


def bad_quoted(rel: str, text: str, pages: dict[str, list[str]]) -> list[str]:
    """Quoted heading citations that name no page of docs/ or no heading (or lead-in) of it."""
    out = []
    for i, line in enumerate(text.splitlines(), 1):
        for m in QUOTED_RE.finditer(line):
            name = m.group("name").rsplit("/", 1)[-1]
            if name not in pages:
                if name in ("README", "RESULTS"):
                    continue  # not pages of docs/; their headings are not cited by name
                out.append(f"{rel}:{i}: {m.group(0)!r}: docs/{name}.md does not exist")
                continue
            title = _norm(m.group("title"))
            if not any(title in _norm(h) for h in pages[name]):
                out.append(f"{rel}:{i}: {m.group(0)!r}: no heading of docs/{name}.md "
                           f"contains {m.group('title')!r}")
    return out


def repo_md_names() -> set[str]:
    """Base names of every markdown file of the repository."""
    names = set()
    for _dirpath, dirnames, filenames in os.walk(ROOT):
        dirnames[:] = [d for d in dirnames if d not in SKIP_DIRS]
        names.update(fn for fn in filenames if fn.endswith(".md"))
    return names


def bad_mentions(rel: str, text: str, names: set[str]) -> list[str]:
    """``NAME.md`` mentions that are no file of the repository."""
    out = []
    for i, line in enumerate(text.splitlines(), 1):
        for m in MENTION_RE.finditer(line):
            fn = m.group("file")
            if fn not in names and fn not in PLACEHOLDERS:
                out.append(f"{rel}:{i}: {m.group(0)!r}: the repository has no {fn}")
    return out


def bad_links(path: Path, text: str) -> list[str]:
    """Relative links of a markdown file whose target file (or heading) does not exist."""
    rel = path.relative_to(ROOT) if path.is_absolute() and ROOT in path.parents else path
    out, fenced = [], False
    for i, line in enumerate(text.splitlines(), 1):
        if line.lstrip().startswith("```"):
            fenced = not fenced
        if fenced:
            continue
        for m in LINK_RE.finditer(line):
            target = m.group("target")
            if re.match(r"^[a-z][a-z0-9+.-]*:", target):
                continue  # http:, https:, mailto:
            file_part, _, anchor = target.partition("#")
            dest = (path.parent / file_part).resolve() if file_part else path.resolve()
            if not dest.exists():
                out.append(f"{rel}:{i}: link {target!r}: {file_part} does not exist")
                continue
            if anchor and dest.suffix == ".md" and anchor not in anchors(
                    dest.read_text(encoding="utf-8")):
                out.append(f"{rel}:{i}: link {target!r}: no heading with anchor #{anchor}")
    return out


# ----------------------------------------------------------------------------- cases


def _collect():
    pages, names, titled = doc_headings(), repo_md_names(), doc_labels()
    found = {"shared": [], "section": [], "quoted": [], "mention": []}
    for p in scanned_files():
        text = read_text(p)
        if text is None:
            continue
        rel = str(p.relative_to(ROOT))
        found["shared"] += bad_shared(rel, text)
        found["section"] += bad_sections(rel, text, pages)
        found["quoted"] += bad_quoted(rel, text, titled)
        found["mention"] += bad_mentions(rel, text, names)
    found["link"] = []
    for rel in LINKED:
        p = ROOT / rel
        if p.exists():
            found["link"] += bad_links(p, p.read_text(encoding="utf-8"))
    return found


_FOUND = _collect()


def _params(kind: str):
    """One case per problem (id ``file:line``), or one passing case if there is none."""
    probs = _FOUND[kind]
    if not probs:
        return [pytest.param(None, id="none")]
    return [pytest.param(p, id=p.split(": ", 1)[0]) for p in probs]


@pytest.mark.parametrize("problem", _params("shared"))
def test_no_path_outside_the_repository(problem):
    """No scanned file points at the input folder outside the repository."""
    assert problem is None, f"points outside the repository: {problem}"


@pytest.mark.parametrize("problem", _params("section"))
def test_section_citations_resolve(problem):
    """``NAME.md §N`` names a docs page with a heading ``§N``."""
    assert problem is None, f"unresolved section citation: {problem}"


@pytest.mark.parametrize("problem", _params("quoted"))
def test_quoted_heading_citations_resolve(problem):
    """``NAME.md "Heading"`` names a docs page with such a heading."""
    assert problem is None, f"unresolved heading citation: {problem}"


@pytest.mark.parametrize("problem", _params("mention"))
def test_cited_pages_exist(problem):
    """Every ``NAME.md`` mentioned is a file of the repository."""
    assert problem is None, f"cites a page the repository does not have: {problem}"


@pytest.mark.parametrize("problem", _params("link"))
def test_relative_links_resolve(problem):
    """Relative markdown links point at existing files and headings."""
    assert problem is None, f"broken link: {problem}"


def test_every_docs_page_is_scanned():
    """The docs pages the citations name exist and have section headings."""
    pages = doc_headings()
    for name in ("equations", "formats", "cases", "conventions", "how-it-works"):
        assert name in pages, f"docs/{name}.md is missing"
    for sec in ("0", "1", "2", "3", "4", "5", "5.6", "6"):
        assert has_section(pages["equations"], sec), f"docs/equations.md has no §{sec}"


# ----------------------------------------------------------------------------- the checks can fail


def test_scanners_flag_bad_citations(tmp_path):
    """Each scanner flags a made-up bad citation and passes a good one."""
    pages = {"equations": ["§1 Kernels", "§5 Time integration", "§5.6 Time step"],
             "cases": ["§4 What correct means: the gates"]}
    good = ("see ``equations.md`` §5.6 and equations.md §1–5, [`x`](equations.md) §5, "
            "equations.md section 1, cases.md \"What correct means\"")
    assert bad_sections("f", good, pages) == []
    assert bad_quoted("f", good, pages) == []
    bad = "equations.md §7\nequations.md §5.2\nformats.md §1\nequations.md §1–3\n"
    probs = bad_sections("f.py", bad, pages)
    assert [p.split(":")[1] for p in probs] == ["1", "2", "3", "4"], probs
    assert bad_quoted("f.c", 'cases.md "Sod shock tube"', pages)[0].startswith("f.c:1:")
    assert bad_quoted("f.c", 'engine-c.md "Tasks"', pages)
    needle = "../" + NEEDLE + "spec/equations.md"
    assert bad_shared("g.md", "ok\n" + needle) == [f"g.md:2: {needle}"]
    names = {"equations.md", "README.md"}
    assert bad_mentions("h.md", "equations.md, interfaces.md and docs/README.md", names) == [
        "h.md:1: 'interfaces.md': the repository has no interfaces.md"]
    page = tmp_path / "page.md"
    page.write_text("# §1 Title\n[a](page.md#1-title) [b](missing.md) [c](#nope) "
                    "[d](https://example.org/x.md)\n", encoding="utf-8")
    probs = bad_links(page, page.read_text(encoding="utf-8"))
    assert len(probs) == 2 and "missing.md" in probs[0] and "#nope" in probs[1], probs
