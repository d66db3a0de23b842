"""The committed ONNX fixtures are what their scripts make: regenerating each one gives the same
bytes (so a fixture never drifts from the script that documents it); the generated-on-demand
RPL stand-ins (make_rpl.py) come out the same on every run."""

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


def test_make_rpl_is_deterministic(tmp_path):
    """The RPL stand-ins are not committed (about 5 MB each): tests regenerate them, so two runs
    of the script must give the same bytes."""
    runs = [tmp_path / "a", tmp_path / "b"]
    for out in runs:
        subprocess.run([sys.executable, FIXTURES / "make_rpl.py", out], check=True, cwd=FIXTURES,
                       capture_output=True)
    for name in ["rpl_student_fixture.onnx", "rpl_teacher_fixture.onnx"]:
        first, second = (r / name for r in runs)
        assert first.stat().st_size > 1_000_000, f"{name} is suspiciously small"
        assert first.read_bytes() == second.read_bytes(), f"{name} differs between runs"
