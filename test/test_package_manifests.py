"""Every package.xml is one that catkin_pkg (what colcon and rosdep read) parses and validates.

A manifest that is not well-formed XML builds here (colcon's Python packages are found through
setup.py), but rosdep and bloom refuse it on a full ROS 2 install: e.g. ``--`` inside an XML
comment.
"""
import os

import pytest
from catkin_pkg.package import parse_package

SRC = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'src')
PACKAGES = sorted(d for d in os.listdir(SRC) if os.path.isfile(os.path.join(SRC, d, 'package.xml')))


def test_all_packages_are_found():
    assert len(PACKAGES) >= 10, PACKAGES


@pytest.mark.parametrize('name', PACKAGES)
def test_manifest_parses_validates_and_names_its_directory(name):
    pkg = parse_package(os.path.join(SRC, name))      # raises InvalidPackage, naming the file and the fault
    pkg.validate()
    assert pkg.name == name
    assert pkg.package_format == 3
    build_type = pkg.get_build_type()
    expected = 'ament_cmake' if os.path.isfile(os.path.join(SRC, name, 'CMakeLists.txt')) else 'ament_python'
    assert build_type == expected, (name, build_type)
