"""The README's two set-up commands are what CI runs."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def readme_commands() -> list[str]:
    text = (ROOT / "README.md").read_text()
    return re.findall(r"```bash\n(.+?)\n```", text, flags=re.S)[:2]


def test_readme_opens_with_two_setup_commands():
    first, second = readme_commands()
    head = (ROOT / "README.md").read_text().split("```bash")[0]
    assert head.strip() == "# uuvnet"  # nothing before the two commands but the title
    for cmd in (first, second):
        assert "\n" not in cmd and cmd.startswith("python3 -m venv .venv && ")
    assert "uuvnet run paper" in first and "--record" in first
    assert "pytest" in second


def test_ci_runs_the_readme_test_command_verbatim():
    _, test_cmd = readme_commands()
    lines = (ROOT / ".ci" / "run").read_text().splitlines()
    assert test_cmd in lines
