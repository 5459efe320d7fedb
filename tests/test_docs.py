"""The documentation stays true to the code: every ``math.md`` citation resolves, and
``docs/benchmarks.md`` is what ``bench/report.py`` makes of the committed result rows."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MATH = ROOT / "docs" / "math.md"

#: ``math.md §5b``, ``math.md §2–5b``, ``math.md §5, §5b``
_CITATION = re.compile(r"math\.md\s+(§[0-9]+[a-z]?(?:\s*[–-]\s*[0-9]+[a-z]?)?(?:\s*,\s*§[0-9]+[a-z]?)*)")
#: ``docs/math.md, "Units"``
_NAMED = re.compile(r'math\.md,\s*"([^"]+)"')
_HEADING = re.compile(r"^#{2,3}\s+(?:([0-9]+[a-z]?)\.\s+)?(.+?)\s*$", re.MULTILINE)


def _sections() -> tuple[set[str], set[str]]:
    """``(numbers, titles)`` of the headings of docs/math.md."""
    numbers, titles = set(), set()
    for number, title in _HEADING.findall(MATH.read_text(encoding="utf-8")):
        if number:
            numbers.add(number)
        titles.add(title)
    return numbers, titles


def _sources() -> list[Path]:
    skip = {".git", "runs", "build", "dist"}
    return [p for p in sorted(ROOT.rglob("*")) if p.suffix in (".py", ".md", ".toml") and p.is_file()
            and not skip & set(p.relative_to(ROOT).parts) and p != MATH]


def citations() -> list[tuple[str, int, list[str]]]:
    """``(file, line, [section numbers])`` of every numbered citation of math.md outside it."""
    out = []
    for path in _sources():
        for i, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            for match in _CITATION.finditer(line):
                cited = []
                for part in match.group(1).split(","):
                    cited += [s.strip().lstrip("§") for s in re.split(r"[–-]", part)]
                out.append((str(path.relative_to(ROOT)), i, cited))
    return out


def test_math_md_has_the_numbered_sections_in_order():
    numbers, titles = _sections()
    assert {str(n) for n in range(1, 14)} | {"5b"} <= numbers
    assert "Units" in titles


def test_the_code_cites_math_md():
    """The scan finds the citations (a broken pattern would make the next test vacuous)."""
    found = citations()
    assert len(found) >= 30
    assert any("5b" in c for _, _, c in found)


def test_every_numbered_citation_names_a_section_of_math_md():
    numbers, _ = _sections()
    missing = [f"{f}:{line}: §{s}" for f, line, cited in citations() for s in cited if s not in numbers]
    assert not missing, "math.md sections cited but absent:\n" + "\n".join(missing)


def test_every_named_citation_names_a_section_of_math_md():
    _, titles = _sections()
    named = [(p, m.group(1)) for p in _sources() for m in _NAMED.finditer(p.read_text(encoding="utf-8"))]
    assert named, "no named citation found (robot/point2d/task.py cites \"Units\")"
    missing = [f"{p.relative_to(ROOT)}: {t!r}" for p, t in named if t not in titles]
    assert not missing, "math.md sections cited by name but absent:\n" + "\n".join(missing)


def _report():
    sys.path.insert(0, str(ROOT / "bench"))
    try:
        import report
    finally:
        sys.path.pop(0)
    return report


def test_benchmarks_md_is_generated_from_the_committed_rows():
    report = _report()
    current = (ROOT / "docs" / "benchmarks.md").read_text(encoding="utf-8")
    assert current == report.report(ROOT), "docs/benchmarks.md is out of date: run python bench/report.py"


def test_the_readme_results_table_is_generated_from_the_committed_rows():
    report = _report()
    assert report.readme_table(ROOT) in (ROOT / "README.md").read_text(encoding="utf-8"), (
        "README.md's results table is out of date: paste python bench/report.py --readme-table")


def test_report_statistics_by_hand():
    """Mean ± SE and the paired difference on numbers checked by hand."""
    report = _report()
    mean, se, n = report.mean_se([0.5, 0.7])
    assert (mean, n) == (pytest.approx(0.6), 2) and se == pytest.approx(0.1)  # std 0.1414 / √2
    by = {"visits": {0: {2.0: 0.5, 3.0: 0.9}, 1: {2.0: 0.5, 3.0: 0.7}},
          "random": {0: {2.0: 0.5, 3.0: 0.6}, 1: {2.0: 0.5, 3.0: 0.6}, 2: {2.0: 0.5, 3.0: 0.9}}}
    row = report.success_table(by)[3.0]
    assert row["success"]["random"][0] == pytest.approx(0.7) and row["success"]["random"][2] == 3
    d_mean, d_se, d_n = row["paired"]["visits"]  # seeds 0 and 1 only: differences 0.3 and 0.1
    assert (d_mean, d_se, d_n) == (pytest.approx(0.2), pytest.approx(0.1), 2)


def test_report_renders_other_result_files(tmp_path):
    """A bench/results file with a table, one without, and provenance that is not recorded."""
    report = _report()
    lines = report.render_other("bench/results/x.json", {"machine": "m1", "command": "python x.py",
                                                        "table": [{"task": "a", "seconds": 1.5}]})
    text = "\n".join(lines)
    assert "- command: `python x.py`" in text and "- machine: m1" in text and "- date: not recorded" in text
    assert "| task | seconds |" in text and "| a | 1.5 |" in text
    text = "\n".join(report.render_other("bench/results/y.json", {"speedup": 2.0}))
    assert "- command: not recorded" in text and "| speedup | 2 |" in text
