"""benchmarks/baseline_import.py: another checkout's package imported next to this one's."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

from baseline_import import load  # noqa: E402

import controllers.safety  # noqa: E402


def test_load_takes_the_other_checkouts_modules_and_restores_ours(tmp_path):
    pkg = tmp_path / "controllers"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "helper.py").write_text("VALUE = 'other'\n")
    (pkg / "safety.py").write_text("from controllers.helper import VALUE\n")
    ours = sys.modules["controllers.safety"]
    other = load(tmp_path, "controllers.safety")
    assert other.VALUE == "other"
    assert Path(other.__file__).resolve().parent == pkg.resolve()
    assert sys.modules["controllers.safety"] is ours is controllers.safety
    assert "controllers.helper" not in sys.modules  # the other checkout's modules are not kept
    assert str(tmp_path) not in sys.path


def test_load_refuses_a_module_the_checkout_does_not_have(tmp_path):
    (tmp_path / "controllers").mkdir()
    (tmp_path / "controllers" / "__init__.py").write_text("")
    ours = sys.modules["controllers.safety"]
    with pytest.raises(ImportError):
        load(tmp_path, "controllers.safety")
    assert sys.modules["controllers.safety"] is ours
