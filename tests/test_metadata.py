"""Package metadata has one home: the version in absorber_ros/__init__.py, repeated only where it must be."""

from __future__ import annotations

import re
import tomllib
import xml.etree.ElementTree as ET
from pathlib import Path

import absorber_ros

ROOT = Path(__file__).resolve().parent.parent


def test_version_is_read_from_the_package_by_setuptools() -> None:
    """pyproject.toml has no literal version: setuptools takes `absorber_ros.__version__`."""
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert "version" not in pyproject["project"] and "version" in pyproject["project"]["dynamic"]
    from setuptools.config.pyprojecttoml import read_configuration

    conf = read_configuration(ROOT / "pyproject.toml", expand=True, ignore_option_errors=True)  # license: setup.py
    assert conf["project"]["version"] == absorber_ros.__version__


def test_package_xml_repeats_the_same_version() -> None:
    """colcon/catkin need a literal <version> in package.xml: it must equal the package's."""
    version = ET.parse(ROOT / "package.xml").getroot().findtext("version")
    assert version == absorber_ros.__version__
    assert re.fullmatch(r"\d+\.\d+\.\d+", version), "package.xml (format 3) wants X.Y.Z"


def test_no_other_file_spells_the_version() -> None:
    """The version string appears nowhere else in the packaging files (setup.py, setup.cfg)."""
    v = re.escape(absorber_ros.__version__)
    for name in ("setup.py", "setup.cfg", "pyproject.toml"):
        assert not re.search(rf"version\s*=\s*['\"]{v}['\"]", (ROOT / name).read_text()), name


def test_license_is_one_spdx_identifier_everywhere() -> None:
    """setup.py sets it (setuptools 68 rejects an SPDX string in [project]); package.xml says the same."""
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert "license" not in pyproject["project"] and "license" in pyproject["project"]["dynamic"]
    setup_py = (ROOT / "setup.py").read_text()
    assert re.findall(r'license="([^"]+)"', setup_py) == ["Apache-2.0"]
    assert ET.parse(ROOT / "package.xml").getroot().findtext("license") == "Apache-2.0"
