"""Copy the report's headline table into the docs that repeat it.

    python scripts/sync_docs.py            # rewrite README.md and docs/results.md
    python scripts/sync_docs.py --check    # exit 1, with a diff, where they differ

The report (`docs/report/REPORT.md`, written by `scripts/report.py`) is the one
source of the project's numbers. Its headline table sits between two markers
(`report.HEADLINE_BEGIN` and `report.HEADLINE_END`); README.md and
docs/results.md carry a copy between the same markers, with the table's links
to the report's sections pointed at the report from where each doc lives. The
test command runs `--check`, so a doc whose table is not the report's fails it.

A doc without the markers is left alone (until the first `full` report, the
docs quote earlier runs and say so). A partial report is refused: its headline
has no verdicts behind it.
"""

from __future__ import annotations

import argparse
import difflib
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from report import HEADLINE_BEGIN, HEADLINE_END  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
REPORT = ROOT / "docs" / "report" / "REPORT.md"
DOCS = (ROOT / "README.md", ROOT / "docs" / "results.md")


class SyncError(ValueError):
    """A report or doc whose headline markers are missing, doubled or out of order."""


def block(text: str, where: str) -> tuple[int, int] | None:
    """(start, end) of the lines from HEADLINE_BEGIN to HEADLINE_END inclusive,
    or None when ``text`` has neither marker."""
    lines = text.splitlines()
    begins = [i for i, line in enumerate(lines) if line.strip() == HEADLINE_BEGIN]
    ends = [i for i, line in enumerate(lines) if line.strip() == HEADLINE_END]
    if not begins and not ends:
        return None
    if len(begins) != 1 or len(ends) != 1 or ends[0] < begins[0]:
        raise SyncError(
            f"{where}: expected one {HEADLINE_BEGIN!r} line followed by one {HEADLINE_END!r} line, "
            f"found {len(begins)} and {len(ends)}"
        )
    return begins[0], ends[0] + 1


def headline(report_text: str, where: str = "the report") -> list[str]:
    """The report's headline table, markers included."""
    if "> **Partial:**" in report_text.split("\n## ", 1)[0]:
        raise SyncError(f"{where} is partial: rerun the campaign to its end before its numbers go into the docs")
    span = block(report_text, where)
    if span is None:
        raise SyncError(
            f"{where} has no headline table (no {HEADLINE_BEGIN!r} line); rewrite it with scripts/report.py"
        )
    lines = report_text.splitlines()
    return lines[span[0] : span[1]]


def relinked(table: list[str], report: Path, doc: Path) -> list[str]:
    """The table with its in-report links (`](#anchor)`) pointed at the
    report from the doc's folder."""
    target = Path(os.path.relpath(report, doc.parent)).as_posix()
    return [line.replace("](#", f"]({target}#") for line in table]


def synced(doc_text: str, table: list[str], where: str) -> str | None:
    """``doc_text`` with its headline block replaced by ``table``, or None
    when it has no markers."""
    span = block(doc_text, where)
    if span is None:
        return None
    lines = doc_text.splitlines()
    out = lines[: span[0]] + table + lines[span[1] :]
    return "\n".join(out) + ("\n" if doc_text.endswith("\n") else "")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--check", action="store_true", help="change nothing; exit 1 where a doc's table differs")
    parser.add_argument("--report", default=str(REPORT), help="the report to copy from (default: %(default)s)")
    parser.add_argument("docs", nargs="*", help="docs to sync (default: README.md and docs/results.md)")
    a = parser.parse_args(argv)
    report = Path(a.report).resolve()
    docs = [Path(d).resolve() for d in a.docs] or list(DOCS)
    marked = [d for d in docs if block(d.read_text(), str(d)) is not None]
    if not marked:
        print("no doc carries the headline markers: nothing to sync")
        return 0
    try:
        table = headline(report.read_text(), str(report))
    except (SyncError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    stale = 0
    for doc in marked:
        text = doc.read_text()
        new = synced(text, relinked(table, report, doc), str(doc))
        if new == text:
            continue
        if a.check:
            stale += 1
            sys.stdout.writelines(
                difflib.unified_diff(
                    text.splitlines(True), new.splitlines(True), f"{doc} (committed)", f"{doc} (from the report)"
                )
            )
        else:
            doc.write_text(new)
            print(f"updated {doc.relative_to(ROOT) if doc.is_relative_to(ROOT) else doc}")
    if stale:
        print(f"\n{stale} doc(s) differ from {report}: run `python scripts/sync_docs.py`", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
