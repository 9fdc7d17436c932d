"""The docs' numbers are the report's: scripts/sync_docs.py copies the
report's headline table into README.md and docs/results.md, and `--check`
fails where a committed copy differs."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "scripts"))

import sync_docs  # noqa: E402
from report import HEADLINE_BEGIN, HEADLINE_END  # noqa: E402

TABLE = [
    HEADLINE_BEGIN,
    "| method | vienna, 12 vehicles ([1](#1-convergence-of-training-fig-5)) |",
    "|---|---|",
    "| ConComm | 19.19 [18.81, 19.58] |",
    HEADLINE_END,
]


def report_text(partial: bool = False) -> str:
    head = "# ConComm experiments: report\n\n" + ("> **Partial:** 3 of 5 runs are complete.\n\n" if partial else "")
    return head + "## Headline\n\n" + "\n".join(TABLE) + "\n\n## 1. Convergence of training (Fig. 5)\n\ntext\n"


def layout(tmp_path: Path, doc_table: list[str], partial: bool = False) -> tuple[Path, Path]:
    (tmp_path / "docs" / "report").mkdir(parents=True)
    report = tmp_path / "docs" / "report" / "REPORT.md"
    report.write_text(report_text(partial))
    readme = tmp_path / "README.md"
    readme.write_text("# Title\n\nintro\n\n" + "\n".join(doc_table) + "\n\nafter\n")
    return report, readme


def test_the_committed_docs_carry_the_reports_headline():
    # Once the committed report is a finished one with a headline, both docs
    # must carry it (markers included); every doc that carries it must carry
    # the committed report's numbers.
    try:
        sync_docs.headline(sync_docs.REPORT.read_text(), str(sync_docs.REPORT))
        finished = True
    except sync_docs.SyncError:
        finished = False  # the stale `quick` report, before the first `full` one
    for doc in sync_docs.DOCS:
        marked = sync_docs.block(doc.read_text(), str(doc)) is not None
        assert marked or not finished, f"{doc.name} lacks the headline markers of the finished report"
    assert sync_docs.main(["--check"]) == 0


def test_sync_copies_the_table_with_links_to_the_report_and_check_then_passes(tmp_path, capsys):
    stale = [HEADLINE_BEGIN, "| method | old |", "|---|---|", "| ConComm | 18.95 ± 0.53 |", HEADLINE_END]
    report, readme = layout(tmp_path, stale)
    assert sync_docs.main(["--check", "--report", str(report), str(readme)]) == 1
    assert "18.95" in capsys.readouterr().out  # the diff shows what is stale
    assert sync_docs.main(["--report", str(report), str(readme)]) == 0
    text = readme.read_text()
    assert "| ConComm | 19.19 [18.81, 19.58] |" in text and "18.95" not in text
    assert "([1](docs/report/REPORT.md#1-convergence-of-training-fig-5))" in text
    assert text.startswith("# Title\n\nintro\n\n") and text.endswith("\n\nafter\n")
    assert sync_docs.main(["--check", "--report", str(report), str(readme)]) == 0


def test_a_partial_report_is_not_copied(tmp_path, capsys):
    report, readme = layout(tmp_path, [HEADLINE_BEGIN, "| old |", HEADLINE_END], partial=True)
    before = readme.read_text()
    assert sync_docs.main(["--report", str(report), str(readme)]) == 2
    assert "partial" in capsys.readouterr().err
    assert readme.read_text() == before


def test_a_doc_with_one_marker_is_a_clear_error(tmp_path):
    with pytest.raises(sync_docs.SyncError, match="expected one"):
        sync_docs.block(f"{HEADLINE_BEGIN}\n| a |\n", "README.md")
    with pytest.raises(sync_docs.SyncError, match="expected one"):
        sync_docs.block(f"{HEADLINE_END}\n{HEADLINE_BEGIN}\n", "README.md")


def test_a_doc_without_markers_is_left_alone(tmp_path):
    report, readme = layout(tmp_path, ["no table here"])
    before = readme.read_text()
    assert sync_docs.main(["--report", str(report), str(readme)]) == 0
    assert readme.read_text() == before
