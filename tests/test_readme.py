"""README's fresh-machine commands are the ones CI runs."""
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_ci_runs_the_readme_test_command():
    readme = (ROOT / "README.md").read_text()
    ci = (ROOT / ".ci" / "run").read_text()
    install = "python3 -m venv .venv && .venv/bin/pip install -q -e '.[dev]'"
    assert f"{install} && .venv/bin/python -m pytest -q -n 2" in readme
    assert install in ci and ".venv/bin/python -m pytest -q -n 2" in ci
