"""The committed ONNX fixtures are what their scripts make: regenerating each one gives the same
bytes (so a fixture never drifts from the script that documents it)."""

import subprocess
import sys
from pathlib import Path

import pytest

FIXTURES = Path(__file__).resolve().parents[2] / "nodes" / "policy" / "fixtures"


@pytest.mark.parametrize("script, fixture", [("make_student.py", "student_depth.onnx"),
                                             ("make_ops.py", "ops_coverage.onnx")])
def test_fixture_is_reproduced_by_its_script(tmp_path, script, fixture):
    out = tmp_path / fixture
    subprocess.run([sys.executable, FIXTURES / script, out], check=True, cwd=FIXTURES)
    assert out.read_bytes() == (FIXTURES / fixture).read_bytes()
