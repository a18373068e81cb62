"""The README's first two commands are what CI runs (the install without the demo it ends with)."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _readme_commands() -> tuple[str, str]:
    lines = (ROOT / "README.md").read_text().splitlines()
    start = lines.index("```bash") + 1
    return lines[start], lines[start + 1]


def test_ci_runs_the_readme_install_and_test_commands():
    install, test = _readme_commands()
    assert install.endswith(" && .venv/bin/cov2pose demo")
    ci_lines = [line.strip() for line in (ROOT / ".ci" / "run").read_text().splitlines()]
    assert install.removesuffix(" && .venv/bin/cov2pose demo") in ci_lines
    assert test in ci_lines
    assert "pytest" in test
