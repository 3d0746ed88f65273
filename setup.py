"""Build step only (the metadata is in pyproject.toml): the wheel carries the repository's
``scenes/*.yaml`` and ``examples/`` as package data in ``mavsim/shipped/``, where
``mavsim.scene.files`` looks for them when there is no source checkout beside the package.
The repository keeps ``scenes/`` and ``examples/`` at its top level as the source; an editable
install (or ``PYTHONPATH=.``) reads them there."""

from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

ROOT = Path(__file__).resolve().parent
SHIPPED = {"scenes": "*.yaml", "examples": "**/*.json"}


class BuildPyWithShipped(build_py):
    """``build_py`` plus a copy of the shipped folders into ``mavsim/shipped``."""

    def run(self) -> None:
        super().run()
        for folder, pattern in SHIPPED.items():
            for src in sorted((ROOT / folder).glob(pattern)):
                if src.is_file():
                    rel = src.relative_to(ROOT / folder)
                    dst = Path(self.build_lib, "mavsim", "shipped", folder, rel)
                    self.mkpath(str(dst.parent))
                    self.copy_file(str(src), str(dst))


setup(cmdclass={"build_py": BuildPyWithShipped})
