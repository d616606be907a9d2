"""Build hook: record the revision of the checkout a package is built from.

``pip install .`` copies the package without ``.git``; this writes
``ogm2pgbm_jax/_build_info.json`` (the git revision, read from ``.git`` without a git process)
into the build, so results made with the installed package name the code that made them.
Everything else about the build is in ``pyproject.toml``.
"""

import importlib.util
import json
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

ROOT = Path(__file__).resolve().parent


def _revision():
    spec = importlib.util.spec_from_file_location(
        "_ogm2pgbm_provenance", ROOT / "src" / "ogm2pgbm_jax" / "_provenance.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.git_revision(ROOT / "setup.py")


class BuildPyWithRevision(build_py):
    def run(self):
        super().run()
        target = Path(self.build_lib) / "ogm2pgbm_jax" / "_build_info.json"
        target.write_text(json.dumps({"git_revision": _revision()}) + "\n", encoding="utf-8")


setup(cmdclass={"build_py": BuildPyWithRevision})
