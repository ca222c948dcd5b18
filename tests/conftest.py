"""Shared fixtures: paths of the shipped files and a helper to write small YAML files."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parent.parent
MODELS = ROOT / "models"
PROBLEMS = ROOT / "problems"


@pytest.fixture
def write_yaml(tmp_path: Path):
    """Write a mapping (or raw text) to a YAML file in tmp_path and return its path."""

    def write(data, name: str = "input.yaml") -> Path:
        path = tmp_path / name
        path.write_text(data if isinstance(data, str) else yaml.safe_dump(data))
        return path

    return write


@pytest.fixture
def table1() -> dict:
    """The default model file as a dictionary."""
    return yaml.safe_load((MODELS / "leap_table1.yaml").read_text())
