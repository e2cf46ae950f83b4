"""Where things are, in one place: the repository's folders and the built FMUs."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]  # the repository (sources/shovelsim/paths.py)
SOURCES = ROOT / "sources"
BUILD = ROOT / "build"  # staged FMU trees, CMake folders, cached FMU containers
FMUS = ROOT / "fmus"
DOCS = ROOT / "docs" / "interfaces"
MODELS = ROOT / "models"
SCENARIOS = ROOT / "scenarios"


def fmu_path(name: str, fmi_version: int = 2) -> Path:
    """Where the built FMU of ``name`` lies."""
    return FMUS / f"fmi{fmi_version}" / f"{name}.fmu"
