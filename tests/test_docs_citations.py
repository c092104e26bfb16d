"""The docs cite only tests that exist: every ``test_...`` function, ``tests/...py`` file and
hostile case named in ``docs/`` is defined in the test suite."""

from __future__ import annotations

import re

from conftest import REPO_ROOT

DOCS = sorted((REPO_ROOT / "docs").glob("*.md"))
TESTS = "\n".join(path.read_text() for path in sorted((REPO_ROOT / "tests").glob("*.py")))
DEFINED = set(re.findall(r"def (test_\w+)", TESTS))
# Config keys and split names spelled like tests: ``test_split``, ``test_night``, ``test_csv_stride``.
NOT_TESTS = {"test_split", "test_night", "test_csv_stride"}


def _cited(pattern: str) -> list[tuple[str, str]]:
    return [(doc.name, name) for doc in DOCS for name in sorted(set(re.findall(pattern, doc.read_text())))]


def test_every_cited_test_function_exists():
    missing = [(doc, name) for doc, name in _cited(r"`(test_\w+)`") if name not in DEFINED | NOT_TESTS]
    assert missing == []


def test_every_cited_test_file_exists():
    missing = [
        (doc, path) for doc, path in _cited(r"`(tests/[\w/]+\.py)`") if not (REPO_ROOT / path).is_file()
    ]
    assert missing == []


def test_every_cited_hostile_case_exists():
    missing = []
    for doc in DOCS:
        for group in re.findall(r"hostile cases? ((?:`[\w*.-]+`(?:, | and )?)+)", doc.read_text()):
            for case in re.findall(r"`([\w*.-]+)`", group):
                pattern = re.escape(case).replace(r"\*", r"[\w.-]*")
                if not re.search(rf'"{pattern}"', TESTS):
                    missing.append((doc.name, case))
    assert missing == []
