"""The README's results block and docs/results.md come from the same default run
(``python -m ikmo.eval.publish``): every number of the block appears in the report."""

from __future__ import annotations

import re
from pathlib import Path

from ikmo.eval.publish import BEGIN, END

ROOT = Path(__file__).resolve().parents[1]


def test_the_readme_numbers_are_the_published_reports() -> None:
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    report = (ROOT / "docs" / "results.md").read_text(encoding="utf-8")
    assert BEGIN in readme and END in readme
    block = readme.split(BEGIN, 1)[1].split(END, 1)[0]
    rows = [line for line in block.splitlines() if line.startswith("| ") and not line.startswith("| method")]
    assert len(rows) >= 4
    numbers = [cell.strip() for line in rows for cell in line.strip("|").split("|")[1:] if re.fullmatch(r"\s*-?\d+\.\d+\s*", cell)]
    assert len(numbers) >= 4 * 5
    missing = [n for n in numbers if n not in report]
    assert not missing, f"README numbers not in docs/results.md: {missing}"
    made = re.search(r"measured (\d{4}-\d\d-\d\d)", block)
    assert made and made.group(1) in report  # the same run's date
