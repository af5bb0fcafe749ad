"""The docs stay true: generated tables up to date, the README's two commands, every page linked."""
from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import shadowlab as sl

REPO = Path(__file__).resolve().parents[1]


def test_parameter_tables_are_up_to_date():
    proc = subprocess.run([sys.executable, str(REPO / "docs" / "make_docs.py"), "--check"], capture_output=True,
                          text=True)
    assert proc.returncode == 0, proc.stderr


def test_every_technique_has_a_page_naming_every_parameter():
    for name, spec in sl.TECHNIQUE_PARAMS.items():
        page = (REPO / "docs" / "techniques" / f"{name}.md").read_text()
        for key in spec:
            assert f"`{key}`" in page, (name, key)


def test_readme_starts_with_the_install_demo_and_test_commands():
    lines = [line.strip() for line in (REPO / "README.md").read_text().splitlines() if line.strip()]
    assert lines[0] == "# shadowlab"
    assert lines[1].startswith("pip install -e . && shadowlab demo")
    # The test command is the script CI runs: it installs what the tests need, then runs pytest.
    assert lines[2].startswith("bash .ci/run")
    assert "python -m pytest" in (REPO / ".ci" / "run").read_text()


def test_docs_linked_from_the_readme_exist():
    readme = (REPO / "README.md").read_text()
    for link in re.findall(r"\]\(([^)#]+\.md)\)", readme):
        assert (REPO / link).is_file(), link
