"""The README's results table is the one `experiments.report.readme_table` makes from the results
folder the README names, and a folder without a summary is refused in one line."""

from __future__ import annotations

import json
import re
from pathlib import Path

from experiments.report import readme_table

ROOT = Path(__file__).resolve().parents[1]


def test_the_readme_table_is_made_from_the_folder_it_names(capsys):
    readme = (ROOT / "README.md").read_text()
    results = readme[readme.index("## Results") : readme.index("## Install")]
    folder = re.search(r"`(results/[^`/]+)/`", results).group(1)
    assert readme_table.main([str(ROOT / folder)]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    tasks = json.loads((ROOT / folder / "summary.json").read_text())["tasks"]
    # one table per task the folder holds: a header, a rule and 5 rows each
    headers = [lines[i] for i in range(len(lines) - 1) if lines[i + 1].startswith("|---")]
    assert [h.split(" |")[0] for h in headers] == [f"| {t}" for t in tasks]
    assert len([l for l in lines if l.startswith("| ")]) == 6 * len(tasks)
    for line in lines:
        assert line in results.splitlines(), line


def test_a_folder_without_a_summary_is_refused(tmp_path, capsys):
    assert readme_table.main([str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ")
