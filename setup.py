"""ROS 2 shim: the data_files colcon/ament need; all other metadata lives in pyproject.toml.

`license` is here (declared dynamic in pyproject.toml) because setuptools 68, the one of ROS 2 Jazzy,
rejects the SPDX string `project.license = "Apache-2.0"`, and setuptools >= 77 warns on the table form.
"""

from glob import glob

from setuptools import setup

setup(
    license="Apache-2.0",
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/absorber_ros"]),
        ("share/absorber_ros", ["package.xml", "pyproject.toml"]),
        ("share/absorber_ros/launch", glob("launch/*.launch.py")),
        ("share/absorber_ros/scenarios", glob("scenarios/*.yaml")),
        ("share/absorber_ros/msgs_doc", glob("msgs_doc/*.md")),
        ("lib/absorber_ros", ["resource/bin/plant_node", "resource/bin/controller_node", "resource/bin/recorder",
                               "resource/bin/live_view"]),
    ],
)
