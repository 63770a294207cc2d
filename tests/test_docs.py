"""The project's documentation is self-contained: docs/derivations.md exists, every link into it resolves,
and no file refers to notes that ship with nobody's copy of the project.

Pure standard library (no JAX, no reach_jax): reads the files ``git ls-files`` lists, plus new files not yet
committed and not ignored, so that a file about to be added is checked too.
"""

import functools
import pathlib
import re
import shutil
import subprocess
from collections import Counter

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent
DOC = "docs/derivations.md"
THIS = "tests/test_docs.py"
_PRIVATE = re.compile(rb"errata", re.IGNORECASE)  # the private notes the docs replace
_LINK = re.compile(r"docs/derivations\.md#([\w-]+)")
_LOCAL_LINK = re.compile(r"\]\(#([\w-]+)\)")
_HEADING = re.compile(r"^ {0,3}#{1,6}[ \t]+(.+?)(?:[ \t]+#+)?[ \t]*$")
_FENCE = re.compile(r"^ {0,3}(```|~~~)")


@functools.cache
def _files() -> tuple[str, ...]:
    """Repository-relative paths of the tracked (and new, not ignored) files that exist."""
    if shutil.which("git") is None:
        pytest.skip("git is not installed")
    cmd = ["git", "-C", str(ROOT), "ls-files", "-z", "--cached", "--others", "--exclude-standard"]
    run = subprocess.run(cmd, capture_output=True, check=False)
    if run.returncode != 0:
        pytest.skip("not a git checkout")
    names = sorted({n for n in run.stdout.decode().split("\0") if n})
    return tuple(n for n in names if (ROOT / n).is_file())


def _read(name: str) -> bytes:
    return (ROOT / name).read_bytes()


def _is_text(data: bytes) -> bool:
    return b"\0" not in data[:8192]


def github_anchor(heading: str) -> str:
    """The anchor GitHub gives a heading: rendered text, lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # links and images: keep their text
    text = re.sub(r"<[^>]+>", "", text)  # inline HTML
    text = text.replace("`", "").replace("*", "")
    text = re.sub(r"(?<!\w)_+|_+(?!\w)", "", text)  # _emphasis_, not snake_case
    text = re.sub(r"[^\w\- ]", "", text.strip().lower())
    return text.replace(" ", "-")


def heading_anchors(markdown: str) -> set[str]:
    """All heading anchors of a Markdown document, repeated headings numbered -1, -2, … as GitHub does."""
    seen: Counter[str] = Counter()
    anchors = set()
    fenced = False
    for line in markdown.splitlines():
        if _FENCE.match(line):
            fenced = not fenced
            continue
        m = None if fenced else _HEADING.match(line)
        if m:
            base = github_anchor(m.group(1))
            anchors.add(base if seen[base] == 0 else f"{base}-{seen[base]}")
            seen[base] += 1
    return anchors


def test_github_anchor():
    assert github_anchor("Eq. 3.1: pendulum") == "eq-31-pendulum"
    assert github_anchor("Eq. 2.11: Gauss-Newton step") == "eq-211-gauss-newton-step"
    assert github_anchor("Signed, positive and squared work") == "signed-positive-and-squared-work"
    assert github_anchor("Units of `W_S`") == "units-of-w_s"
    assert heading_anchors("# A\n## A\n```\n# not a heading\n```\n    # code\n") == {"a", "a-1"}


def test_derivations_doc_exists():
    doc = ROOT / DOC
    assert doc.is_file(), f"{DOC} is missing"
    anchors = heading_anchors(doc.read_text(encoding="utf-8"))
    assert len(anchors) > 10
    # what a user of the project needs from it: the frames, the parameters with their sources, both halves
    assert {"frames", "posture-selection", "balancing-controller", "drc-hubo-default-parameters"} <= anchors


def test_readme_links_the_derivations():
    readme = _read("README.md").decode("utf-8")
    assert f"]({DOC}" in readme, f"README.md does not link {DOC}"


def test_no_file_mentions_private_notes():
    hits = []
    for name in _files():
        if name == THIS:
            continue
        for k, line in enumerate(_read(name).splitlines(), 1):
            if _PRIVATE.search(line):
                hits.append(f"{name}:{k}: {line.decode(errors='replace').strip()[:100]}")
    assert not hits, "references to notes users do not have; link docs/derivations.md instead:\n" + "\n".join(hits)


def test_derivation_links_resolve():
    anchors = heading_anchors((ROOT / DOC).read_text(encoding="utf-8"))
    bad, n = [], 0
    for name in _files():
        data = _read(name)
        if not _is_text(data) or (b"derivations.md#" not in data and name != DOC):
            continue
        text = data.decode("utf-8", errors="replace")
        found = _LINK.findall(text) + (_LOCAL_LINK.findall(text) if name == DOC else [])
        for anchor in found:
            n += 1
            if anchor not in anchors:
                bad.append(f"{name}: #{anchor}")
    assert n > 0, "no links into docs/derivations.md found"
    assert not bad, f"links to missing headings of {DOC} (it has: {sorted(anchors)}):\n" + "\n".join(bad)
