"""pyproject.toml lists every package of the source tree, so an installed (not editable) gcrl-hpo has them all: the
code packages (folders with an ``__init__.py``) and the data packages (folders of package data, e.g. the shipped
expert's ``gcrl_hpo.expert.assets``)."""

from __future__ import annotations

from pathlib import Path

import tomllib

ROOT = Path(__file__).resolve().parents[1]


def test_every_package_folder_is_listed_in_pyproject():
    setuptools = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["setuptools"]
    found = set()
    for package, folder in setuptools["package-dir"].items():
        for init in (ROOT / folder).rglob("__init__.py"):
            parts = init.parent.relative_to(ROOT / folder).parts
            found.add(".".join((package, *parts)))
    data_packages = set(setuptools.get("package-data", {}))
    for package in data_packages:
        assert (ROOT / package.replace(".", "/")).is_dir(), f"package-data names {package}, which is not a folder"
    assert found | data_packages == set(setuptools["packages"])
