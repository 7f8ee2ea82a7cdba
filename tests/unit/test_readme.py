"""The README and docs/ stay true: the parameter tables are the declarations, the links lead
somewhere, the README stays short, and its commands are CI's."""
import re
from pathlib import Path

from autopilot import params
from simulator import scenario

ROOT = Path(__file__).resolve().parent.parent.parent
README = ROOT / "README.md"
DOCS = ROOT / "docs"
TEST_COMMAND = ".venv/bin/python -m pytest -q -n auto"
README_MAX_BYTES = 12288

LINK = re.compile(r"(?<!!)\[[^\]]*\]\(([^)\s]+)\)")
FENCE = re.compile(r"^\s*(```|~~~)")


def _pages() -> list[Path]:
    return [README, *sorted(DOCS.glob("*.md"))]


def _prose(text: str) -> list[str]:
    """The lines outside fenced code blocks, with inline code removed."""
    lines, fenced = [], False
    for line in text.splitlines():
        if FENCE.match(line):
            fenced = not fenced
            continue
        if not fenced:
            lines.append(re.sub(r"`[^`]*`", "", line))
    return lines


def _slug(heading: str) -> str:
    """GitHub's anchor for a heading: markup dropped, lower case, punctuation gone, spaces to '-'."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading)
    text = text.replace("`", "").strip().lower()
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def anchors(path: Path) -> set[str]:
    seen: dict[str, int] = {}
    out = set()
    fenced = False
    for line in path.read_text().splitlines():
        if FENCE.match(line):
            fenced = not fenced
            continue
        m = re.match(r"^#{1,6}\s+(.*?)\s*#*\s*$", line)
        if fenced or not m:
            continue
        slug = _slug(m.group(1))
        n = seen.get(slug, 0)
        seen[slug] = n + 1
        out.add(slug if n == 0 else f"{slug}-{n}")
    return out


def links(path: Path) -> list[str]:
    return [t for line in _prose(path.read_text()) for t in LINK.findall(line)]


def test_parameter_tables_are_generated_from_the_declarations():
    page = (DOCS / "parameters.md").read_text()
    assert scenario.markdown_table() in page     # python -m simulator.scenario --markdown
    assert params.markdown_table() in page       # python -m autopilot.params --markdown


def test_readme_is_short():
    size = len(README.read_bytes())
    assert size <= README_MAX_BYTES, f"README.md is {size} bytes, more than {README_MAX_BYTES}: move detail to docs/"


def test_every_relative_link_leads_to_a_file_and_heading():
    bad = []
    for page in _pages():
        for target in links(page):
            if re.match(r"^[a-z][a-z0-9+.-]*:", target):      # http:, https:, mailto:
                continue
            file_part, _, anchor = target.partition("#")
            dest = (page.parent / file_part).resolve() if file_part else page
            if not dest.exists():
                bad.append(f"{page.relative_to(ROOT)}: {target}: no such file")
            elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
                bad.append(f"{page.relative_to(ROOT)}: {target}: no heading #{anchor} in {dest.relative_to(ROOT)}")
    assert not bad, "\n".join(bad)


def test_the_link_checker_sees_a_broken_link(tmp_path):
    page = tmp_path / "p.md"
    page.write_text("# A `b`, c's\n\n[ok](#a-b-cs) [gone](missing.md) `[code](x.md)`\n\n```\n[fenced](y.md)\n```\n")
    assert links(page) == ["#a-b-cs", "missing.md"]
    assert anchors(page) == {"a-b-cs"}


def test_ci_runs_the_readme_test_command():
    text = README.read_text()
    ci = (ROOT / ".ci" / "run").read_text()
    first = next(line for line in text.splitlines() if "pytest" in line)
    assert first == TEST_COMMAND and TEST_COMMAND in ci.splitlines()
    assert f"```bash\n{TEST_COMMAND}\n```" in text
    assert "pip install -e '.[test]'" in text and "pip install -q -e '.[test]'" in ci


def test_every_builtin_scenario_is_documented():
    page = (DOCS / "scenarios.md").read_text()
    for name in scenario.builtin_names():
        assert f"`{name}`" in page
