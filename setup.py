"""The dashboard in the wheel: web/ (kept at the repository's root, where the browser tests
and an editable install serve it) is copied into the built package as ``server/web/``.
Everything else about the build is in pyproject.toml."""

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

WEB = Path(__file__).resolve().parent / "web"


class BuildPyWithWeb(build_py):
    def run(self) -> None:
        super().run()
        # An editable install serves web/ where it is (server/api/static.py looks there).
        if not getattr(self, "editable_mode", False):
            shutil.copytree(WEB, Path(self.build_lib) / "server" / "web", dirs_exist_ok=True)


setup(cmdclass={"build_py": BuildPyWithWeb})
