"""shovelsim: on-shovel payload estimation as FMI co-simulation components (README.md)."""


def version() -> str:
    """The package's version (pyproject.toml, CHANGELOG.md); "not installed" when run from the sources without
    installing them."""
    from importlib.metadata import PackageNotFoundError, version as installed
    try:
        return installed("shovelsim")
    except PackageNotFoundError:
        return "not installed"
